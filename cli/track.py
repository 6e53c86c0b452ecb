"""staf-track: tracked 2D poses of everyone in a video."""

import contextlib
import os
import signal
import statistics
import sys
import threading
import time
import warnings
from pathlib import Path

import click

from staf_deploy.atomic import STOP_SIGNALS
from staf_deploy.formats import FORMATS
from staf_deploy.video import ASSUMED_FPS

MAX_HEIGHT = 2048


class Stopped(KeyboardInterrupt):
    """Raised by a stop signal's handler: a file run discards its outputs on the way out, a live
    run ends as Ctrl-C ends it."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


# The stop signal received, if any. The handler raises Stopped wherever the main thread is, but
# where that is inside a __del__ or a callback Python cannot raise it and goes on (and
# sys.unraisablehook would print it); the frame loop looks here too, so that a run always stops.
_received = []


def _raise_if_stopped():
    if _received:
        raise Stopped(_received[0])


class Interrupted(click.ClickException):
    def __init__(self, signum, output_format):
        kept = "the lines written are kept" if output_format == "jsonl" else "no output written"
        super().__init__(f"stopped by {signal.Signals(signum).name}; {kept}")
        self.exit_code = 128 + signum


class StrideType(click.ParamType):
    """--stride's value: a whole number of at least 1, or auto (staf-batch takes it too)."""

    name = "N|auto"

    def convert(self, value, param, ctx):
        if value == "auto" or isinstance(value, int) and value >= 1:
            return value
        try:
            stride = int(value)
        except (TypeError, ValueError):
            stride = 0
        if stride < 1:
            self.fail(f"{value!r} is neither a whole number of at least 1 nor auto", param, ctx)
        return stride


class HeightType(click.ParamType):
    """--height's value: auto, or input pixels from 64 to MAX_HEIGHT (staf-batch takes it too)."""

    name = "auto|PIXELS"

    def convert(self, value, param, ctx):
        if value is None or value == "auto":
            return None
        try:
            height = int(value)
        except (TypeError, ValueError):
            height = 0
        if not 64 <= height <= MAX_HEIGHT:
            self.fail(f"{value!r} is neither auto nor a height from 64 to {MAX_HEIGHT}", param, ctx)
        return height


HEIGHT_HELP = ("Network input height in pixels, fixed; auto: chosen from the people seen, from "
               "the model card's ladder of heights, topped in video by the highest the budget "
               "pays for (the card's 368 for a model without a ladder).")
BUDGET_HELP = ("With --height auto: the network pixels a frame may cost on average, as a "
               "multiple of one pass at the card's default height (368); the summary says what "
               "was spent. --flip doubles it, --multi-scale about quintuples it.")
FPS_HELP = (f"Frames a second of a frame sequence (a folder of images, a %d pattern or a glob; "
            f"default {ASSUMED_FPS:g}), or of a video file in place of what it says: the "
            "output's times and its video header's fps, and the tracking's clock (--stride "
            "auto, how long a lost person is kept).")
STRIDE_HELP = ("Run the network on every N-th frame of a file only; the frames between still "
               "get every person seen on both sides, interpolated (marked so). auto: about 10 "
               "processed frames a second of video, never over 4.")


def _one_line_warnings(message, category, filename, lineno, file=None, line=None):
    click.echo(f"warning: {message}", err=True)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("video")
@click.option("-o", "--output", type=click.Path(allow_dash=True), required=True,
              help="Where to write the tracks (a directory for --format openpose; - for "
              "standard output with --format jsonl).")
@click.option("--model", type=click.Path(path_type=Path), default=None,
              help="STAF step graph (.onnx). Default: the shipped Model I-B.")
@click.option("--provider", type=click.Choice(["auto", "cpu", "openvino", "cuda"]),
              default="auto", show_default=True,
              help="onnxruntime execution provider. auto: CUDA where installed, else the fastest "
              "of OpenVINO and onnxruntime's CPU provider that passed the model card's accuracy "
              "check.")
