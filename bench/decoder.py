"""Decoder + tracker milliseconds per frame against the number of people, on exact oracle fields.

The fields (46 x 82 grid, a 368 x 656 input, COCO-18) of small walkers spread over the frame
(tests/oracle_sequences.py) are rendered before timing; only the Decoder and the PoseTracker
are timed, after warm-up frames that also absorb Numba's compilation. The ground truth here is
the synthetic poses themselves.

    python -m bench decoder [--people 1 2 5 ...] [--max-frames 60] [--warmup 10] [--topology B]
"""

import time

import numpy as np

from .common import add_max_frames, table

TITLE = "Decoder + tracker against the number of people"


def add_arguments(parser):
    parser.add_argument("--people", type=int, nargs="+",
                        default=[1, 2, 5, 10, 15, 20, 25, 30, 35, 40])
    add_max_frames(parser, 60, "timed frames per number of people")
    parser.add_argument("--warmup", type=int, default=10, help="untimed frames first")
    parser.add_argument("--topology", default="B", choices=["A", "B", "C"])


def measure(num_people, num_frames, warmup, topology):
    from staf_deploy.card import Skeleton
    from staf_deploy.pipeline import ASSUMED_FPS
    from staf_deploy.poses import Decoder
    from staf_deploy.skeletons import taf_links
    from staf_deploy.tracks import Detections, PoseTracker
    from tests import oracle_sequences as oracle

    poses = oracle.sequence_poses(oracle.spread_out(num_people), num_frames + warmup)
    links = taf_links(oracle.SKELETON, topology)
    fields = list(oracle.sequence_fields(poses, links))
    skeleton = Skeleton.from_dict(oracle.SKELETON)
    decoder = Decoder(skeleton, oracle.STRIDE, taf_links=links)
    tracker = PoseTracker(len(skeleton.keypoints), links, oracle.STRIDE)
    milliseconds, people, tracked = [], [], []
    for index, (heatmaps, pafs, tafs) in enumerate(fields):
        tafs = tafs if index else None  # the first frame has nothing to link to
        start = time.perf_counter()
        decoded = decoder(heatmaps, pafs, tafs, tracker.previous_poses())
        out = tracker.update(Detections(decoded.keypoints, decoded.scores), tafs,
                             index / ASSUMED_FPS)
        elapsed = 1000.0 * (time.perf_counter() - start)
        if index >= warmup:
            milliseconds.append(elapsed)
            people.append(len(out.ids))
            tracked.append(int((out.ids >= 0).sum()))
    return {"people": num_people,
            "decoded_people_mean": float(np.mean(people)),
            "tracked_people_mean": float(np.mean(tracked)),
            "ms_median": float(np.median(milliseconds)),
            "ms_p90": float(np.percentile(milliseconds, 90))}


def run(args):
    print(f"decoder + tracker on oracle fields (46 x 82 grid, topology {args.topology}), "
          f"{args.max_frames} timed frames after {args.warmup}")
    print(f"{'people':>6}{'decoded':>9}{'tracked':>9}{'median ms':>11}{'p90 ms':>9}")
    rows = []
    for count in args.people:
        row = measure(count, args.max_frames, args.warmup, args.topology)
        rows.append(row)
        print(f"{row['people']:>6}{row['decoded_people_mean']:>9.1f}"
              f"{row['tracked_people_mean']:>9.1f}{row['ms_median']:>11.2f}{row['ms_p90']:>9.2f}",
              flush=True)
    return {"frames": args.max_frames, "warmup": args.warmup, "topology": args.topology,
            "rows": rows}


def section(figures, out):
    rows = figures["rows"]
    plot(rows, out / "decoder_scaling.png")
    first, last = rows[0], rows[-1]
    lines = [
        "Only the Decoder and the PoseTracker are timed, on exact oracle fields (46 x 82 grid, "
        f"COCO-18, TAF topology {figures['topology']}) of small people spread over the frame, "
        f"{figures['frames']} timed frames after {figures['warmup']} per setting. The ground "
        "truth here is the synthetic poses themselves.",
        "",
        table(["people", "decoded", "tracked", "median ms", "p90 ms"],
              [[r["people"], f"{r['decoded_people_mean']:.1f}", f"{r['tracked_people_mean']:.1f}",
                f"{r['ms_median']:.2f}", f"{r['ms_p90']:.2f}"] for r in rows]),
        "",
    ]
    if len(rows) > 2:
        middle = next(r for r in rows if r["people"] >= last["people"] / 2)

        def per_person(a, b):
            return (b["ms_median"] - a["ms_median"]) / (b["people"] - a["people"])
        lines += [
            f"From {first['people']} to {last['people']} people the median goes from "
            f"{first['ms_median']:.2f} to {last['ms_median']:.2f} ms "
            f"({last['ms_median'] / first['ms_median']:.1f}x). Each added person costs "
            f"{per_person(first, middle):.3f} ms between {first['people']} and "
            f"{middle['people']} people and {per_person(middle, last):.3f} ms between "
            f"{middle['people']} and {last['people']}; a cost per person that rises with the "
            "count means a superlinear term. The runtime is nearly independent of the number "
            "of people only as far as the decoder stays small next to the network step (see "
            "End to end).",
            "",
        ]
    return lines + ["![decoder scaling](decoder_scaling.png)"]


def plot(rows, path):
    import matplotlib.pyplot as plt

    people = [row["people"] for row in rows]
    figure, axes = plt.subplots(figsize=(6, 4))
    axes.plot(people, [row["ms_median"] for row in rows], "o-", label="median")
    axes.plot(people, [row["ms_p90"] for row in rows], "s--", label="90th percentile")
    axes.set_xlabel("people in the frame")
    axes.set_ylabel("decoder + tracker ms per frame")
    axes.set_ylim(bottom=0)
    axes.set_title("Decoder and PoseTracker on oracle fields (46 x 82 grid)")
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
