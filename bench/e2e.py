"""End-to-end frames per second of staf-track's pipeline per model, split into its stages.

Each model tracks the same frames of a clip at one scale the way staf-track does: frames from
the video through Tracker.track, each result to the JSON writer. A frame's time runs from one
written result to the next; the tracker's own timings (FrameResult.timings) split it into the
network step, the pose decoder and the tracker (appearance included); video decode is the time
spent waiting for the next frame from the video; other is the rest (shot detection, mapping
to source pixels, writing). The first `warmup` frames are tracked but not timed. Figures are
mean milliseconds per frame, so the parts add up to the total, and fps = 1000 / total. Loading
the model and Numba compiling the decoder's kernels are left out, as in every STAF fps, and
timed apart (load_seconds, compile_seconds): compiling that falls in a timed frame (none
after a first run, or after the warm-up) is taken out of its decoder time.

    python -m bench e2e [--models M.onnx ...] [--video V] [--max-frames 150] [--height 368]
"""

import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .common import MODELS, VTEST, add_max_frames, add_models, table

TITLE = "End to end"
PARTS = {"video": "video decode", "network": "network step", "decoder": "pose decoder",
         "tracker": "tracker", "other": "other"}


def add_arguments(parser):
    add_models(parser, MODELS)
    parser.add_argument("--video", type=Path, default=VTEST)
    add_max_frames(parser, 150, "timed frames per model")
    parser.add_argument("--warmup", type=int, default=5, help="untimed frames first")
    parser.add_argument("--height", type=int, default=368, help="network input height")


class TimedFrames:
    """A video's frames passed on, with the seconds spent waiting for the latest one (the
    video decode)."""

    def __init__(self, frames):
        self.frames = iter(frames)
        self.seconds = 0.0

    def __iter__(self):
        return self

    def __next__(self):
        start = time.perf_counter()
        try:
            return next(self.frames)
        finally:
            self.seconds = time.perf_counter() - start


def measure(model, video_path, frames, warmup, height, decoder=None):
    """Mean ms per frame of each part, and fps, for one model over `frames` timed frames;
    `decoder`: DecoderOptions other than the defaults."""
    from staf_deploy.formats import make_writer
    from staf_deploy.kernels import compile_seconds
    from staf_deploy.pipeline import Tracker, TrackOptions
    from staf_deploy.step import network_input_size
    from staf_deploy.video import open_video

    source = open_video(video_path)
    options = TrackOptions(model=model, provider="cpu", height=height)
    loading = time.perf_counter()
    tracker = Tracker(options if decoder is None else replace(options, decoder=decoder))
    load_seconds = time.perf_counter() - loading
    card = tracker.card
    video = TimedFrames(source.frames(max_frames=warmup + frames))
    times = {part: [] for part in PARTS}
    people = []
    with tempfile.TemporaryDirectory() as folder, compile_seconds() as compiling, \
            make_writer("json", Path(folder) / "tracks.json", source.info(), card.model_info,
                        card.raw["skeleton"]) as writer:
        last, compiled = time.perf_counter(), 0.0
        for position, result in enumerate(tracker.track(video)):
            writer.write(result)
            now = time.perf_counter()
            compiled, compiled_now = compiling(), compiling() - compiled
            if position >= warmup:
                stages = result.timings
                parts = {"video": video.seconds, "network": stages["network"],
                         "decoder": stages["decode"] - compiled_now,
                         "tracker": stages["track"] + stages.get("appearance", 0.0)}
                parts["other"] = now - last - compiled_now - sum(parts.values())
                for part, seconds in parts.items():
                    times[part].append(seconds)
                people.append(len(result.people))
            last = now
    if len(people) < frames:
        raise SystemExit(f"{video_path}: fewer than {warmup + frames} frames")
    _, _, padded = network_input_size(source.height, source.width, height, card.stride)
    row = {"model": Path(model).name, "model_type": card.model_type,
           "video": Path(video_path).name, "frames": frames, "warmup": warmup,
           "network_input": list(padded), "people_mean": float(np.mean(people)),
           "shot_changes": tracker.shot_changes, "load_seconds": round(load_seconds, 2),
           "compile_seconds": round(compiled, 2)}
    row.update({f"{part}_ms": 1000 * float(np.mean(times[part])) for part in PARTS})
    row["total_ms"] = sum(row[f"{part}_ms"] for part in PARTS)
    row["fps"] = 1000 / row["total_ms"]
    row["network_ms_p90"] = 1000 * float(np.percentile(times["network"], 90))
    return row


def run(args):
    from staf_deploy.kernels import FPS_LEAVES_OUT

    print(f"end to end on {args.video.name}, height {args.height}, single scale, "
          f"{args.max_frames} timed frames after {args.warmup}; mean ms per frame "
          f"({FPS_LEAVES_OUT})")
    print(f"{'model':<26}" + "".join(f"{part:>9}" for part in PARTS)
          + f"{'total':>8}{'fps':>7}{'people':>8}")
    rows = []
    for model in args.models:
        row = measure(model, args.video, args.max_frames, args.warmup, args.height)
        rows.append(row)
        print(f"{row['model']:<26}" + "".join(f"{row[part + '_ms']:>9.1f}" for part in PARTS)
              + f"{row['total_ms']:>8.1f}{row['fps']:>7.1f}{row['people_mean']:>8.1f}",
              flush=True)
    return rows


def section(rows, out):
    plot(rows, out / "end_to_end_split.png")
    first = rows[0]
    return [
        f"staf-track's pipeline (frames from the video through `Tracker.track`, the JSON "
        f"writer) on {first['video']}, single scale, input {first['network_input'][0]} x "
        f"{first['network_input'][1]}, CPU provider, {first['frames']} timed frames after "
        f"{first['warmup']}; mean ms per frame, each part timed in the same run (the tracker's "
        "own `FrameResult.timings`; other: shot detection, mapping to source pixels, writing).",
        "",
        table(["model", *PARTS.values(), "total", "fps", "network p90", "people per frame"],
              [[r["model"], *[f"{r[part + '_ms']:.1f}" for part in PARTS],
                f"{r['total_ms']:.1f}", f"{r['fps']:.1f}", f"{r['network_ms_p90']:.1f}",
                f"{r['people_mean']:.1f}"] for r in rows]),
        "",
        "Share of the network step: " + ", ".join(
            f"{r['model']} {100 * r['network_ms'] / r['total_ms']:.0f} %" for r in rows) + ".",
        "",
        "![end to end split](end_to_end_split.png)",
    ]


def plot(rows, path):
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 0.8 + 0.6 * len(rows)))
    left = np.zeros(len(rows))
    names = [row["model"].removesuffix(".onnx") for row in rows]
    for part, label in PARTS.items():
        values = np.array([row[f"{part}_ms"] for row in rows])
        axes.barh(names, values, left=left, label=label)
        left += values
    for y, row in enumerate(rows):
        axes.text(left[y], y, f" {row['fps']:.1f} fps", va="center")
    axes.set_xlim(0, left.max() * 1.2)
    axes.invert_yaxis()
    axes.set_xlabel("ms per frame (mean)")
    axes.set_title(f"staf-track pipeline, {rows[0]['video']}, input "
                   f"{rows[0]['network_input'][0]} x {rows[0]['network_input'][1]}, CPU")
    axes.legend(loc="lower right", fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
