"""Peak memory of a long staf-track run, and whether it grows with the length of the video.

A fresh Python process, so that nothing else is in its memory, tracks `frames` frames the way
staf-track does (Tracker.track_frame, then the JSON writer, to a temporary file), looping the
clip when it runs out (frame numbers keep counting up). It reads its resident set size (VmRSS
in /proc/self/status) after each import and set-up stage (where the memory goes), then before
the first frame and after every `every` frames; the peak is VmHWM. Growth is the least-squares
slope of the samples from frame 2 x `every` on (the first frames make the warm-up
allocations), in MB per 100 frames.

    python bench/memory.py [--model M.onnx] [--video V] [--frames 1000] [--every 100]
                           [--provider auto] [--precision auto]
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "vtest.avi"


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


def worker(model, video_path, frames, every, engine, out):
    """The measurement itself, in the fresh process."""
    stages = [("python, numpy", rss_mb())]
    import cv2  # noqa: F401
    import numpy  # noqa: F401
    stages.append(("OpenCV", rss_mb()))
    import onnxruntime  # noqa: F401
    stages.append(("onnxruntime", rss_mb()))
    import numba  # noqa: F401
    stages.append(("numba (llvmlite)", rss_mb()))
    sys.path.insert(0, str(REPO))
    from staf_deploy.pipeline import Tracker
    from staf_deploy.video import open_video
    from staf_deploy.writers import make_writer
    stages.append(("staf_deploy", rss_mb()))

    from staf_deploy.engines import choose_engine, openvino_device
    from staf_deploy.step import card_before_session

    if choose_engine(card_before_session(model), *engine).provider == "openvino":
        openvino_device()
        stages.append(("OpenVINO plugin registered", rss_mb()))
    source = open_video(video_path)
    tracker = Tracker(model, provider=engine[0], precision=engine[1])
    stages.append((f"session ({tracker.network.engine})", rss_mb()))
    card = tracker.card
    model_info = {"name": card["name"], "type": card["model_type"], "topology": card["topology"]}
    samples = [(0, rss_mb())]
    with tempfile.TemporaryDirectory() as folder:
        with make_writer("json", Path(folder) / "tracks.json", source.info(), model_info,
                         card["skeleton"]) as writer:
            tracker.reset()
            for done, (index, time, frame) in enumerate(looped_frames(source, frames), 1):
                if done == 1:
                    fields = tracker.network(frame)
                    stages.append(("first network step", rss_mb()))
                    tracker.decoder(fields.heatmaps, fields.pafs)
                    stages.append(("first decode (Numba kernels loaded)", rss_mb()))
                    tracker.reset()
                writer.write(tracker.track_frame(frame, index, time))
                if done % every == 0:
                    samples.append((done, rss_mb()))
        output_mb = (Path(folder) / "tracks.json").stat().st_size / 2**20
    Path(out).write_text(json.dumps({"samples": samples, "peak_mb": rss_mb("VmHWM"),
                                     "stages": stages, "engine": str(tracker.network.engine),
                                     "output_mb": output_mb,
                                     "shot_changes": tracker.shot_changes}))


def run(model, video_path, frames, every, engine=("auto", "auto")):
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "memory.json"
        subprocess.run([sys.executable, __file__, "--worker", "--model", str(model),
                        "--video", str(video_path), "--frames", str(frames),
                        "--every", str(every), "--provider", engine[0],
                        "--precision", engine[1], "--out", str(out)], check=True)
        figures = json.loads(out.read_text())
    done, rss = np.array([s for s in figures["samples"] if s[0] >= 2 * every], dtype=float).T
    slope = float(np.polyfit(done / 100, rss, 1)[0]) if len(done) > 1 else float("nan")
    figures.update({"model": Path(model).name, "video": Path(video_path).name, "frames": frames,
                    "every": every, "slope_mb_per_100_frames": slope})
    print(f"memory of a {frames}-frame run of {Path(model).name} on {Path(video_path).name} "
          f"(looped), default height, JSON output, {figures['engine']}")
    previous = 0.0
    for stage, mb in figures["stages"]:
        print(f"  {stage:<40}{mb:>6.0f} MB  (+{mb - previous:.0f})")
        previous = mb
    print("frames  " + "".join(f"{n:>7}" for n, _ in figures["samples"]))
    print("RSS MB  " + "".join(f"{mb:>7.0f}" for _, mb in figures["samples"]))
    print(f"peak RSS {figures['peak_mb']:.0f} MB; growth {slope:+.2f} MB per 100 frames "
          f"(samples from frame {2 * every} on); output {figures['output_mb']:.1f} MB; "
          f"{figures['shot_changes']} shot changes detected")
    return figures


def main():
    from staf_models import DEFAULT_MODEL

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--every", type=int, default=100, help="frames between RSS samples")
    parser.add_argument("--provider", default="auto")
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--json", type=Path, help="also save the figures here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.model, args.video, args.frames, args.every,
               (args.provider, args.precision), args.out)
        return
    figures = run(args.model, args.video, args.frames, args.every,
                  (args.provider, args.precision))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
