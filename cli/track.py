"""staf-track: tracked 2D poses of everyone in a video."""

import contextlib
import statistics
import sys
import time
import warnings
from pathlib import Path

import click

FORMATS = ("json", "posetrack18", "openpose")


def _one_line_warnings(message, category, filename, lineno, file=None, line=None):
    click.echo(f"warning: {message}", err=True)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("video", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True,
              help="Where to write the tracks (a directory for --format openpose).")
@click.option("--model", type=click.Path(path_type=Path), default=None,
              help="STAF step graph (.onnx). Default: the shipped Model II-B.")
@click.option("--provider", type=click.Choice(["auto", "cpu", "cuda"]), default="auto",
              show_default=True, help="onnxruntime execution provider.")
@click.option("--height", type=click.IntRange(64, 2048), default=None,
              help="Network input height in pixels (default: the model card's, 368).")
@click.option("--multi-scale", is_flag=True,
              help="Average the fields at 2x, 1x and 0.5x the height (the paper's MS; ~5x slower).")
@click.option("--format", "output_format", type=click.Choice(FORMATS), default="json",
              show_default=True, help="json: one document; posetrack18: COCO-style PoseTrack "
              "2018; openpose: one file per frame as OpenPose's --write_json.")
@click.option("--render", type=click.Path(path_type=Path), default=None,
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
@click.option("--quiet", is_flag=True, help="No progress bar.")
def main(video, output, model, provider, height, multi_scale, output_format, render, start,
         max_frames, reacquire_seconds, no_shot_detection, quiet):
    """Track the 2D pose of everyone in VIDEO and write the tracks to OUTPUT."""
    warnings.showwarning = _one_line_warnings
    from staf_deploy.step import ModelError
    from staf_deploy.video import VideoError
    from staf_deploy.writers import OutputError

    try:
        summary = run(video, output, model, provider, height, multi_scale, output_format,
                      render, start, max_frames, reacquire_seconds, no_shot_detection, quiet)
    except (ModelError, VideoError, OutputError) as error:
        raise click.ClickException(str(error)) from None
    except KeyboardInterrupt:
        raise click.ClickException("interrupted; no output written") from None
    click.echo(summary, err=True)


def run(video_path, output, model, provider, height, multi_scale, output_format, render,
        start, max_frames, reacquire_seconds, no_shot_detection, quiet):
    from dataclasses import replace

    from tqdm import tqdm

    from staf_deploy.pipeline import Tracker
    from staf_deploy.render import OverlayWriter
    from staf_deploy.tracks import TrackerOptions
    from staf_deploy.video import VideoError, open_video
    from staf_deploy.writers import check_writable, make_writer

    check_writable(output, directory=output_format == "openpose")
    if render is not None:
        check_writable(render)
    source = open_video(video_path)
    options = TrackerOptions()
    if reacquire_seconds is not None:
        options = replace(options, reacquire_seconds=reacquire_seconds)
    tracker = Tracker(model, provider=provider, height=height, multi_scale=multi_scale,
                      options=options, detect_shots=not no_shot_detection)

    card = tracker.card
    model_info = {"name": card["name"], "type": card["model_type"], "topology": card["topology"]}
    writer = make_writer(output_format, output, source.info(), model_info, card["skeleton"])
    overlay = OverlayWriter(render, source.fps or 25.0, source.width, source.height,
                            card["skeleton"]) if render is not None else None
    remaining = max(source.frame_count - start, 0) or None
    total = min(filter(None, (remaining, max_frames)), default=None)
    people_per_frame, tracks, frames_done = [], set(), 0
    started = time.perf_counter()
    with writer, (overlay or contextlib.nullcontext()):
        bar = tqdm(total=total, unit="frame", disable=quiet or not sys.stderr.isatty(),
                   desc=Path(video_path).name, dynamic_ncols=True)
        tracker.reset()
        for index, time_s, frame in source.frames(start=start, max_frames=max_frames):
            result = tracker.track_frame(frame, index, time_s)
            writer.write(result)
            if overlay is not None:
                overlay.write(frame, result)
            people_per_frame.append(len(result.people))
            tracks.update(person.id for person in result.people)
            frames_done += 1
            bar.update(1)
            bar.set_postfix(people=len(result.people), refresh=False)
        bar.close()
        if frames_done == 0:
            raise VideoError(f"{video_path}: no frame could be read from frame {start} on")
    elapsed = time.perf_counter() - started
    return (f"{frames_done} frames, {statistics.mean(people_per_frame):.1f} people per frame, "
            f"{len(tracks)} tracks, {frames_done / elapsed:.1f} fps; wrote {output}"
            + (f" and {render}" if render is not None else ""))


if __name__ == "__main__":
    main()
