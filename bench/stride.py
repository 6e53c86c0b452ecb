"""Throughput from the video itself: staf-track's --stride (TrackOptions.stride).

For each clip, each tested model and each stride, the model runs on every stride-th frame
(and the last, and the frame before a cut) and every frame is written: the frames between get
the people seen on both sides, interpolated. Scored on every frame, interpolated ones
included, against the pseudo-ground-truth of bench/common.py (Model I-B tracked by STAF at the
full frame rate and the clip's larger input height; no human labels exist for these clips),
as bench/framerate.py scores it. The strides of one clip take turns in the same process,
`--repeats` times over, each on its own tracker warmed up by one untimed frame, and each
stride's fastest run counts (a shared machine's load changes as they go): fps counts written
frames per wall second from the video's first frame to the last result (video decode
included, as in staf-track), CPU s per frame the process's CPU time (all threads).

    python -m bench stride [--models M.onnx ...] [--clips cam02.mp4 vtest.avi] [--max-frames N]
"""

import time
from pathlib import Path

from .common import MODELS, add_max_frames, add_models, clip, ground_truth_row, kept_frames, \
    machine, machine_line, pseudo_ground_truth, score, table

TITLE = "Stride: the network on every N-th frame, every frame written"
STRIDES = (1, 2, 3, 4)
# cam02.mp4 is held out of training; vtest.avi's 150 frames are the 2x speed check's.
CLIP_FRAMES = {"cam02.mp4": 100, "vtest.avi": 150}


def add_arguments(parser):
    add_models(parser, [MODELS[0]])
    parser.add_argument("--clips", nargs="+", choices=list(CLIP_FRAMES), default=list(CLIP_FRAMES))
    add_max_frames(parser, None, "frames per clip (default: 100 of cam02.mp4, 150 of vtest.avi)")
    parser.add_argument("--height", type=int, default=368, help="the tested models' input height")
    parser.add_argument("--strides", nargs="+", type=int, default=list(STRIDES))
    parser.add_argument("--repeats", type=int, default=2,
                        help="timed runs of each stride, taking turns; the fastest counts")


def warmed_tracker(model, chosen, stride, height):
    from staf_deploy.pipeline import Tracker, TrackOptions

    tracker = Tracker(TrackOptions(model=model, provider="cpu", height=height, stride=stride))
    _, _, first = next(kept_frames(chosen))
    tracker.track_frame(first)  # untimed; track() starts afresh
    return tracker


def timed_tracking(tracker, chosen):
    """([FrameResult] of every frame of the clip, wall seconds, CPU seconds)."""
    wall, cpu = time.perf_counter(), time.process_time()
    results = list(tracker.track(kept_frames(chosen)))
    return results, time.perf_counter() - wall, time.process_time() - cpu


def fastest_runs(trackers, chosen, repeats):
    """{stride: (results, wall seconds, CPU seconds)}: the trackers take turns `repeats` times;
    each stride's fewest seconds (its results are the same every time)."""
    runs = {}
    for _ in range(repeats):
        for stride, tracker in trackers.items():
            results, wall, cpu = timed_tracking(tracker, chosen)
            first = runs.get(stride, (results, wall, cpu))
            runs[stride] = first[0], min(wall, first[1]), min(cpu, first[2])
    return runs


def run(args):
    from staf_deploy.pipeline import stride_for_fps
    from staf_deploy.video import open_video

    print(f"stride on {machine_line(machine())}; tested models at height {args.height}; "
          f"fastest of {args.repeats} runs; MOTA, AP in %, id switches summed over 15 joints")
    print(f"{'clip':<12}{'model':<23}{'stride':>7}{'run':>9}{'fps':>7}{'CPU s/f':>9}"
          f"{'MOTA':>7}{'AP':>7}{'IDsw':>6}{'tracks':>7}")
    rows, ground_truths, auto = [], [], {}
    for name in args.clips:
        chosen = clip(name, frames=CLIP_FRAMES[name], max_frames=args.max_frames)
        video_info = open_video(chosen.path).info()
        auto[name] = {"video_fps": video_info["fps"], "stride": stride_for_fps(video_info["fps"])}
        gt_results, card = pseudo_ground_truth(chosen)
        ground_truths.append(ground_truth_row(chosen, gt_results))
        for model in args.models:
            trackers = {stride: warmed_tracker(model, chosen, stride, args.height)
                        for stride in args.strides}
            for stride, (results, wall, cpu) in fastest_runs(trackers, chosen,
                                                             args.repeats).items():
                rows.append({"clip": name, "model": Path(model).name, "stride": stride,
                             "frames": len(results),
                             "frames_run": sum(r.network_ran for r in results),
                             "seconds": wall, "fps": len(results) / wall,
                             "cpu_s_per_frame": cpu / len(results),
                             **score(gt_results, results, video_info, card)})
                print_row(rows[-1])
    return {"models": [Path(model).name for model in args.models], "height": args.height,
            "repeats": args.repeats, "machine": machine(), "ground_truth": ground_truths,
            "auto": auto, "rows": rows}


