"""Accuracy against human labels: COCO OKS AP of each configuration on ../shared/data/labelled.

The sets are mmpose's small test sets, labelled by people (see shared/data/MANIFEST.md): COCO,
OCHuman, CrowdPose, PoseTrack18, AI Challenger, MHP, ExLPose and JHMDB, as COCO-style JSON with
their own keypoint lists. They are read in place and never trained on. Each image is a first
frame (fresh recurrent state); every decoded person is a result (as `staf-track --format coco`
writes them), scored by staf_deploy.evaluation.coco: keypoints mapped to COCO-17 by name, only
the limbs where a set's skeleton is not COCO-17. Figures per set and pooled (all sets as one
evaluation). A first frame is where Models II and III start, not where they run: they are also
scored at the last of N showings of each still (--showings, default 8), a video standing still,
where their recurrent state has settled (with a keyframe every K frames, at most K showings:
the K + 1-th would be a first frame again). Peers (bench/peers/: YOLO11n-pose, MoveNet MultiPose)
run on the same images in the same run. The findings part says where the default's AP goes:
keypoints not found and placed, people missed by size, false positives and fragments, and how
well the person score ranks them.

    python -m bench labelled [--models M.onnx ...] [--no-peers] [--showings N] [--record]

--record stores each model's own figures (default decoder, one pass) in its card, under
measured.labelled (Models II and III: also under each_still_shown_N_times).
"""

import datetime
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from staf_export import validation
from staf_export.validation import SETS, Labelled, coco_results  # noqa: F401 (re-exported)

from .common import (DATA, MODELS, add_models, add_record, machine, machine_line, read_card,
                     record, table)

TITLE = "Accuracy on human labels"
LABELLED = DATA / "labelled"
COLUMNS = ("AP", "AP50", "AP75", "AR")


def unavailable():
    if not LABELLED.is_dir():
        return f"no human-labelled sets at {LABELLED}"
    try:
        import pycocotools  # noqa: F401
    except ImportError:
        return "pycocotools is not installed (pip install \".[eval]\")"
    return None


def add_arguments(parser):
    add_models(parser, MODELS)
    parser.add_argument("--no-peers", action="store_true", help="leave out the peer models")
    parser.add_argument("--showings", type=int, default=8,
                        help="Models II and III are also scored at the last of this many "
                             "showings of each still (default 8)")
    add_record(parser, "labelled")


def load_labelled():
    return validation.load_labelled(LABELLED)


class StafDetector:
    """Every decoded person of one STAF configuration on an image seen as a first frame, or,
    with `showings` over 1, at the last of that many showings of it (a video standing still:
    where a recurrent model's state settles)."""

    def __init__(self, name, options, recorded_in=None, showings=1):
        from staf_deploy.coco import slots_of
        from staf_deploy.pipeline import Tracker

        self.name, self.showings = name, showings
        self.recorded_in = recorded_in  # the model whose card takes these figures, if any
        self.tracker = Tracker(replace(options, stills=showings == 1))
        self.slots = slots_of(self.tracker.card.skeleton.keypoints)

    def detect(self, image):
        """(COCO-17 keypoints, scores) at the last showing."""
        *_, last = self.shown(image, [self.showings])
        return last

    def shown(self, image, counts):
        """(COCO-17 keypoints, scores) at each showing in `counts` (ascending, at most
        `showings`), all in one run from a fresh state."""
        from staf_deploy.coco import to_coco17

        self.tracker.reset()
        for showing in range(1, counts[-1] + 1):
            detections = self.tracker.track_frame(image).detections
            if showing in counts:
                yield to_coco17(detections.keypoints, self.slots), detections.scores


