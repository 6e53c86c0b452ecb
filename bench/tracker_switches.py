"""What each of the tracker's switches is worth: MOTA and id switches with each one turned off.

    python bench/tracker_switches.py [--model M.onnx] [--clips vtest.avi cam02.mp4] [--json F]

Variants of TrackerOptions run on the same clip and model; the ground truth is the same
pseudo-ground-truth as bench/framerate.py (Model I tracked at full rate and a larger height;
no human labels exist for these clips), scored by staf_deploy.evaluation.
"""

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import framerate  # noqa: E402
from staf_deploy.pipeline import Tracker  # noqa: E402
from staf_deploy.tracks import TrackerOptions  # noqa: E402
from staf_deploy.video import open_video  # noqa: E402

VARIANTS = {
    "default (re-acquisition 2 s, distance and looks)": {},
    "no re-acquisition (reacquire_seconds 0)": {"reacquire_seconds": 0.0},
    "no distance fallback": {"reidentify_by_distance": False},
    "no appearance": {"reidentify_by_appearance": False},
    "OpenPose STAF baseline (none of them)": {"reacquire_seconds": 0.0,
                                              "reidentify_by_distance": False,
                                              "reidentify_by_appearance": False},
    "transitivity alpha 0.5": {"transitivity_alpha": 0.5},
}


def main():
    from staf_models import DEFAULT_MODEL

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--gt-model", type=Path, default=framerate.GT_MODEL)
    parser.add_argument("--height", type=int, default=368)
    parser.add_argument("--clips", nargs="+", default=["vtest.avi", "cam02.mp4"])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = []
    print(f"tracker switches, {args.model.name} at height {args.height}; ground truth: "
          f"pseudo-ground-truth ({args.gt_model.name} at full rate, larger height)")
    print(f"{'clip':<11}{'variant':<50}{'MOTA':>6}{'IDsw':>6}{'tracks':>7}")
    for clip in framerate.clips_for(False, args.clips):
        video_info = open_video(clip.path).info()
        gt_results, card = framerate.pseudo_ground_truth(args.gt_model, clip)
        for name, changes in VARIANTS.items():
            tracker = Tracker(args.model, provider="cpu", height=args.height,
                              options=replace(TrackerOptions(), **changes))
            results = list(tracker.track(framerate.kept_frames(clip, 1)))
            with tempfile.TemporaryDirectory() as folder:
                figures = framerate.score(gt_results, results, video_info, card, folder)
            rows.append({"clip": clip.path.name, "variant": name, **figures})
            print(f"{clip.path.name:<11}{name:<50}{figures['mota']:>6.1f}"
                  f"{figures['id_switches']:>6}{figures['tracks']:>7}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