@click.option("--precision", type=click.Choice(["auto", "fp32", "fp16", "bf16", "int8"]),
              default="auto", show_default=True,
              help="Network arithmetic. fp16 and bf16 run on OpenVINO on CPUs that have them; "
              "auto: the fastest precision that passed the model card's accuracy check (else "
              "fp32).")
@click.option("--height", type=HeightType(), default="auto", show_default=True,
              help=HEIGHT_HELP)
@click.option("--budget", type=click.FloatRange(0, min_open=True), default=2.0,
              show_default=True, help=BUDGET_HELP)
@click.option("--multi-scale", is_flag=True,
              help="Average the fields at 2x, 1x and 0.5x the height (the paper's MS; ~5x slower).")
@click.option("--flip", is_flag=True,
              help="Also run the mirror image and average its fields (flip test; 2x slower).")
@click.option("--stride", type=StrideType(), default=1, show_default=True, help=STRIDE_HELP)
@click.option("--fps", type=click.FloatRange(0, min_open=True), default=None, help=FPS_HELP)
@click.option("--stills", is_flag=True,
              help="VIDEO's images (a folder, a %d pattern or a glob) are unrelated photos: "
              "each is tracked as a photo of its own, nothing carried from one to the next.")
@click.option("--format", "output_format", type=click.Choice(list(FORMATS)), default="json",
              show_default=True, help="json: one document; posetrack18: COCO-style PoseTrack "
              "2018; openpose: one file per frame as OpenPose's --write_json; jsonl: a header "
              "line, then one line per frame, each written as soon as it is tracked; coco: COCO "
              "keypoint results (every person found, COCO-17), for staf-eval --coco or "
              "pycocotools.")
@click.option("--render", type=click.Path(), default=None,
              help="Also write an overlay video (skeletons coloured by id) to this .mp4.")
@click.option("--start", type=click.IntRange(0), default=0, show_default=True,
              help="First frame to track.")
@click.option("--max-frames", type=click.IntRange(1), default=None,
              help="Track at most this many frames.")
@click.option("--reacquire-seconds", type=click.FloatRange(0), default=None,
              help="Seconds a lost track is kept to be matched again by position or looks "
              "(default 2; 0: drop at once).")
@click.option("--no-shot-detection", is_flag=True,
              help="Never reset the recurrent state at a detected shot change.")
@click.option("--duration", type=click.FloatRange(0, min_open=True), default=None,
              help="Live sources: stop after this many seconds.")
