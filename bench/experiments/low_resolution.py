"""Low-resolution sources: does upscaling a small frame to the network's height cost accuracy?

The input height follows the people (staf_deploy.scale): the model card's curve is accuracy
against the person's size in network pixels, whatever the source's own resolution, so a small
frame is upscaled as far as its people ask (a 240-pixel video runs at 520, over 2x). This
tests that on human labels: every photo of shared/data/labelled and of the held-out split of
train/coco is shrunk by each --factors (cv2.INTER_AREA) and run at fixed heights and with the
default (--height auto), its keypoints mapped back to the photo's pixels and scored by pooled
OKS AP against the photo's labels. At a shrink of 0.5, a height of 464 runs the same network
input as the full photo at 464, from half the pixels: the difference is what the lost
resolution costs, and the upscale (network height over the shrunk photo's) says how far the
frame was stretched.

    python -m bench.experiments.low_resolution [--factors 1 0.5 0.33]
        [--heights 232 296 368 464 576 auto] [--json F]

Found (docs/low_resolution.log, 2026-12-25, a 2-core AMD EPYC with AVX-512), AP on labelled /
held-out, the held-out split's median upscale in brackets:

| shrink | 232 | 296 | 368 | 464 | 576 | auto |
|---|---|---|---|---|---|---|
| 1 (as labelled) | 22.8 / 34.4 (0.5) | 29.4 / 40.9 (0.6) | 32.4 / 43.1 (0.8) | 27.9 / 40.0 (1.0) | 23.9 / 35.2 (1.2) | **36.9 / 48.4** |
| 0.5 | 21.9 / 33.4 (1.0) | 27.6 / 39.7 (1.2) | 32.8 / 43.9 (1.5) | 26.3 / 43.2 (1.9) | 22.4 / 38.8 (2.4) | **36.5 / 47.2** |
| 0.33 | 20.5 / 32.5 (1.5) | 29.1 / 37.8 (1.9) | 27.9 / 40.0 (2.3) | 23.9 / 39.5 (2.9) | 18.0 / 31.5 (3.7) | **34.6 / 42.6** |

Upscaling does not cost accuracy on its own: at half resolution every height up to about 2x
upscale scores within 1.8 AP of the full photo at the same height, and above it at 368 on both
sets and at 464 and 576 on the held-out split; so a cap on the upscale has no ground to stand
on. A third of the resolution loses 0.3 to 5.9 AP at the same height: detail is gone, and no
height brings it back. At every shrink the default beats the best fixed height, by 2.6 to 5.5
AP, so the curve in network pixels chooses well for small frames too.
"""

import argparse
import json

import cv2
import numpy as np

from bench.common import DATA


def shrunk(frame, factor):
    return frame if factor == 1 else cv2.resize(frame, None, fx=factor, fy=factor,
                                                interpolation=cv2.INTER_AREA)


def to_photo_pixels(keypoints, small_shape, photo_shape):
    """COCO-17 keypoints (N, 17, 3) of the shrunk photo, in the photo's pixels."""
    scale_y, scale_x = photo_shape[0] / small_shape[0], photo_shape[1] / small_shape[1]
    keypoints = keypoints.copy()
    present = keypoints[:, :, 2] > 0
    keypoints[:, :, 0] = np.where(present, (keypoints[:, :, 0] + 0.5) * scale_x - 0.5, 0.0)
    keypoints[:, :, 1] = np.where(present, (keypoints[:, :, 1] + 0.5) * scale_y - 0.5, 0.0)
    return keypoints


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--factors", nargs="+", type=float, default=[1.0, 0.5, 0.33])
    parser.add_argument("--heights", nargs="+", default=["232", "296", "368", "464", "576",
                                                         "auto"])
    parser.add_argument("--json", type=str)
    args = parser.parse_args()

    from bench.common import machine, machine_line
    from bench.labelled import StafDetector, load_labelled
    from staf_deploy.evaluation import coco
    from staf_deploy.pipeline import TrackOptions
    from staf_export.validation import coco_results, load_coco_held_out

    machine_name = machine_line(machine())
    print(machine_name, flush=True)
    sets = {"labelled": load_labelled(),
            "coco-held-out": load_coco_held_out(DATA / "train" / "coco")}
    rows = []
    for factor in args.factors:
        for height in args.heights:
            fixed = None if height == "auto" else int(height)
            detector = StafDetector(height, TrackOptions(provider="cpu", height=fixed,
                                                         detect_shots=False,
                                                         reidentify_by_appearance=False))
            row = {"factor": factor, "height": height}
            for set_name, labelled in sets.items():
                results, upscales = [], []
                for image in labelled.images:
                    photo = cv2.imread(str(image["path"]))
                    small = shrunk(photo, factor)
                    keypoints, scores = detector.detect(small)
                    results += coco_results(image["id"], to_photo_pixels(
                        keypoints, small.shape, photo.shape), scores)
                    if fixed:
                        upscales.append(fixed / small.shape[0])
                figures = coco.evaluate(labelled.images, labelled.annotations, results)
                row[set_name] = {"AP": figures["AP"], "AR": figures["AR"],
                                 "median_upscale": float(np.median(upscales)) if upscales else None}
            if fixed is None:
                row["passes"] = detector.tracker.passes.summary()
            rows.append(row)
            print(f"shrink {factor:.2f} height {height:>4}: " + "  ".join(
                f"{s} AP {row[s]['AP']:5.1f} AR {row[s]['AR']:5.1f}"
                + (f" (upscale {row[s]['median_upscale']:.2f})" if fixed else "")
                for s in sets) + (f"  {row['passes']}" if fixed is None else ""), flush=True)
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"machine": machine_name, "rows": rows}, out, indent=2)


if __name__ == "__main__":
    main()
