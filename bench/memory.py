"""Peak memory of a long staf-track run, and whether it grows with the length of the video.

A fresh Python process, so that nothing else is in its memory, tracks `frames` frames the way
staf-track does (Tracker.track, each result to the JSON writer, to a temporary file), looping
the clip when it runs out (frame numbers keep counting up). It reads its resident set size
(VmRSS in /proc/self/status) after each import and set-up stage (where the memory goes), after
the first frame, then after every `every` frames; the peak is VmHWM. Growth is the
least-squares slope of the samples from frame 2 x `every` on (the first frames make the
warm-up allocations), in MB per 100 frames.

    python -m bench memory [--model M.onnx] [--video V] [--max-frames 1000] [--every 100]
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

TITLE = "Memory"


def add_arguments(parser):
    from .common import VTEST, add_max_frames, default_model

    parser.add_argument("--model", type=Path, default=default_model())
    parser.add_argument("--video", type=Path, default=VTEST)
    add_max_frames(parser, 1000, "frames tracked (the video looped)")
    parser.add_argument("--every", type=int, default=100, help="frames between RSS samples")
    parser.add_argument("--provider", default="auto")
    parser.add_argument("--precision", default="auto")


def rss_mb(field="VmRSS"):
    """This process's resident set (VmRSS) or its peak (VmHWM) in MB. VmHWM starts afresh at
    exec; getrusage's ru_maxrss would also count the parent's RSS at the fork."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def looped_frames(source, count):
    """(index, time, frame) for `count` frames, starting the video again when it ends."""
    offset = 0
    while True:
        last = -1
        for index, time, frame in source.frames():
            if count == 0:
                return
            yield offset + index, (offset + index) / source.fps, frame
            count -= 1
            last = index
        if last < 0:
            raise SystemExit(f"{source.path}: no frames")
        offset += last + 1


def worker(model, video_path, frames, every, provider, precision, out):
    """The measurement itself, in the fresh process."""
    stages = [("python, numpy", rss_mb())]
    import cv2  # noqa: F401
    stages.append(("OpenCV", rss_mb()))
    import onnxruntime  # noqa: F401
    stages.append(("onnxruntime", rss_mb()))
    import numba  # noqa: F401
    stages.append(("numba (llvmlite)", rss_mb()))
    from staf_deploy.formats import make_writer
    from staf_deploy.pipeline import Tracker, TrackOptions
    from staf_deploy.video import open_video
    stages.append(("staf_deploy", rss_mb()))

    from staf_deploy.engines import choose_engine, openvino_device
    from staf_deploy.step import read_model_card

    if choose_engine(read_model_card(model).raw, provider, precision).provider == "openvino":
        openvino_device()
        stages.append(("OpenVINO plugin registered", rss_mb()))
    source = open_video(video_path)
    tracker = Tracker(TrackOptions(model=model, provider=provider, precision=precision))
    stages.append((f"session ({tracker.network.engine})", rss_mb()))
    card = tracker.card
    samples = [(0, rss_mb())]
    with tempfile.TemporaryDirectory() as folder:
        with make_writer("json", Path(folder) / "tracks.json", source.info(), card.model_info,
                         card.raw["skeleton"]) as writer:
            for done, result in enumerate(tracker.track(looped_frames(source, frames)), 1):
                writer.write(result)
                if done == 1:
                    stages.append(("first frame (Numba kernels loaded)", rss_mb()))
                if done % every == 0:
                    samples.append((done, rss_mb()))
        output_mb = (Path(folder) / "tracks.json").stat().st_size / 2**20
    Path(out).write_text(json.dumps({"samples": samples, "peak_mb": rss_mb("VmHWM"),
                                     "stages": stages, "engine": str(tracker.network.engine),
                                     "output_mb": output_mb,
                                     "shot_changes": tracker.shot_changes}))


def run(args):
    from .common import REPO

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "memory.json"
        subprocess.run([sys.executable, "-m", "bench.memory", str(args.model), str(args.video),
                        str(args.max_frames), str(args.every), args.provider, args.precision,
                        str(out)], check=True, cwd=REPO)
        figures = json.loads(out.read_text())
    every = args.every
    later = np.array([s for s in figures["samples"] if s[0] >= 2 * every], dtype=float)
    slope = float(np.polyfit(later[:, 0] / 100, later[:, 1], 1)[0]) if len(later) > 1 else None
    figures.update({"model": args.model.name, "video": args.video.name,
                    "frames": args.max_frames, "every": every, "slope_mb_per_100_frames": slope})
    print(f"memory of a {args.max_frames}-frame run of {args.model.name} on {args.video.name} "
          f"(looped), default height, JSON output, {figures['engine']}")
    previous = 0.0
    for stage, mb in figures["stages"]:
        print(f"  {stage:<40}{mb:>6.0f} MB  (+{mb - previous:.0f})")
        previous = mb
    print("frames  " + "".join(f"{n:>7}" for n, _ in figures["samples"]))
    print("RSS MB  " + "".join(f"{mb:>7.0f}" for _, mb in figures["samples"]))
    print(f"peak RSS {figures['peak_mb']:.0f} MB; growth {growth(figures)} (samples from frame "
          f"{2 * every} on); output {figures['output_mb']:.1f} MB; "
          f"{figures['shot_changes']} shot changes detected")
    return figures


def growth(figures):
    slope = figures["slope_mb_per_100_frames"]
    return "not measured (too few samples)" if slope is None else f"{slope:+.2f} MB per 100 frames"


def section(figures, out):
    from .common import table

    samples, stages = figures["samples"], figures["stages"]
    return [
        f"A fresh process tracks {figures['frames']} frames of {figures['video']} (looped) "
        f"with {figures['model']} at the default height on {figures['engine']}, writing JSON, "
        f"and samples its resident set size every {figures['every']} frames. Where it goes, "
        "stage by stage (RSS after each):",
        "",
        table(["stage", "RSS MB", "added MB"],
              [[stage, f"{mb:.0f}", f"{mb - previous:+.0f}"] for (stage, mb), (_, previous)
               in zip(stages, [("", 0.0)] + stages[:-1])]),
        "",
        table(["frames", *[str(n) for n, _ in samples]],
              [["RSS (MB)", *[f"{mb:.0f}" for _, mb in samples]]]),
        "",
        f"Peak RSS {figures['peak_mb']:.0f} MB. Growth over the samples from frame "
        f"{2 * figures['every']} on: {growth(figures)} (the JSON output itself, "
        f"{figures['output_mb']:.1f} MB, streams to disk). Shot changes detected: "
        f"{figures['shot_changes']}.",
    ]


if __name__ == "__main__":  # the fresh process of run()
    model, video, frames, every, provider, precision, out = sys.argv[1:]
    worker(Path(model), Path(video), int(frames), int(every), provider, precision, out)
