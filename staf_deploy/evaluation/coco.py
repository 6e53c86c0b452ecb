"""COCO keypoint evaluation: OKS AP and AR of keypoint results against human labels.

The ground truth is COCO-style JSON with its own keypoint list in `categories` (COCO, OCHuman,
CrowdPose, AI Challenger, MHP, PoseTrack18, ...). Keypoints are mapped to COCO-17 by name.
Where the ground truth's keypoints are not COCO-17's, only the twelve limb joints (shoulders,
elbows, wrists, hips, knees, ankles) are scored: the others (head top, neck, thorax) have no
COCO-17 counterpart, and a near-miss name would be scored against the wrong point. A person
without an `area` gets 0.53 x its box area, the ratio COCO's own labels have on average (the
convention mmpose uses for these sets). Predicted keypoints inside a frame's ignore regions
(PoseTrack's `ignore_regions_x/y`) are dropped before scoring, as poseval drops them.

The ten figures are pycocotools' (`pip install "staf[eval]"`).
"""

import contextlib
import io
import json
import os

import numpy as np

from ..coco import KEYPOINTS, LIMB_JOINTS, keypoint_name, slots_of, to_coco17
from .matching import inside_any

# pycocotools' per-keypoint OKS constants, in COCO-17 order.
OKS_SIGMAS = np.array([.26, .25, .25, .35, .35, .79, .79, .72, .72, .62, .62, 1.07, 1.07, .87,
                       .87, .89, .89]) / 10.0
SUMMARY = ["AP", "AP50", "AP75", "AP_medium", "AP_large",
           "AR", "AR50", "AR75", "AR_medium", "AR_large"]
AREA_PER_BOX_AREA = 0.53


class CocoEvaluationError(Exception):
    """A ground-truth or results file that cannot be scored (one line, meant for users)."""


def scored_joints(names):
    """The COCO-17 slots a ground truth with these keypoint names is scored on."""
    normalised = [keypoint_name(n) for n in names]
    return list(KEYPOINTS) if normalised == KEYPOINTS else list(LIMB_JOINTS)


def read_ground_truth(path):
    """A COCO-style keypoint file -> (images, annotations in COCO-17, scored joint names).

    Unscored joints are zeroed, so that OKS counts only the scored ones."""
    try:
        with open(path) as file:
            data = json.load(file)
    except (OSError, ValueError) as error:
        raise CocoEvaluationError(f"{path}: cannot read ground truth ({error})") from None
    if not isinstance(data, dict) or not all(k in data for k in ("images", "annotations",
                                                                  "categories")):
        raise CocoEvaluationError(f"{path}: not COCO-style keypoint ground truth "
                                  "(needs images, annotations and categories)")
    people = [c for c in data["categories"] if c.get("keypoints")]
    if len(people) != 1:
        raise CocoEvaluationError(f"{path}: expected one category with keypoints")
    names = people[0]["keypoints"]
    scored = scored_joints(names)
    unscored = np.array([n not in scored for n in KEYPOINTS])
    slots = slots_of(names)
    images = [{key: image[key] for key in ("id", "file_name", "width", "height")}
              | {"ignore_regions": _ignore_regions(image)} for image in data["images"]]
    regions = {image["id"]: image["ignore_regions"] for image in images}
    annotations = []
    for number, annotation in enumerate(data["annotations"]):
        keypoints = to_coco17([annotation["keypoints"]], slots)[0]
        keypoints[unscored] = 0
        drop_ignored(keypoints[None], regions.get(annotation["image_id"], []))
        keypoints[keypoints[:, 2] <= 0] = 0
        keypoints[keypoints[:, 2] > 0, 2] = 2
        x, y, w, h = annotation.get("bbox") or _box_of(keypoints)
        area = annotation.get("area") or AREA_PER_BOX_AREA * w * h
        annotations.append({
            "id": number + 1, "image_id": annotation["image_id"], "category_id": 1,
            "keypoints": keypoints.ravel().tolist(), "bbox": [x, y, w, h], "area": float(area),
            "num_keypoints": int((keypoints[:, 2] > 0).sum()),
            "iscrowd": int(bool(annotation.get("iscrowd", 0)))})
    return images, annotations, scored


def _box_of(keypoints):
    found = keypoints[keypoints[:, 2] > 0, :2]
    if len(found) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    (x0, y0), (x1, y1) = found.min(axis=0), found.max(axis=0)
    return [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]


def _ignore_regions(image):
    xs, ys = image.get("ignore_regions_x") or [], image.get("ignore_regions_y") or []
    return [np.stack([x, y], axis=1).astype(np.float32) for x, y in zip(xs, ys) if len(x) >= 3]


