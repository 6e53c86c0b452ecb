"""What each decoder change is worth: COCO AP on human labels and tracking on held-out cam02.

    python -m bench.experiments.decoder_on_labels [--model M.onnx] [--json F]

Variants of the decoder's options (and flip-test averaging) on Model I-B. AP: the labelled sets
of `python -m bench labelled` (human labels, pooled). Tracking: cam02.mp4 (held out from every
training run), 100 frames at 60 fps, against the pseudo-ground-truth of bench/common.py (Model
I-B at height 736 with the default decoder; no human labels exist for this clip).

Found (docs/decoder_on_labels.json, 2026-12-17, Xeon with AMX): ranking people by their summed
keypoint confidences instead of OpenPose's mean score (31.5 alone) and scoring limbs up to half
the grid's height instead of 0.35 (31.2 alone) took pooled AP from 29.9 to 32.4 together, with
cam02 unchanged (AP 77.7, MOTA 60.3, no id switch), so both are the defaults. A PAF fraction of
0.7 (OpenPose: 0.8) added 0.2 AP and 4 id switches on cam02, so it stays 0.8. Flip-test
averaging gives 37.1 AP, and on cam02 AP 81.4 and MOTA 65.9, at twice the network's cost: an
option (--flip), not the default.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

from bench.common import clip, default_model, kept_frames, pseudo_ground_truth, score
from bench.labelled import StafDetector, load_labelled, results_of, scores_by_set
from staf_deploy.pipeline import Tracker, TrackOptions
from staf_deploy.poses import DecoderOptions
from staf_deploy.video import open_video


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
        "both, --flip": replace(plain, flip=True),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=default_model())
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    labelled = load_labelled()
    cam02 = clip("cam02.mp4")
    gt_results, card = pseudo_ground_truth(cam02)
    video_info = open_video(cam02.path).info()
    rows = []
    print(f"{'variant':<46}{'AP':>6}{'AP50':>6}{'AR':>6} | cam02 {'AP':>5}{'MOTA':>6}{'IDsw':>5}")
    for name, options in variants(args.model).items():
        stills = replace(options, detect_shots=False, reidentify_by_appearance=False)
        results, _ = results_of(StafDetector(name, stills), labelled.images)
        pooled = scores_by_set(labelled, results)["pooled"]
        tracked = list(Tracker(options).track(kept_frames(cam02)))
        tracking = score(gt_results, tracked, video_info, card)
        rows.append({"variant": name, "labelled": pooled, "cam02": tracking})
        print(f"{name:<46}{pooled['AP']:6.1f}{pooled['AP50']:6.1f}{pooled['AR']:6.1f} | "
              f"{tracking['ap']:11.1f}{tracking['mota']:6.1f}{tracking['id_switches']:5d}",
              flush=True)
    if args.json:
        args.json.write_text(json.dumps({"model": Path(args.model).name, "rows": rows},
                                        indent=2) + "\n")


if __name__ == "__main__":
    main()