def pooled_ap_by_showings(labelled, model, showings):
    """The pooled AP of `model` (plain_options) at the last of each count of showings in
    `showings` (ascending), every count from one run of showings per still; for Model I, which
    keeps no fields from frame to frame, the first count only."""
    counts = list(showings)
    detector = StafDetector(str(model), replace(plain_options(), model=str(model)),
                            showings=counts[-1])
    if detector.tracker.card.model_type == "I":
        counts = counts[:1]
    results = {count: [] for count in counts}
    for image in labelled.images:
        shown = detector.shown(cv2.imread(str(image["path"])), counts)
        for count, (keypoints, scores) in zip(counts, shown):
            results[count] += coco_results(image["id"], keypoints, scores)
    return [scores_by_set(labelled, results[count])["pooled"]["AP"] for count in counts]


def settled_showings(showings, keyframe_every):
    """The showing to score a recurrent model at: the last of `showings`, or, where a keyframe
    every K steps starts its state afresh (showing K + 1 is a first frame again), the last
    before one, if that comes sooner: the longest its state runs on in a video."""
    return min(showings, keyframe_every or showings)


def plain_options():
    """One model on the CPU provider, each image on its own: no shots, no looks."""
    from staf_deploy.pipeline import TrackOptions

    return TrackOptions(provider="cpu", detect_shots=False, reidentify_by_appearance=False)


def staf_configurations(models):
    from staf_deploy.poses import DecoderOptions

    plain = plain_options()
    default = models[0]
    configurations = [(f"{Path(m).stem} (default decoder)", replace(plain, model=m), m)
                      for m in models]
    configurations.insert(1, (f"{Path(default).stem}, OpenPose's person score and thresholds",
                              replace(plain, model=default, decoder=DecoderOptions.openpose()),
                              None))
    configurations.insert(2, (f"{Path(default).stem} --flip",
                              replace(plain, model=default, flip=True), None))
    configurations.insert(3, (f"{Path(default).stem} --multi-scale",
                              replace(plain, model=default, multi_scale=True), None))
    configurations.insert(4, (f"{Path(default).stem} --multi-scale --flip",
                              replace(plain, model=default, multi_scale=True, flip=True),
                              None))
    return configurations


def results_of(detector, images):
    """COCO results of a detector on the images, and its mean seconds per image."""
    results, seconds = [], 0.0
    for image in images:
        frame = cv2.imread(str(image["path"]))
        start = time.perf_counter()
        keypoints, scores = detector.detect(frame)
        seconds += time.perf_counter() - start
        results += coco_results(image["id"], keypoints, scores)
    return results, seconds / len(images)


def scores_by_set(labelled, results):
    from staf_deploy.evaluation import coco

    rows = {"pooled": coco.evaluate(labelled.images, labelled.annotations, results)}
    for name in SETS:
        images, annotations = labelled.subset(name)
        ids = {image["id"] for image in images}
        rows[name] = coco.evaluate(images, annotations, [r for r in results if r["image_id"] in ids])
    return rows


