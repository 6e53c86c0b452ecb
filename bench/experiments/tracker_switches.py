"""What each of the tracker's switches is worth: MOTA and id switches with each one turned off.

    python -m bench.experiments.tracker_switches [--model M.onnx] [--clips vtest.avi cam02.mp4]

Variants of TrackOptions run on the same clip and model; the ground truth is the
pseudo-ground-truth of bench/common.py (Model I-B tracked at full rate and a larger height; no
human labels exist for these clips), scored by staf_deploy.evaluation.

Found (docs/tracker_switches.json, Model I-B on vtest.avi frames 0-299, before re-acquisition
replaced the 10-frame occlusion memory): the default then (occlusion memory, distance fallback)
had 324 id switches and MOTA 24.4; without occlusion memory 1235 (20.1), without the distance
fallback 485 (23.7), with neither, OpenPose's rules, 1247 (20.1). The paper's transitivity at
alpha 0.5 gave 334 (23.9), so it stays off by default. On cam02.mp4 every variant gave 0.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

from bench.common import clip, default_model, track_and_score
from staf_deploy.pipeline import TrackOptions


def variants():
    default = TrackOptions()
    tracker = default.tracker
    return {
        "default (re-acquisition 2 s, distance and looks)": default,
        "no re-acquisition (reacquire_seconds 0)":
            replace(default, tracker=replace(tracker, reacquire_seconds=0.0)),
        "no distance fallback":
            replace(default, tracker=replace(tracker, reidentify_by_distance=False)),
        "no appearance": replace(default, reidentify_by_appearance=False),
        "OpenPose STAF baseline (none of them)":
            replace(default, reidentify_by_appearance=False,
                    tracker=replace(tracker, reacquire_seconds=0.0,
                                    reidentify_by_distance=False)),
        "transitivity alpha 0.5":
            replace(default, decoder=replace(default.decoder, transitivity_alpha=0.5)),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=default_model())
    parser.add_argument("--height", type=int, default=368)
    parser.add_argument("--clips", nargs="+", default=["vtest.avi", "cam02.mp4"])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = []
    print(f"tracker switches, {args.model.name} at height {args.height}; ground truth: "
          "pseudo-ground-truth (Model I-B at full rate, larger height)")
    print(f"{'clip':<11}{'variant':<50}{'MOTA':>6}{'IDsw':>6}{'tracks':>7}")
    for name in args.clips:
        chosen = clip(name)
        for variant, options in variants().items():
            _, figures = track_and_score(replace(options, model=args.model, provider="cpu",
                                                 height=args.height), chosen)
            rows.append({"clip": name, "variant": variant, **figures})
            print(f"{name:<11}{variant:<50}{figures['mota']:>6.1f}"
                  f"{figures['id_switches']:>6}{figures['tracks']:>7}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