def drop_ignored(keypoints, regions):
    """Zero the (N, 17, 3) keypoints that lie inside any ignore polygon (the even-odd rule of
    the PoseTrack matcher); returns which people keep at least one keypoint."""
    if regions:
        inside = inside_any(keypoints[..., :2].reshape(-1, 2), regions)
        keypoints[inside.reshape(keypoints.shape[:2]) & (keypoints[..., 2] > 0)] = 0
    return (keypoints[:, :, 2] > 0).any(axis=1)


def read_results(path):
    """A COCO keypoint results file: a JSON list of {image_id or file_name, keypoints (51
    numbers), score}."""
    try:
        with open(path) as file:
            results = json.load(file)
    except (OSError, ValueError) as error:
        raise CocoEvaluationError(f"{path}: cannot read results ({error})") from None
    if not isinstance(results, list) or not all(
            isinstance(r, dict) and len(r.get("keypoints", ())) == 3 * len(KEYPOINTS)
            and isinstance(r.get("score"), (int, float))
            and ("image_id" in r or "file_name" in r) for r in results):
        raise CocoEvaluationError(f"{path}: not COCO keypoint results (a list of objects with "
                                  "image_id or file_name, 51 keypoint numbers and a score)")
    return results


def with_image_ids(images, results):
    """Results that name their image by file name (as staf-track --format coco does for
    images) get the ground truth's id of the image with that file name, or with that base
    name where only one image has it."""
    by_path = {image["file_name"]: image["id"] for image in images}
    by_name = {}
    for image in images:
        by_name.setdefault(os.path.basename(image["file_name"]), []).append(image["id"])
    named = []
    for result in results:
        if "file_name" in result:
            name = result["file_name"]
            ids = [by_path[name]] if name in by_path else by_name.get(os.path.basename(name), [])
            if len(ids) != 1:
                raise CocoEvaluationError(
                    f"a result names image {name}, which " + ("the ground truth does not have"
                    if not ids else f"matches {len(ids)} ground-truth images by name"))
            result = result | {"image_id": ids[0]}
        named.append(result)
    return named


def evaluate(images, annotations, results):
    """pycocotools' ten keypoint figures (as percentages) for COCO-17 `results`, each a dict
    with image_id (or file_name), keypoints (51 numbers), score."""
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError:
        raise CocoEvaluationError("COCO evaluation needs pycocotools: "
                                  "pip install \"staf[eval]\"") from None
    by_image = {image["id"]: image for image in images}
    kept = []
    for result in with_image_ids(images, results):
        if result["image_id"] not in by_image:
            raise CocoEvaluationError(f"a result names image_id {result['image_id']}, "
                                      "which the ground truth does not have")
        keypoints = np.array(result["keypoints"], dtype=np.float64).reshape(1, 17, 3)
        if drop_ignored(keypoints, by_image[result["image_id"]]["ignore_regions"])[0]:
            kept.append(result | {"category_id": 1, "keypoints": keypoints.ravel().tolist()})
    ground_truth = COCO()
    ground_truth.dataset = {
        "images": [{k: v for k, v in image.items() if k != "ignore_regions"} for image in images],
        "annotations": annotations,
        "categories": [{"id": 1, "name": "person", "keypoints": KEYPOINTS}]}
    with contextlib.redirect_stdout(io.StringIO()):
        ground_truth.createIndex()
        if not kept:
            return dict.fromkeys(SUMMARY, 0.0)
        detections = ground_truth.loadRes(kept)
        evaluation = COCOeval(ground_truth, detections, "keypoints")
        evaluation.params.kpt_oks_sigmas = OKS_SIGMAS
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    # pycocotools gives -1 where no ground truth falls in a size range.
    return {name: 100.0 * float(value) if value >= 0 else float("nan")
            for name, value in zip(SUMMARY, evaluation.stats)}


def evaluate_files(gt_path, results_path):
    """The ten figures of a results file against a ground-truth file, and what was scored."""
    images, annotations, scored = read_ground_truth(gt_path)
    figures = evaluate(images, annotations, read_results(results_path))
    people = sum(annotation["num_keypoints"] > 0 for annotation in annotations)
    return {"figures": figures, "images": len(images), "people": people, "joints": scored}


def format_report(report):
    """The figures as lines: what was scored, then one line per figure, in percent."""
    joints = "all 17 COCO keypoints" if len(report["joints"]) == len(KEYPOINTS) else \
        f"the {len(report['joints'])} limb joints (the ground truth's skeleton is not COCO-17's)"
    lines = [f"COCO keypoint AP over {report['images']} images, {report['people']} people, "
             f"scored on {joints}"]
    lines += [f"{name:<10}{value:6.1f}" if value == value else f"{name:<10}   n/a (no such person)"
              for name, value in report["figures"].items()]
    return "\n".join(lines)
