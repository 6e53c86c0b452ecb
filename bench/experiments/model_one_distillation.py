"""Trained Model I candidates against the pretrained one: COCO AP on human labels and tracking on
held-out cam02, each in one pass and with --flip.

    python -m bench.experiments.model_one_distillation MODEL.onnx ... [--json F]

Each model (the shipped models/staf-I-B-coco18.onnx, the pretrained network, comes first) is
scored as decoder_on_labels scores a decoder variant: AP on the labelled sets of `python -m
bench labelled` (human labels, pooled), and cam02.mp4 (held out from every training run), 100
frames at 60 fps, against the pseudo-ground-truth of bench/common.py (the shipped Model I-B at
height 736; no human labels exist for this clip, and it favours the shipped model).

Found (docs/training/model_one_distillation.json, 2026-12-17, Xeon with AMX): see
docs/training/README.md, "Model I: distilled toward its own test-time augmentation".
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

from bench.common import MODELS, clip, track_and_score
from bench.labelled import StafDetector, load_labelled, results_of, scores_by_set
from staf_deploy.pipeline import TrackOptions


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    labelled = load_labelled()
    cam02 = clip("cam02.mp4")
    rows = []
    print(f"{'model':<52}{'AP':>6}{'AP50':>6}{'AR':>6} | cam02 {'AP':>5}{'MOTA':>6}{'IDsw':>5}")
    for model in [MODELS[0], *args.models]:
        for flip in (False, True):
            options = TrackOptions(model=model, provider="cpu", precision="fp32", flip=flip)
            stills = replace(options, detect_shots=False, reidentify_by_appearance=False)
            results, _ = results_of(StafDetector(str(model), stills), labelled.images)
            figures = scores_by_set(labelled, results)
            _, tracking = track_and_score(options, cam02)
            name = f"{model.parent.name}/{model.name}" + (" --flip" if flip else "")
            rows.append({"model": name, "flip": flip, "labelled": figures, "cam02": tracking})
            pooled = figures["pooled"]
            print(f"{name:<52}{pooled['AP']:6.1f}{pooled['AP50']:6.1f}{pooled['AR']:6.1f} | "
                  f"{tracking['ap']:11.1f}{tracking['mota']:6.1f}{tracking['id_switches']:5d}",
                  flush=True)
    if args.json:
        args.json.write_text(json.dumps({"ground_truth": {
            "labelled": "human labels, shared/data/labelled, pooled COCO OKS",
            "cam02": f"pseudo-ground-truth: {MODELS[0].name} at height {cam02.gt_height}"},
            "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