@click.option("--retry-for", type=click.FloatRange(0), default=10.0, show_default=True,
              help="Live sources: seconds to keep reopening a stream that stalls or drops.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def main(video, output, model, provider, precision, height, budget, multi_scale, flip, stride,
         fps,
         stills, output_format, render, start, max_frames, reacquire_seconds, no_shot_detection,
         quiet, duration, retry_for):
    """Track the 2D pose of everyone in VIDEO and write the tracks to OUTPUT.

    VIDEO is a file, a camera index (0) or a stream URL (rtsp://, http://, https://, ...).
    It may also be a video's frames: a folder of images, a printf pattern (frames/%05d.jpg)
    or a quoted glob ('frames/*.jpg'), in natural file-name order (frame2 before frame10),
    timed at --fps. An image file is a photo; with --stills, so is each image of a folder,
    pattern or glob (nothing is carried from one to the next).
    A live source is read without falling behind: the tracker always takes the newest frame
    and the others are counted as dropped. It runs until --max-frames, --duration, Ctrl-C
    (exit 0), or until the stream is lost for --retry-for seconds (exit 1); with --format
    jsonl the lines already written are kept in every case.
    """
    warnings.showwarning = _one_line_warnings
    # FFmpeg's own log lines (e.g. "moov atom not found") would come before our one line, which
    # says the same; a user can set the variable to see them.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    if multi_scale and height is not None and 2 * height > MAX_HEIGHT:
        raise click.BadParameter(f"--multi-scale also runs at twice the height, so {height} "
                                 f"is too high: at most {MAX_HEIGHT // 2}", param_hint="'--height'")
    from staf_deploy.atomic import OutputClosed, OutputError
    from staf_deploy.engines import EngineError
    from staf_deploy.live import is_live
    from staf_deploy.step import ModelError
    from staf_deploy.video import VideoError

    live = is_live(video)
    if str(output) == "-" and output_format != "jsonl":
        raise click.UsageError("-o - (standard output) needs --format jsonl")
    if live and start:
        raise click.UsageError("--start does not apply to a live source")
    if duration is not None and not live:
        raise click.UsageError("--duration applies to live sources only (use --max-frames)")
    if live and stride != 1:
        raise click.UsageError("--stride applies to files only (a live source is read at the "
                               "tracker's own pace)")
    if live and (stills or fps is not None):
        raise click.UsageError("--stills and --fps apply to files only")
    try:
        with _stopping_on_signals():
            options = track_options(model, provider, precision, height, multi_scale, flip,
                                    reacquire_seconds, no_shot_detection, stride=stride,
                                    budget=budget)
            if live:
                summary = run_live(video, output, options, output_format=output_format,
                                   render=render, max_frames=max_frames, duration=duration,
                                   retry_for=retry_for, quiet=quiet)
            else:
                summary = run(video, output, options, output_format=output_format,
                              render=render, start=start, max_frames=max_frames, quiet=quiet,
                              stills=stills, fps=fps)
    except OutputClosed:  # e.g. piped into `head`: not an error, nothing more to do
        summary = "stopped: the output was closed by its reader"
    except (ModelError, EngineError, VideoError, OutputError) as error:
        raise click.ClickException(str(error)) from None
    except KeyboardInterrupt as stop:  # Stopped, or SIGINT where no handler could be set
        raise Interrupted(getattr(stop, "signum", signal.SIGINT), output_format) from None
    except MemoryError:
        raise click.ClickException("out of memory; try a smaller --height") from None
    click.echo(summary, err=True)


@contextlib.contextmanager
def _stopping_on_signals():
    """While inside, SIGINT, SIGTERM and SIGHUP raise Stopped; a second one is ignored, so that
    it cannot cut the cleanup short. A signal already ignored (SIGHUP under nohup) stays so."""
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may set handlers
        return

    def stop(signum, frame):
        for number in previous:
            signal.signal(number, signal.SIG_IGN)
        _received.append(signum)
        raise Stopped(signum)

    def unraisable(report):
        if not isinstance(report.exc_value, Stopped):
            unraisable_hook(report)

    _received.clear()
    previous = {number: signal.getsignal(number) for number in STOP_SIGNALS
                if signal.getsignal(number) is not signal.SIG_IGN}
    for number in previous:
        signal.signal(number, stop)
    unraisable_hook, sys.unraisablehook = sys.unraisablehook, unraisable
    try:
        yield
    finally:
        sys.unraisablehook = unraisable_hook
        for number, handler in previous.items():
            signal.signal(number, handler)


def track_options(model, provider, precision, height, multi_scale, flip, reacquire_seconds,
                  no_shot_detection, stride=1, budget=2.0):
    """The TrackOptions staf-track's options ask for."""
    from staf_deploy.pipeline import TrackOptions
    from staf_deploy.tracks import TrackerOptions

    tracker = TrackerOptions() if reacquire_seconds is None else \
        TrackerOptions(reacquire_seconds=reacquire_seconds)
    return TrackOptions(model=model, provider=provider, precision=precision, height=height,
                        budget=budget, multi_scale=multi_scale, flip=flip,
                        detect_shots=not no_shot_detection, stride=stride, tracker=tracker)


def _checking_for_stops(frames):
    """`frames`, raising Stopped before the next one once a stop signal has come."""
    for item in frames:
        _raise_if_stopped()
        yield item