def run(args):
    from bench.peers import load_peers

    labelled = load_labelled()
    people = sum(a["num_keypoints"] > 0 for a in labelled.annotations)
    print(f"{len(labelled.images)} images, {people} labelled people, {len(SETS)} sets")
    detectors = [StafDetector(*configuration) for configuration in staf_configurations(args.models)]
    for model in args.models:
        card = read_card(model)
        if card["model_type"] != "I":
            showings = settled_showings(args.showings, card.get("keyframe_every"))
            detectors.append(StafDetector(f"{Path(model).stem}, each still shown {showings} times",
                                          replace(plain_options(), model=model), model, showings))
    if not args.no_peers:
        detectors += load_peers()
    rows, records = [], {}
    for detector in detectors:
        results, seconds = results_of(detector, labelled.images)
        figures = scores_by_set(labelled, results)
        rows.append({"name": detector.name, "seconds_per_image": seconds,
                     "showings": getattr(detector, "showings", 1), "figures": figures})
        pooled = figures["pooled"]
        print(f"{detector.name:<58}" + "".join(f"{c} {pooled[c]:5.1f}  " for c in COLUMNS)
              + f"{1000 * seconds:6.0f} ms/image", flush=True)
        if len(rows) == 1:
            findings = where_ap_goes(labelled, results)
        if args.record and getattr(detector, "recorded_in", None):
            entry = records.setdefault(detector.recorded_in, {
                "ground_truth": f"human labels: shared/data/labelled, {len(SETS)} sets, "
                                f"{len(labelled.images)} images, {people} people",
                "metric": "COCO OKS (pycocotools), COCO-17 by name, limbs only where a set's "
                          "skeleton is not COCO-17",
                "command": "python -m bench labelled --record",
                "date": datetime.date.today().isoformat(),
                "machine": machine_line(machine())})
            scores = {"pooled": {c: round(figures["pooled"][c], 1) for c in COLUMNS},
                      "ap_per_set": {name: round(figures[name]["AP"], 1) for name in SETS}}
            if detector.showings == 1:
                entry.update(scores)
            else:
                entry[f"each_still_shown_{detector.showings}_times"] = scores
    for model, entry in records.items():
        record(Path(model), "labelled", entry)
    return {"images": len(labelled.images), "people": people, "sets": list(SETS), "rows": rows,
            "findings": findings}


def where_ap_goes(labelled, results):
    """For the first configuration: each labelled person's best-matching result by OKS."""
    from staf_deploy.coco import KEYPOINTS
    from staf_deploy.evaluation import coco

    by_image = {}
    for result in results:
        by_image.setdefault(result["image_id"], []).append(result)
    k = 2 * coco.OKS_SIGMAS
    absent, errors, found_sizes, missed_sizes, matched = (np.zeros(17), [[] for _ in range(17)],
                                                          [], [], set())
    visible = np.zeros(17)
    for annotation in labelled.annotations:
        if annotation["num_keypoints"] == 0:
            continue
        truth = np.array(annotation["keypoints"]).reshape(17, 3)
        seen = truth[:, 2] > 0
        best, best_oks = None, 0.0
        for number, result in enumerate(by_image.get(annotation["image_id"], [])):
            guess = np.array(result["keypoints"]).reshape(17, 3)
            distance2 = ((guess[:, :2] - truth[:, :2]) ** 2).sum(axis=1)
            oks = np.exp(-distance2 / (2 * annotation["area"] * k * k))[seen].mean()
            if oks > best_oks:
                best, best_oks = (annotation["image_id"], number, guess), oks
        size = float(np.sqrt(annotation["area"]))
        (found_sizes if best_oks >= 0.5 else missed_sizes).append(size)
        if best is None or best_oks < 0.5:
            continue
        matched.add(best[:2])
        guess = best[2]
        for joint in np.flatnonzero(seen):
            visible[joint] += 1
            if guess[joint, 2] <= 0:
                absent[joint] += 1
            else:
                errors[joint].append(float(np.hypot(*(guess[joint, :2] - truth[joint, :2]))
                                           / size))
    unmatched = [r for image, rs in by_image.items() for n, r in enumerate(rs)
                 if (image, n) not in matched]
    fragment_sizes = [int((np.array(r["keypoints"]).reshape(17, 3)[:, 2] > 0).sum())
                      for r in unmatched]
    matched_scores = [by_image[i][n]["score"] for i, n in matched]
    unmatched_scores = [r["score"] for r in unmatched]
    ranked_above = np.mean([[u > m for u in unmatched_scores] for m in matched_scores]) \
        if matched_scores and unmatched_scores else 0.0
    bins = [0, 64, 128, 256, 10**6]
    by_size = [{"sizes": f"{lo}-{hi if hi < 10**6 else ''} px",
                "found": sum(lo <= s < hi for s in found_sizes),
                "missed": sum(lo <= s < hi for s in missed_sizes)}
               for lo, hi in zip(bins, bins[1:])]
    return {
        "limbs_only": limbs_only_figures(labelled, results),
        "joints": [{"joint": name, "labelled": int(visible[j]),
                    "not_found": float(absent[j] / visible[j]) if visible[j] else None,
                    "median_error": float(np.median(errors[j])) if errors[j] else None}
                   for j, name in enumerate(KEYPOINTS)],
        "people_by_size": by_size,
        "false_positives": len(unmatched),
        "false_positives_under_6_keypoints": sum(n < 6 for n in fragment_sizes),
        "unmatched_ranked_above_matched": float(ranked_above)}


