"""What each decoder change is worth: COCO AP on human labels, and tracking on held-out cam02
and on vtest's crowd of small walkers.

    python -m bench.experiments.decoder_on_labels [--model M.onnx] [--json F]

Variants of the decoder's options (and flip-test averaging) on Model I-B. AP: the labelled sets
of `python -m bench labelled` (human labels, pooled). Tracking: cam02.mp4 (held out from every
training run), 100 frames at 60 fps, and vtest.avi, 300 frames, against the
pseudo-ground-truth of bench/common.py (Model I-B at a larger height with the default decoder;
no human labels exist for these clips, and this ground truth favours the default decoder),
with the decoded people per frame.

Found (docs/decoder_on_labels.json, 2026-12-17, Xeon with AMX): ranking people by their summed
keypoint confidences instead of OpenPose's mean score (31.5 alone) and scoring limbs up to half
the grid's height instead of 0.35 (31.2 alone) took pooled AP from 29.9 to 32.4 together, with
cam02 and vtest unchanged (cam02 AP 77.7, MOTA 60.3, no id switch), so both are the defaults.
A PAF fraction of 0.7 (OpenPose: 0.8) added 0.2 AP and 4 id switches on cam02, so it stays
0.8. A PAF threshold of 0.01 (OpenPose: 0.05) gave 33.6 AP (AP50 58.9 -> 63.1) and cam02 AP
78.0, MOTA 60.0; but on vtest's small walkers it decodes fewer people, 2.43 a frame against
2.72, and MOTA falls from 23.9 to 22.3 (an overlay of frames 120 and 240 showed people lost).
So it stays 0.05. Flip-test averaging gives 37.1 AP, and on cam02 AP 81.4
and MOTA 65.9, at twice the network's cost: an option (--flip), not the default.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.common import clip, default_model, track_and_score
from bench.labelled import StafDetector, load_labelled, results_of, scores_by_set
from staf_deploy.pipeline import TrackOptions
from staf_deploy.poses import DecoderOptions


CLIPS = ("cam02.mp4", "vtest.avi")


def variants(model):
    plain = TrackOptions(model=model, provider="cpu", precision="fp32")
    openpose = DecoderOptions.openpose()
    return {
        "OpenPose's score, limbs up to 0.35 (before)": replace(plain, decoder=openpose),
        "summed keypoint score": replace(plain, decoder=replace(openpose,
                                                                person_score="keypoints")),
        "limbs up to 0.5": replace(plain, decoder=replace(openpose, max_limb_length=0.5)),
        "both (the default)": plain,
        "both, PAF fraction 0.7": replace(plain, decoder=DecoderOptions(paf_min_fraction=0.7)),
        "both, PAF threshold 0.01": replace(plain, decoder=DecoderOptions(paf_threshold=0.01)),
        "both, --flip": replace(plain, flip=True),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=default_model())
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    labelled = load_labelled()
    clips = {name: clip(name) for name in CLIPS}
    rows = []
    print(f"{'variant':<46}{'AP':>6}{'AP50':>6}{'AR':>6}" + "".join(
        f" | {name[:5]} {'AP':>5}{'MOTA':>6}{'IDsw':>5}{'ppl':>5}" for name in CLIPS))
    for name, options in variants(args.model).items():
        stills = replace(options, detect_shots=False, reidentify_by_appearance=False)
        results, _ = results_of(StafDetector(name, stills), labelled.images)
        row = {"variant": name, "labelled": scores_by_set(labelled, results)["pooled"]}
        for clip_name, chosen in clips.items():
            tracked, figures = track_and_score(options, chosen)
            row[clip_name] = {**figures,
                              "detections_per_frame": float(np.mean(
                                  [len(r.detections.scores) for r in tracked]))}
        rows.append(row)
        pooled = row["labelled"]
        print(f"{name:<46}{pooled['AP']:6.1f}{pooled['AP50']:6.1f}{pooled['AR']:6.1f}" + "".join(
            f" | {row[c]['ap']:11.1f}{row[c]['mota']:6.1f}{row[c]['id_switches']:5d}"
            f"{row[c]['detections_per_frame']:5.2f}" for c in CLIPS), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"model": Path(args.model).name, "rows": rows},
                                        indent=2) + "\n")


if __name__ == "__main__":
    main()