def run(video_path, output, options, *, output_format="json", render=None, start=0,
        max_frames=None, quiet=False, stills=False, fps=None):
    """Track a video file, a frame sequence or images (stills) with a
    staf_deploy.pipeline.TrackOptions (staf_deploy.video.open_source opens them); the summary
    line."""
    from dataclasses import replace

    from tqdm import tqdm

    from staf_deploy.kernels import FPS_LEAVES_OUT, compile_seconds
    from staf_deploy.pipeline import Tracker
    from staf_deploy.prefetch import prefetched
    from staf_deploy.video import VideoError, open_source

    _check_outputs(output, output_format, render, video_path, options.model)
    source = open_source(video_path, stills=stills, fps=fps)
    if stills and not source.stills:
        raise click.UsageError("--stills takes images (a folder, a %d pattern or a glob of "
                               "them), not a video")
    if source.stills and fps is not None:
        raise click.UsageError("--fps applies to a video or a frame sequence, not to photos")
    if source.stills and render is not None:
        raise click.UsageError("--render writes a video: it needs a video, not images")
    if source.stills and options.stride not in (1, "auto"):
        raise click.UsageError("--stride applies to a video, not images")
    tracker = Tracker(replace(options, stills=source.stills))
    remaining = max(source.frame_count - start, 0) or None
    total = min(filter(None, (remaining, max_frames)), default=None)
    people_per_frame, tracks, frames_done, frames_run = [], set(), 0, 0
    started = time.perf_counter()
    with contextlib.ExitStack() as outputs:
        writer, overlay = _open_outputs(outputs, output_format, output, render, source,
                                        tracker.card)
        compiling = outputs.enter_context(compile_seconds())
        bar = tqdm(total=total, unit="frame", disable=quiet or not sys.stderr.isatty(),
                   desc=Path(video_path).name, dynamic_ncols=True)
        # Closed on the way out, a stop included, so that the reader thread has ended before
        # the process exits (a thread still decoding at exit can abort the process).
        read_ahead = outputs.enter_context(contextlib.closing(
            prefetched(source.frames(start=start, max_frames=max_frames))))
        frames = _checking_for_stops(read_ahead)
        for frame, result in tracker.track_with_frames(frames, source.fps):
            writer.write(result)
            if overlay is not None:
                overlay.write(frame, result)
            people_per_frame.append(len(result.people))
            tracks.update(person.id for person in result.people)
            frames_done += 1
            frames_run += result.network_ran
            bar.update(1)
            bar.set_postfix(people=len(result.people), refresh=False)
        bar.close()
        if frames_done == 0:
            raise VideoError(f"{video_path}: no frame could be read from frame {start} on")
        # All finished before any is put in place: a late failure leaves none of them behind.
        for finished in filter(None, (writer, overlay)):
            finished.finish()
        _raise_if_stopped()
    # A first run compiles the decoder's kernels (seconds, once): timed apart from the fps.
    compiled = compiling()
    elapsed = time.perf_counter() - started - compiled
    found = (f"{frames_done} images, {statistics.mean(people_per_frame):.1f} people per image"
             if source.stills else
             f"{frames_done} frames, {statistics.mean(people_per_frame):.1f} people per frame, "
             f"{len(tracks)} tracks")
    strided = ""
    stride = tracker.stride_for(source.fps)
    if not source.stills and (stride > 1 or options.stride == "auto"):
        chosen = f" (auto at {source.fps:g} fps)" if options.stride == "auto" else ""
        strided = (f"; stride {stride}{chosen}: the network ran on {frames_run} of "
                   f"{frames_done} frames")
    engine = tracker.network.engine
    why = f" ({engine.reason})" if engine.reason else ""
    compile_note = (f"; Numba compiled the decoder's kernels first, in {compiled:.1f} s (cached "
                    "for the next runs)") if compiled else ""
    scaled = f"; {tracker.passes.summary()}" if tracker.scale is not None else ""
    return (f"{found}, {frames_done / elapsed:.1f} fps ({FPS_LEAVES_OUT}) on {engine}{why}"
            f"{compile_note}{strided}{scaled}; wrote {output}"
            + (f" and {render}" if render is not None else ""))


