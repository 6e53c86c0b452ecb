"""Tracking accuracy against frame rate: STAF's TAF tracking and two baselines without TAFs.

For each clip, each tested model and each frame rate (every frame, every 2nd, every 4th), the
model runs on the kept frames only (so its TAFs link frames that far apart) and PoseTracker
gives the STAF ids. The same per-frame decoded poses also go to the two baselines of bench/baselines.py
(greedy keypoint distance to the previous frame; Lucas-Kanade flow, then keypoint distance).

Ground truth: none exists for these clips, so the pseudo-ground-truth is Model I tracked by
STAF at the full frame rate and a larger input height; for a subsampled run it is restricted to
the kept frames. Both are written as PoseTrack 2018 JSON and scored by staf_deploy.evaluation
under its corrected rules (what `staf-eval --corrected` prints), which derives each
pseudo-ground-truth person's head box from its keypoints. Note the bias: the pseudo-ground-truth ids come from STAF's own tracker.

    python bench/framerate.py [MODEL.onnx ...] [--gt-model I.onnx] [--quick] [--json F]
"""

import argparse
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from baselines import KeypointDistanceTracker, LucasKanadeTracker  # noqa: E402
from end_to_end import Probe  # noqa: E402
from staf_deploy.evaluation import JOINTS, evaluate  # noqa: E402
from staf_deploy.pipeline import Tracker  # noqa: E402
from staf_deploy.results import FrameResult, Person  # noqa: E402
from staf_deploy.video import open_video  # noqa: E402
from staf_deploy.writers import make_writer  # noqa: E402

DATA = REPO.parent / "shared" / "data"
STEPS = (1, 2, 4)
TRACKERS = ("STAF (TAFs)", "keypoint distance", "Lucas-Kanade")


@dataclass
class Clip:
    path: Path
    start: int
    frames: int
    gt_height: int  # input height of the pseudo-ground-truth run


FOOTAGE = REPO / "build" / "footage"  # bench/fetch_footage.py's
CLIPS = [Clip(DATA / "vtest.avi", 0, 300, 576), Clip(DATA / "cam02.mp4", 0, 100, 736),
         Clip(FOOTAGE / "singleperson_cam01.mp4", 0, 100, 736)]
QUICK_FRAMES = {"vtest.avi": 40, "cam02.mp4": 24, "singleperson_cam01.mp4": 24}
GT_MODEL = REPO / "models" / "staf-I-B-coco18.onnx"


def kept_frames(clip, step):
    source = open_video(clip.path)
    for index, time, frame in source.frames(start=clip.start, max_frames=clip.frames):
        if (index - clip.start) % step == 0:
            yield index, time, frame


def pseudo_ground_truth(gt_model, clip):
    tracker = Tracker(gt_model, provider="cpu", height=clip.gt_height)
    return list(tracker.track(kept_frames(clip, 1))), tracker.card


def track_three_ways(model, clip, step, height):
    """{tracker name: [FrameResult]} over the clip's kept frames, all from the same poses."""
    tracker = Tracker(model, provider="cpu", height=height)
    tracker.network = network = Probe(tracker.network)
    tracker.decoder = decoder = Probe(tracker.decoder)
    baselines = {TRACKERS[1]: KeypointDistanceTracker(), TRACKERS[2]: LucasKanadeTracker()}
    results = {name: [] for name in TRACKERS}
    tracker.reset()
    for index, time, frame in kept_frames(clip, step):
        results[TRACKERS[0]].append(tracker.track_frame(frame, index, time))
        tracked = decoder.last
        # Every decoded pose in source pixels, as Tracker.track_frame maps them.
        poses = network.last.to_source(tracked.keypoints)
        np.clip(poses[..., 0], 0, frame.shape[1] - 1, out=poses[..., 0])
        np.clip(poses[..., 1], 0, frame.shape[0] - 1, out=poses[..., 1])
        for name, baseline in baselines.items():
            ids = baseline.step(poses, frame)
            people = [Person(id=int(i), score=float(s), keypoints=k.astype(np.float32))
                      for i, s, k in zip(ids, tracked.scores, poses) if i >= 0]
            results[name].append(FrameResult(index=index, time=time, people=people))
    return results


def write_posetrack(results, path, video_info, card):
    model_info = {"name": card["name"], "type": card["model_type"], "topology": card["topology"]}
    with make_writer("posetrack18", path, video_info, model_info, card["skeleton"]) as writer:
        for result in results:
            writer.write(result)


