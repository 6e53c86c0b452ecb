"""Tracking accuracy against frame rate: STAF's TAF tracking and two baselines without TAFs.

For each clip, each tested model and each frame rate (every frame, every 2nd, every 4th), the
model runs on the kept frames only (so its TAFs link frames that far apart) and STAF gives the
ids. Every pose it decoded (FrameResult.detections, before tracking) also goes to the two
baselines of bench/baselines.py (greedy keypoint distance to the previous frame; Lucas-Kanade
flow, then keypoint distance).

Ground truth: none exists for these clips, so the pseudo-ground-truth is Model I-B tracked by
STAF at the full frame rate and a larger input height (bench/common.py); for a subsampled run
it is restricted to the kept frames. Both are written as PoseTrack 2018 JSON and scored by
staf_deploy.evaluation under its corrected rules, which derive each pseudo-ground-truth
person's head box from its keypoints. Note the bias: its ids come from STAF's own tracker.

    python -m bench framerate [--models M.onnx ...] [--clips vtest.avi ...] [--max-frames N]
"""

from pathlib import Path

from .baselines import KeypointDistanceTracker, LucasKanadeTracker
from .common import GT_MODEL, MODELS, add_max_frames, add_models, add_record, clip, \
    ground_truth_row, kept_frames, pseudo_ground_truth, record, score, table

TITLE = "Tracking accuracy against frame rate"
STEPS = (1, 2, 4)
TRACKERS = ("STAF (TAFs)", "keypoint distance", "Lucas-Kanade")
CLIP_NAMES = ("vtest.avi", "cam02.mp4", "singleperson_cam01.mp4")


def add_arguments(parser):
    add_models(parser, [MODELS[0], MODELS[1]])
    parser.add_argument("--clips", nargs="+", choices=CLIP_NAMES, default=list(CLIP_NAMES),
                        help="cam02.mp4 and singleperson_cam01.mp4 are held out of training")
    add_max_frames(parser, None, "frames per clip (default: 300 of vtest.avi, 100 of the others)")
    parser.add_argument("--height", type=int, default=368, help="the tested models' input height")
    add_record(parser, "tracking_vs_pseudo_ground_truth (STAF's rows)")


def track_three_ways(model, chosen, step, height):
    """{tracker name: [FrameResult]} over the clip's kept frames, all from the same poses."""
    from staf_deploy.pipeline import Tracker, TrackOptions
    from staf_deploy.results import FrameResult, Person

    tracker = Tracker(TrackOptions(model=model, provider="cpu", height=height))
    baselines = {TRACKERS[1]: KeypointDistanceTracker(), TRACKERS[2]: LucasKanadeTracker()}
    results = {name: [] for name in TRACKERS}
    for frame, result in tracker.track_with_frames(kept_frames(chosen, step)):
        results[TRACKERS[0]].append(result)
        poses = result.detections.keypoints  # every decoded pose, in the frame's pixels
        for name, baseline in baselines.items():
            ids = baseline.step(poses, frame)
            people = [Person(id=int(i), score=float(s), keypoints=k)
                      for i, s, k in zip(ids, result.detections.scores, poses) if i >= 0]
            results[name].append(FrameResult(index=result.index, time=result.time,
                                             people=people))
    return results


def run(args):
    from staf_deploy.video import open_video

    print(f"accuracy vs frame rate, tested models at height {args.height}; MOTA, AP, "
          "precision, recall in %, id switches summed over 15 joints")
    print(f"{'clip':<24}{'model':<23}{'fps':>5}{'frames':>7}  {'tracker':<19}{'MOTA':>6}"
          f"{'IDsw':>6}{'tracks':>7}{'AP':>6}{'prec':>6}{'rec':>6}")
    rows, ground_truths = [], []
    for name in args.clips:
        chosen = clip(name, max_frames=args.max_frames)
        video_info = open_video(chosen.path).info()
        gt_results, card = pseudo_ground_truth(chosen)
        ground_truths.append(ground_truth_row(chosen, gt_results))
        for model in args.models:
            for step in STEPS:
                results = track_three_ways(model, chosen, step, args.height)
                for tracker in TRACKERS:
                    rows.append({"clip": name, "model": Path(model).name, "step": step,
                                 "fps": video_info["fps"] / step,
                                 "frames": len(results[tracker]), "tracker": tracker,
                                 **score(gt_results, results[tracker], video_info, card)})
                    print_row(rows[-1])
    figures = {"models": [Path(model).name for model in args.models], "height": args.height,
               "ground_truth": ground_truths, "rows": rows}
    if args.record:
        for model in args.models:
            record(Path(model), "tracking_vs_pseudo_ground_truth", {
                "ground_truth": ground_truths, "height": args.height,
                "rows": [row for row in rows
                         if row["model"] == Path(model).name and row["tracker"] == TRACKERS[0]]})
    return figures


def print_row(row):
    print(f"{row['clip']:<24}{row['model']:<23}{row['fps']:>5.1f}{row['frames']:>7}  "
          f"{row['tracker']:<19}{row['mota']:>6.1f}{row['id_switches']:>6}{row['tracks']:>7}"
          f"{row['ap']:>6.1f}{row['precision']:>6.1f}{row['recall']:>6.1f}", flush=True)