def run_live(source_name, output, options, *, output_format="json", render=None,
             max_frames=None, duration=None, retry_for=10.0, quiet=False):
    """Track a camera or stream: the newest frame each time; the summary says what was dropped."""
    from tqdm import tqdm

    from staf_deploy.atomic import OutputClosed
    from staf_deploy.kernels import FPS_LEAVES_OUT, compile_seconds
    from staf_deploy.live import open_live
    from staf_deploy.pipeline import Tracker

    _check_outputs(output, output_format, render, None, options.model)
    tracker = Tracker(options)
    source = open_live(source_name, retry_for=retry_for)  # after the model: streams wait for no one
    tracks, frames_done, ended = set(), 0, None
    started = time.perf_counter()
    with contextlib.ExitStack() as outputs:
        writer, overlay = _open_outputs(outputs, output_format, output, render, source,
                                        tracker.card)
        compiling = outputs.enter_context(compile_seconds())
        bar = tqdm(total=max_frames, unit="frame", disable=quiet or not sys.stderr.isatty(),
                   desc=source_name, dynamic_ncols=True)
        frames = source.frames(max_frames=max_frames, duration=duration)
        try:
            # A stop signal ends a live run as Ctrl-C does.
            for frame, result in tracker.track_with_frames(_checking_for_stops(frames)):
                result.wall_time = source.wall_start + result.time
                writer.write(result)
                if overlay is not None:
                    overlay.write(frame, result)
                tracks.update(person.id for person in result.people)
                frames_done += 1
                bar.update(1)
                bar.set_postfix(people=len(result.people), dropped=source.dropped, refresh=False)
        except KeyboardInterrupt:
            ended = "stopped"  # the ordinary way to end a live run
        except OutputClosed:
            ended = "output closed by its reader"
        finally:
            frames.close()  # stops the reader thread
        bar.close()
    compiled = compiling()
    elapsed = time.perf_counter() - started - compiled
    summary = (f"{source_name}: {frames_done} frames tracked in {elapsed:.1f} s "
               f"({frames_done / elapsed:.1f} fps; {FPS_LEAVES_OUT}, {compiled:.1f} s of "
               f"compiling), {len(tracks)} tracks; {source.report()}"
               f"{'; ' + tracker.passes.summary() if tracker.scale is not None else ''}"
               f"{'; ' + ended if ended else ''}; wrote {output}"
               + (f" and {render}" if render is not None else ""))
    if source.lost and ended is None:
        raise LiveSourceLost(f"{summary}; {source.lost}")
    return summary


def _check_outputs(output, output_format, render, video_path, model):
    """Every check on -o and --render that can be made before any work (OutputError)."""
    import onnxruntime

    from staf_deploy.atomic import check_distinct, check_writable
    from staf_models import DEFAULT_MODEL

    onnxruntime.set_default_logger_severity(4)  # its errors come as exceptions, told in one line
    outputs = [("--render", render)] if render is not None else []
    if str(output) != "-":
        if output_format != "jsonl":  # JSON Lines is written in place, and checks its own path
            check_writable(output, directory=output_format == "openpose")
        outputs.insert(0, ("-o", output))
    if render is not None:
        check_writable(render)
    inputs = [("the input video", video_path)] if video_path is not None else []
    check_distinct(outputs, inputs + [("the model", model or DEFAULT_MODEL)])


def _open_outputs(outputs, output_format, output, render, source, card):
    """The tracks writer and the overlay writer (or None), each in the ExitStack `outputs` as
    soon as it exists, so that a later failure discards it."""
    from staf_deploy.formats import make_writer
    from staf_deploy.render import OverlayWriter

    skeleton = card.raw["skeleton"]
    writer = outputs.enter_context(
        make_writer(output_format, output, source.info(), card.model_info, skeleton))
    overlay = outputs.enter_context(
        OverlayWriter(render, source.fps or ASSUMED_FPS, source.width, source.height,
                      skeleton)) if render is not None else None
    return writer, overlay


class LiveSourceLost(click.ClickException):
    """The stream ended and could not be reopened: exit status 1, the summary in one line."""


if __name__ == "__main__":
    main()
