"""Decoder + tracker milliseconds per frame against the number of people, on exact oracle fields.

The fields (46 x 82 grid, a 368 x 656 input, COCO-18, TAF topology B) are rendered before timing;
only the Decoder and PoseTracker.step are timed, after warm-up frames that also absorb Numba's compilation.

    python bench/decoder_scaling.py [--frames 60] [--warmup 10] [--out FILE.json]
"""

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import oracle_sequences as oracle  # noqa: E402
from staf_deploy.skeletons import taf_links  # noqa: E402
from staf_deploy.poses import Decoder, DecoderOptions  # noqa: E402
from staf_deploy.tracks import PoseTracker, TrackerOptions  # noqa: E402

PEOPLE = (1, 2, 5, 10, 20, 40)


def measure(num_people, num_frames, warmup, topology, decoder_options=DecoderOptions(),
            tracker_options=TrackerOptions()):
    walkers = oracle.spread_out(num_people)
    poses = oracle.sequence_poses(walkers, num_frames + warmup)
    links = taf_links(oracle.SKELETON, topology)
    fields = list(oracle.sequence_fields(poses, links))
    decoder = Decoder(oracle.SKELETON, oracle.STRIDE, decoder_options)
    tracker = PoseTracker(oracle.SKELETON, links, oracle.STRIDE, tracker_options)
    milliseconds, people, tracked = [], [], []
    for index, (heatmaps, pafs, tafs) in enumerate(fields):
        start = time.perf_counter()
        decoded = decoder(heatmaps, pafs)
        out = tracker.step(decoded.keypoints, decoded.scores, tafs if index else None)
        elapsed = 1000.0 * (time.perf_counter() - start)
        if index >= warmup:
            milliseconds.append(elapsed)
            people.append(len(out.ids))
            tracked.append(int((out.ids >= 0).sum()))
    return {
        "people": num_people,
        "visible_keypoints_per_frame": float(poses[warmup:, :, :, 2].sum(axis=(1, 2)).mean()),
        "decoded_people_mean": float(np.mean(people)),
        "tracked_people_mean": float(np.mean(tracked)),
        "ms_median": float(np.median(milliseconds)),
        "ms_p90": float(np.percentile(milliseconds, 90)),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="timed frames per setting")
    parser.add_argument("--warmup", type=int, default=10, help="untimed frames first")
    parser.add_argument("--topology", default="B", choices=["A", "B", "C"])
    parser.add_argument("--out", type=Path, help="save the figures as JSON")
    args = parser.parse_args()
    rows = [measure(n, args.frames, args.warmup, args.topology) for n in PEOPLE]
    print(f"grid {oracle.GRID_HW[0]} x {oracle.GRID_HW[1]}, topology {args.topology}, "
          f"{args.frames} timed frames after {args.warmup} warm-up, {platform.machine()}")
    print(f"{'people':>6} {'decoded':>8} {'tracked':>8} {'median ms':>10} {'p90 ms':>8}")
    for row in rows:
        print(f"{row['people']:>6} {row['decoded_people_mean']:>8.1f} "
              f"{row['tracked_people_mean']:>8.1f} {row['ms_median']:>10.2f} {row['ms_p90']:>8.2f}")
    if args.out:
        args.out.write_text(json.dumps({"grid_hw": list(oracle.GRID_HW), "topology": args.topology,
                                        "frames": args.frames, "warmup": args.warmup,
                                        "machine": platform.machine(), "results": rows}, indent=2))


if __name__ == "__main__":
    main()