def print_row(row):
    print(f"{row['clip']:<12}{row['model']:<23}{row['stride']:>7}"
          f"{row['frames_run']:>4}/{row['frames']:<4}{row['fps']:>7.2f}"
          f"{row['cpu_s_per_frame']:>9.3f}{row['mota']:>7.1f}{row['ap']:>7.1f}"
          f"{row['id_switches']:>6}{row['tracks']:>7}", flush=True)


def against_stride_one(rows):
    """Each row with its speed-up (wall and CPU) and its MOTA as a share of stride 1's and
    the change from it, on the same clip and model."""
    first = {(r["clip"], r["model"]): r for r in rows if r["stride"] == 1}
    compared = []
    for row in rows:
        one = first.get((row["clip"], row["model"]))
        compared.append({**row, **({
            "speed_up": row["fps"] / one["fps"],
            "cpu_speed_up": one["cpu_s_per_frame"] / row["cpu_s_per_frame"],
            "mota_share": row["mota"] / one["mota"] if one["mota"] else None,
            "mota_change": row["mota"] - one["mota"],
        } if one else {})})
    return compared


def section(figures, out):
    rows = against_stride_one(figures["rows"])
    auto_lines = []
    for row in rows:
        chosen = figures["auto"][row["clip"]]
        if row["stride"] == chosen["stride"] and "mota_change" in row:
            auto_lines.append(
                f"- {row['clip']} at {chosen['video_fps']:g} fps, {row['model']}: `--stride "
                f"auto` picks {chosen['stride']}: MOTA {row['mota']:.1f} "
                f"({row['mota_change']:+.1f} against stride 1)")
    return [
        f"Each tested model runs at height {figures['height']} on every N-th frame of each "
        "clip (`--stride N`; also the last frame, and the frame before a cut), and every frame "
        "is written: the frames between get each person seen on both sides with the same id, "
        "keypoints interpolated linearly in time (found on both sides only), marked "
        "`interpolated`. Scored on every frame against the **pseudo-ground-truth** (the model "
        "below at the full frame rate and a larger height, as in the frame-rate section; its ids "
        "come from STAF's own tracker), under the corrected rules. fps: frames written per wall "
        "second, video decode included; CPU s per frame: the process's CPU time (all threads); "
        f"the strides took turns, each one's fastest of {figures['repeats']} runs counting. "
        f"Machine: {machine_line(figures['machine'])}.",
        "",
        table(["clip", "frames", "pseudo-GT model", "height", "people per frame", "tracks"],
              [[g["clip"], f"0-{g['frames'] - 1}", g["model"], g["height"],
                f"{g['people_per_frame']:.1f}", g["tracks"]] for g in figures["ground_truth"]]),
        "",
        table(["clip", "model", "stride", "network ran on", "fps", "CPU s per frame",
               "speed-up (wall, CPU)", "MOTA", "MOTA / stride 1's", "AP", "id switches",
               "tracks"],
              [[r["clip"], r["model"], r["stride"], f"{r['frames_run']} of {r['frames']}",
                f"{r['fps']:.2f}", f"{r['cpu_s_per_frame']:.3f}",
                f"{r['speed_up']:.2f}x, {r['cpu_speed_up']:.2f}x" if "speed_up" in r else "",
                f"{r['mota']:.1f}",
                f"{100 * r['mota_share']:.0f} %" if r.get("mota_share") is not None else "",
                f"{r['ap']:.1f}", r["id_switches"], r["tracks"]] for r in rows]),
        "",
        "MOTA and AP are the PoseTrack totals (mean over 15 joints), in %; id switches are "
        "summed over the 15 joints; tracks is the number of distinct ids reported.",
        "",
        *auto_lines,
    ]
