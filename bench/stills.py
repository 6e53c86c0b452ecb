"""Accuracy on single images: each model's poses on the shared stills against Model I-B
multi-scale.

A still is a video's first frame, so a recurrent model shows here what its first-frame path
gives: stage 1 and, in Image Mode, k iterations of the recurrent stage. Ground truth: none
exists for these images, so the pseudo-ground-truth is Model I-B with --multi-scale (the fields
averaged at 2x, 1x and 0.5x the height). All stills are scored together as the frames of one
sequence by staf_deploy.evaluation under its corrected rules (head boxes derived from the
keypoints), as the benchmarks score clips (bench/common.py). Note: the stills are also Video
Mode training material (moved copies, labelled by single-scale Model I), so this is not a
held-out figure.

    python -m bench.stills MODEL.onnx [...] [--height 368] [--json F]
"""

import argparse
import json
from pathlib import Path

import cv2

from .common import DATA, GT_MODEL, score

STILLS = ["basketball1.png", "basketball2.png", "messi5.jpg", "astronaut.png",
          "grace_hopper.jpg", "person.jpg", "kite.jpg",
          "Solvay_conference_1927_Version2_1280x881.jpg"]


def poses_on_stills(model, height, multi_scale=False):
    """One FrameResult per still, each from a fresh state (a first frame)."""
    from staf_deploy.pipeline import Tracker, TrackOptions

    tracker = Tracker(TrackOptions(model=model, provider="cpu", height=height,
                                   multi_scale=multi_scale))
    results = []
    for index, name in enumerate(STILLS):
        [result] = tracker.track([(index, float(index), cv2.imread(str(DATA / name)))])
        results.append(result)
    return results, tracker.card


def run(models, height):
    gt_results, card = poses_on_stills(GT_MODEL, height, multi_scale=True)
    video_info = {"path": "stills", "width": 0, "height": 0, "fps": 1.0,
                  "frame_count": len(STILLS)}
    rows = []
    print(f"stills: pseudo-ground-truth {GT_MODEL.name} multi-scale at height {height}, "
          f"{sum(len(r.people) for r in gt_results)} people on {len(STILLS)} images")
    print(f"{'model':<28}{'AP':>6}{'prec':>6}{'rec':>6}{'people':>8}")
    for model in models:
        results, _ = poses_on_stills(model, height)
        figures = score(gt_results, results, video_info, card)
        rows.append({"model": Path(model).name, "ap": figures["ap"],
                     "precision": figures["precision"], "recall": figures["recall"],
                     "people": sum(len(r.people) for r in results)})
        print(f"{rows[-1]['model']:<28}{rows[-1]['ap']:>6.1f}{rows[-1]['precision']:>6.1f}"
              f"{rows[-1]['recall']:>6.1f}{rows[-1]['people']:>8}")
    return {"ground_truth": {"model": GT_MODEL.name, "multi_scale": True, "height": height,
                             "stills": STILLS}, "rows": rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--height", type=int, default=368)
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    figures = run(args.models, args.height)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