def limbs_only_figures(labelled, results):
    """Pooled figures with every set scored on the twelve limb joints, COCO-17's own included:
    against the pooled row, what scoring the head keypoints where a set has COCO-17's costs or
    gains (the sets that are not COCO-17 are scored on the limbs already)."""
    from staf_deploy.coco import KEYPOINTS, LIMB_JOINTS
    from staf_deploy.evaluation import coco

    head = np.array([name not in LIMB_JOINTS for name in KEYPOINTS])
    annotations = []
    for annotation in labelled.annotations:
        keypoints = np.array(annotation["keypoints"], dtype=np.float64).reshape(-1, 3)
        keypoints[head] = 0
        annotations.append(annotation | {"keypoints": keypoints.ravel().tolist(),
                                         "num_keypoints": int((keypoints[:, 2] > 0).sum())})
    figures = coco.evaluate(labelled.images, annotations, results)
    return {c: figures[c] for c in COLUMNS}


def section(figures, out):
    lines = [f"{figures['images']} images with {figures['people']} people labelled by hand, "
             f"from {len(figures['sets'])} sets ({', '.join(figures['sets'])}); ground truth: "
             "human labels. COCO OKS AP (pycocotools), keypoints mapped to COCO-17 by name, "
             "limbs only where a set's skeleton is not COCO-17. Pooled: all sets as one "
             "evaluation. Each image is a first frame (in the rows \"each still shown N times\", "
             "the last of N showings of it); every decoded person is a result.", ""]
    lines += [table(["configuration", *COLUMNS, "ms/image"],
                   [[row["name"], *(f"{row['figures']['pooled'][c]:.1f}" for c in COLUMNS),
                     f"{1000 * row['seconds_per_image']:.0f}"] for row in figures["rows"]])]
    lines += ["", "AP per set:", ""]
    lines += [table(["configuration", *figures["sets"]],
                   [[row["name"], *(f"{row['figures'][s]['AP']:.1f}" for s in figures["sets"])]
                    for row in figures["rows"]])]
    findings = figures["findings"]
    lines += ["", f"Where the AP goes ({figures['rows'][0]['name']}): for each labelled person, "
              "the result with the best OKS; a person is found at OKS 0.5 or more. Error: "
              "distance to the label over the square root of the person's area.", ""]
    lines += [table(["joint", "labelled", "not found", "median error"],
                   [[j["joint"], j["labelled"],
                     "" if j["not_found"] is None else f"{100 * j['not_found']:.0f} %",
                     "" if j["median_error"] is None else f"{j['median_error']:.3f}"]
                    for j in findings["joints"]])]
    lines += [""]
    lines += [table(["person size (sqrt area)", "found", "missed"],
                   [[b["sizes"], b["found"], b["missed"]] for b in findings["people_by_size"]])]
    limbs = findings["limbs_only"]
    lines += ["", "Scored on the twelve limb joints only, in every set (COCO-17's head keypoints "
              "left out too): " + ", ".join(f"{c} {limbs[c]:.1f}" for c in COLUMNS) + "."]
    lines += ["", f"Results matching no labelled person: {findings['false_positives']} "
              f"({findings['false_positives_under_6_keypoints']} of them with under 6 keypoints); "
              f"an unmatched result outscores a matched one in "
              f"{100 * findings['unmatched_ranked_above_matched']:.0f} % of pairs."]
    return lines
