"""End-to-end frames per second of staf-track's pipeline per model, split into its parts.

Each model tracks the same frames of a real clip at one scale the way staf-track does: frames
from the video, Tracker.track_frame, the JSON writer. In the same run the network step and
Decoder and PoseTracker.step (decoder + tracker) are timed by wrapping them; "other" is the rest of
track_frame (shot detection, mapping to source pixels) and the writer. The first `warmup`
frames are tracked but not timed. Figures are mean milliseconds per frame, so the parts add
up to the total, and fps = 1000 / total.

    python bench/end_to_end.py [MODEL.onnx ...] [--video V] [--frames 150] [--height 368]
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from staf_deploy.pipeline import Tracker  # noqa: E402
from staf_deploy.step import network_input_size  # noqa: E402
from staf_deploy.video import open_video  # noqa: E402
from staf_deploy.writers import make_writer  # noqa: E402

DEFAULT_MODELS = [REPO / "models" / f"staf-{m}-B-coco18.onnx" for m in ("I", "II", "III")]
DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "vtest.avi"
PARTS = ("decode", "network", "decoder_tracker", "other")


class Probe:
    """Stands in for a callable: forwards each call, keeps its result and the seconds it took.
    Other attributes are the wrapped object's, so it can replace Tracker.network."""

    def __init__(self, function):
        self.function = function
        self.last = None
        self.seconds = 0.0

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        self.last = self.function(*args, **kwargs)
        self.seconds = time.perf_counter() - start
        return self.last

    def __getattr__(self, name):
        return getattr(self.function, name)


def measure(model, video_path, frames, warmup, height):
    """Mean ms per frame of each part, and fps, for one model over `frames` timed frames."""
    source = open_video(video_path)
    tracker = Tracker(model, provider="cpu", height=height)
    tracker.network = network = Probe(tracker.network)
    tracker.decoder = decoder = Probe(tracker.decoder)
    tracker.poses.step = identities = Probe(tracker.poses.step)
    card = tracker.card
    model_info = {"name": card["name"], "type": card["model_type"], "topology": card["topology"]}
    times = {part: [] for part in PARTS}
    people = []
    with tempfile.TemporaryDirectory() as folder, \
            make_writer("json", Path(folder) / "tracks.json", source.info(), model_info,
                        card["skeleton"]) as writer:
        frame_iterator = source.frames(max_frames=warmup + frames)
        tracker.reset()
        for position in range(warmup + frames):
            start = time.perf_counter()
            item = next(frame_iterator, None)
            decoded = time.perf_counter()
            if item is None:
                raise SystemExit(f"{video_path}: fewer than {warmup + frames} frames")
            result = tracker.track_frame(item[2], item[0], item[1])
            writer.write(result)
            done = time.perf_counter()
            if position >= warmup:
                times["decode"].append(decoded - start)
                times["network"].append(network.seconds)
                decoding = decoder.seconds + identities.seconds
                times["decoder_tracker"].append(decoding)
                times["other"].append(done - decoded - network.seconds - decoding)
                people.append(len(result.people))
    _, _, padded = network_input_size(source.height, source.width, tracker.network.heights[0],
                                      card["stride"])
    row = {"model": Path(model).name, "model_type": card["model_type"],
           "video": Path(video_path).name, "frames": frames, "warmup": warmup,
           "network_input": list(padded), "people_mean": float(np.mean(people)),
           "shot_changes": tracker.shot_changes}
    row.update({f"{part}_ms": 1000 * float(np.mean(times[part])) for part in PARTS})
    row["total_ms"] = sum(row[f"{part}_ms"] for part in PARTS)
    row["fps"] = 1000 / row["total_ms"]
    row["network_ms_p90"] = 1000 * float(np.percentile(times["network"], 90))
    return row


def run(models, video_path, frames, warmup, height):
    rows = [measure(model, video_path, frames, warmup, height) for model in models]
    print(f"end to end on {Path(video_path).name}, height {height} (input "
          f"{rows[0]['network_input'][0]} x {rows[0]['network_input'][1]}), single scale, "
          f"{frames} timed frames after {warmup}; mean ms per frame")
    print(f"{'model':<26}{'decode':>8}{'network':>9}{'dec+trk':>9}{'other':>7}{'total':>8}"
          f"{'fps':>7}{'people':>8}")
    for row in rows:
        print(f"{row['model']:<26}{row['decode_ms']:>8.1f}{row['network_ms']:>9.1f}"
              f"{row['decoder_tracker_ms']:>9.1f}{row['other_ms']:>7.1f}{row['total_ms']:>8.1f}"
              f"{row['fps']:>7.1f}{row['people_mean']:>8.1f}")
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=DEFAULT_MODELS)
    parser.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    parser.add_argument("--frames", type=int, default=150, help="timed frames per model")
    parser.add_argument("--warmup", type=int, default=5, help="untimed frames first")
    parser.add_argument("--height", type=int, default=368, help="network input height")
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    rows = run(args.models, args.video, args.frames, args.warmup, args.height)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
