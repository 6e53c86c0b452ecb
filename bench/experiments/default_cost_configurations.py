"""Configurations of Model I-B that cost about what the default costs: is one more accurate?

    python -m bench.experiments.default_cost_configurations [--json F]

AP on the labelled sets of `python -m bench labelled` (human labels, pooled), each image a first
frame. The network's cost grows with the input's pixels: `--flip` at height h costs about
2 (h / 368)^2 of the default's single pass at 368, so flip at 256 to 272 costs about the same.

Found (docs/default_cost_configurations.json, 2026-12-17, Xeon with AMX): none does. The default
(368, one pass) scores 32.4; --flip at 240, 256, 272 and 288 scores 26.4, 27.2, 29.6 and 32.0
(AR falls with the height, to 37.2 at 240 against the default's 45.1); one pass at 320 scores
31.9 and at 432 29.9.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

from bench.labelled import StafDetector, load_labelled, results_of, scores_by_set
from staf_deploy.pipeline import TrackOptions


def configurations():
    plain = TrackOptions(provider="cpu", precision="fp32", detect_shots=False,
                         reidentify_by_appearance=False)
    chosen = {"default (368, one pass)": plain}
    chosen.update({f"--flip --height {h}": replace(plain, flip=True, height=h)
                   for h in (240, 256, 272, 288)})
    chosen.update({f"--height {h}": replace(plain, height=h) for h in (320, 432)})
    return chosen


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    labelled = load_labelled()
    rows = []
    for name, options in configurations().items():
        height = options.height or 368
        cost = (2 if options.flip else 1) * (height / 368) ** 2
        results, _ = results_of(StafDetector(name, options), labelled.images)
        pooled = scores_by_set(labelled, results)["pooled"]
        rows.append({"configuration": name, "relative_pixels": round(cost, 2), "labelled": pooled})
        print(f"{name:<26} pixels x{cost:4.2f}  AP {pooled['AP']:5.1f}  AP50 {pooled['AP50']:5.1f}"
              f"  AR {pooled['AR']:5.1f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"ground_truth": "human labels, shared/data/labelled, "
                                                         "pooled COCO OKS", "rows": rows},
                                        indent=2) + "\n")


if __name__ == "__main__":
    main()