def section(figures, out):
    plot(figures, out / "mota_vs_framerate.png")
    rows = figures["rows"]
    best = []
    for clip_name, model, step in dict.fromkeys((r["clip"], r["model"], r["step"]) for r in rows):
        group = [r for r in rows if (r["clip"], r["model"], r["step"]) == (clip_name, model, step)]
        top = max(group, key=lambda r: r["mota"])
        fewest = min(group, key=lambda r: r["id_switches"])
        best.append(f"- {clip_name}, {model}, 1/{step} rate: best MOTA {top['tracker']} "
                    f"({top['mota']:.1f}), fewest id switches {fewest['tracker']} "
                    f"({fewest['id_switches']})")
    return [
        f"Each tested model runs at height {figures['height']} on every frame, every 2nd and "
        "every 4th frame of each clip (its TAFs then link frames that far apart). Three "
        "trackers give ids to the same per-frame decoded poses (`FrameResult.detections`): "
        "(a) STAF, `PoseTracker` (TAF votes, then its distance fallback and occlusion memory); "
        "(b) greedy keypoint distance to the previous frame's poses; (c) the paper's "
        "Lucas-Kanade baseline: the previous frame's keypoints moved by pyramidal LK (21 x 21 "
        "window, 3 levels), then greedy keypoint distance. (b) and (c) match consecutive frames "
        "only (no occlusion memory), with a gate of half the previous pose's size "
        "(`bench/baselines.py`).",
        "",
        "**Ground truth: pseudo-ground-truth**, not human labels (none exist for these clips): "
        "the tracks of the model below, run by STAF at the full frame rate at a larger input "
        "height, written as PoseTrack 2018 JSON and scored with `staf_deploy.evaluation` under "
        "its corrected rules, which derive each person's head box from its keypoints. For a "
        "subsampled run it is restricted to the kept frames. Its ids come from STAF's own "
        "tracker, which favours (a); MOTA also counts every disagreement in the poses "
        "themselves, which all three trackers share (compare AP), so the differences between "
        "trackers come mostly from id switches. vtest.avi's frames 0-299 are training footage "
        "of the shipped Models II and III; cam02.mp4 and singleperson_cam01.mp4 are held out.",
        "",
        table(["clip", "frames", "pseudo-GT model", "height", "people per frame", "tracks"],
              [[g["clip"], f"0-{g['frames'] - 1}", g["model"], g["height"],
                f"{g['people_per_frame']:.1f}", g["tracks"]] for g in figures["ground_truth"]]),
        "",
        table(["clip", "model", "fps", "frames", "tracker", "MOTA", "id switches", "tracks",
               "AP", "precision", "recall"],
              [[r["clip"], r["model"], f"{r['fps']:g}", r["frames"], r["tracker"],
                f"{r['mota']:.1f}", r["id_switches"], r["tracks"], f"{r['ap']:.1f}",
                f"{r['precision']:.1f}", f"{r['recall']:.1f}"] for r in rows]),
        "",
        "MOTA, AP, precision and recall are the PoseTrack totals (mean over 15 joints), in %; "
        "id switches are summed over the 15 joints; tracks is the number of distinct ids "
        "reported.",
        "",
        *best,
        "",
        "![MOTA against frame rate](mota_vs_framerate.png)",
    ]


def plot(figures, path):
    import matplotlib.pyplot as plt

    rows = figures["rows"]
    clips = list(dict.fromkeys(row["clip"] for row in rows))
    models = list(dict.fromkeys(row["model"] for row in rows))
    styles = ["-", "--", ":", "-."]
    figure, axes = plt.subplots(2, len(clips), figsize=(5.5 * len(clips), 7), squeeze=False)
    for column, clip_name in enumerate(clips):
        for row_number, (metric, label) in enumerate((("mota", "MOTA (%)"),
                                                      ("id_switches", "id switches"))):
            here = axes[row_number, column]
            for model, style in zip(models, styles):
                for colour, tracker in zip(("C0", "C1", "C2"), TRACKERS):
                    points = [r for r in rows if r["clip"] == clip_name and r["model"] == model
                              and r["tracker"] == tracker]
                    here.plot([r["fps"] for r in points], [r[metric] for r in points], style,
                              marker="o", color=colour,
                              label=f"{tracker}, {model.removesuffix('.onnx')}")
            fps = sorted({r["fps"] for r in rows if r["clip"] == clip_name})
            here.set_xscale("log", base=2)
            here.set_xticks(fps, [f"{f:g}" for f in fps])
            here.minorticks_off()
            here.set_xlabel("frames per second")
            here.set_ylabel(label)
            here.set_title(clip_name)
            here.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(TRACKERS), fontsize="small")
    figure.suptitle("Tracking against frame rate (pseudo-ground-truth: "
                    f"{Path(GT_MODEL).stem} at full rate)")
    figure.tight_layout(rect=(0, 0.04 + 0.025 * len(models), 1, 1))
    figure.savefig(path, dpi=120)
    plt.close(figure)