def score(gt_results, results, video_info, card, folder):
    """MOTA, id switches (summed over the 15 joints), AP, precision, recall, in percent."""
    kept = {result.index for result in results}
    gt_path, pred_path = Path(folder) / "gt.json", Path(folder) / "pred.json"
    write_posetrack([r for r in gt_results if r.index in kept], gt_path, video_info, card)
    write_posetrack(results, pred_path, video_info, card)
    # --corrected rules: poseval's would score COCO-18's absent head_top as AP 0 in Total.
    report = evaluate(gt_path, pred_path, corrected=True)
    counts = report["tracking_counts"]
    return {"mota": report["mota"]["groups"]["Total"], "ap": report["ap"]["groups"]["Total"],
            "precision": report["precision"]["groups"]["Total"],
            "recall": report["recall"]["groups"]["Total"],
            "id_switches": sum(counts[joint]["num_switches"] for joint in JOINTS),
            "tracks": len({p.id for r in results for p in r.people}),
            "head_boxes_derived": report["ground_truth"]["head_boxes_derived_from_keypoints"]}


def run(models, gt_model, height, clips):
    print_header(height)
    rows, ground_truths = [], []
    for clip in clips:
        video_info = open_video(clip.path).info()
        gt_results, card = pseudo_ground_truth(gt_model, clip)
        ground_truths.append({
            "clip": clip.path.name, "start": clip.start, "frames": len(gt_results),
            "model": Path(gt_model).name, "height": clip.gt_height,
            "people_per_frame": float(np.mean([len(r.people) for r in gt_results])),
            "tracks": len({p.id for r in gt_results for p in r.people})})
        for model in models:
            for step in STEPS:
                results = track_three_ways(model, clip, step, height)
                for name in TRACKERS:
                    with tempfile.TemporaryDirectory() as folder:
                        figures = score(gt_results, results[name], video_info, card, folder)
                    rows.append({"clip": clip.path.name, "model": Path(model).name,
                                 "step": step, "fps": video_info["fps"] / step,
                                 "frames": len(results[name]), "tracker": name, **figures})
                    print_row(rows[-1])
    for gt in ground_truths:
        print(f"pseudo-ground-truth {gt['clip']}: {gt['model']} at height {gt['height']}, "
              f"frames {gt['start']}-{gt['start'] + gt['frames'] - 1}, "
              f"{gt['people_per_frame']:.1f} people per frame, {gt['tracks']} tracks")
    return {"models": [Path(model).name for model in models], "height": height,
            "ground_truth": ground_truths, "rows": rows}


def print_header(height):
    print(f"accuracy vs frame rate, tested models at height {height}; pseudo-ground-truth as "
          "below; MOTA, AP, precision, recall in %, id switches summed over 15 joints")
    print(f"{'clip':<11}{'model':<23}{'fps':>5}{'frames':>7}  {'tracker':<19}{'MOTA':>6}"
          f"{'IDsw':>6}{'tracks':>7}{'AP':>6}{'prec':>6}{'rec':>6}")


def print_row(row):
    print(f"{row['clip']:<11}{row['model']:<23}{row['fps']:>5.1f}{row['frames']:>7}  "
          f"{row['tracker']:<19}"
          f"{row['mota']:>6.1f}{row['id_switches']:>6}{row['tracks']:>7}{row['ap']:>6.1f}"
          f"{row['precision']:>6.1f}{row['recall']:>6.1f}")


def clips_for(quick, names=None):
    clips = [c for c in CLIPS if names is None or c.path.name in names]
    if any(c.path.parent == FOOTAGE and not c.path.is_file() for c in clips):
        from fetch_footage import fetch
        fetch(FOOTAGE)
    if not quick:
        return clips
    return [Clip(c.path, c.start, QUICK_FRAMES[c.path.name], c.gt_height) for c in clips]


def main():
    from staf_models import DEFAULT_MODEL

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=[GT_MODEL, DEFAULT_MODEL],
                        help="the models tested (default: Model I and the default model)")
    parser.add_argument("--gt-model", type=Path, default=GT_MODEL,
                        help="the model whose tracks are the pseudo-ground-truth")
    parser.add_argument("--height", type=int, default=368, help="the tested model's input height")
    parser.add_argument("--quick", action="store_true", help="a few frames per clip")
    parser.add_argument("--clips", nargs="+", choices=[c.path.name for c in CLIPS],
                        help="only these clips (cam02.mp4 and singleperson_cam01.mp4 are held "
                             "out of training)")
    parser.add_argument("--json", type=Path, help="also save the figures here")
    parser.add_argument("--record", action="store_true",
                        help="store each model's STAF rows in its model card (ONNX metadata)")
    args = parser.parse_args()
    figures = run(args.models, args.gt_model, args.height, clips_for(args.quick, args.clips))
    if args.record:
        from step_latency import record
        for model in args.models:
            rows = [row for row in figures["rows"]
                    if row["model"] == Path(model).name and row["tracker"] == TRACKERS[0]]
            record(Path(model), "tracking_vs_pseudo_ground_truth",
                   {"ground_truth": figures["ground_truth"], "height": args.height,
                    "rows": rows})
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
