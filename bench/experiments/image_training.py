"""Model I trained on labelled stills (staf-train --coco): each variant against the pretrained
network, in one run.

    python -m bench.experiments.image_training RUN_DIR ... [--json F] [--vtest-frames 300]

Each RUN_DIR holds a staf-train --coco run's staf-I-B-coco18.onnx and training.json. Per model
(the pretrained network, bench's pseudo-ground-truth model, first):
- AP on human labels: the labelled sets of `python -m bench labelled` (pooled COCO OKS AP) and
  the held-out split of train/coco/ (every eighth image, never trained on);
- cam02.mp4 tracked (held out from every run), 100 frames, AP / MOTA / id switches against the
  pseudo-ground-truth of bench/common.py (the pretrained Model I-B at height 736; it favours the
  pretrained network);
- vtest.avi: people per frame and frames per second over its first frames (staf-track's path,
  the CPU provider, after 5 untimed frames).
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

from bench.common import DATA, GT_MODEL, VTEST, clip, machine, machine_line, track_and_score
from bench.e2e import measure
from bench.labelled import StafDetector, load_labelled, plain_options
from staf_deploy.pipeline import TrackOptions
from staf_export import validation

COCO = DATA / "train" / "coco"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--vtest-frames", type=int, default=300)
    args = parser.parse_args()
    sets = {"labelled": load_labelled(), "coco_held_out": validation.load_coco_held_out(COCO)}
    cam02 = clip("cam02.mp4")
    variants = [("pretrained", GT_MODEL, None)] + [
        (run.name, run / "staf-I-B-coco18.onnx",
         json.loads((run / "training.json").read_text())) for run in args.runs]
    rows = []
    print(f"{'variant':<36}{'labelled AP':>12}{'COCO AP':>9} | cam02 {'AP':>5}{'MOTA':>6}"
          f"{'IDsw':>5} | vtest people  fps")
    for name, model, training in variants:
        detector = StafDetector(str(model), replace(plain_options(), model=str(model)))
        ap = {key: validation.pooled_ap(detector, labelled) for key, labelled in sets.items()}
        _, tracking = track_and_score(TrackOptions(model=model, provider="cpu"), cam02)
        speed = measure(model, VTEST, args.vtest_frames, 5, 368)
        row = {"variant": name, "model": str(model), "ap": ap,
               "cam02": {k: tracking[k] for k in ("ap", "mota", "id_switches")},
               "vtest": {"people_per_frame": speed["people_mean"], "fps": speed["fps"]}}
        if training:
            row["config"], row["best"] = training["config"], training["best"]
            row["command"] = training["command"]
        rows.append(row)
        print(f"{name:<36}{ap['labelled']:12.1f}{ap['coco_held_out']:9.1f} | "
              f"{tracking['ap']:11.1f}{tracking['mota']:6.1f}{tracking['id_switches']:5d} | "
              f"{speed['people_mean']:12.2f}{speed['fps']:5.1f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({
            "machine": machine_line(machine()),
            "ground_truth": {
                "labelled": "human labels, shared/data/labelled, pooled COCO OKS AP",
                "coco_held_out": "human labels, every eighth image of shared/data/train/coco",
                "cam02": f"pseudo-ground-truth: {GT_MODEL.name} at height {cam02.gt_height}"},
            "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
