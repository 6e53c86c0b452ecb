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
import re

import numpy as np

COCO17_KEYPOINTS = [
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
]
LIMB_JOINTS = COCO17_KEYPOINTS[5:]
# pycocotools' per-keypoint OKS constants, in COCO-17 order.
OKS_SIGMAS = np.array([.26, .25, .25, .35, .35, .79, .79, .72, .72, .62, .62, 1.07, 1.07, .87,
                       .87, .89, .89]) / 10.0
SUMMARY = ["AP", "AP50", "AP75", "AP_medium", "AP_large",
           "AR", "AR50", "AR75", "AR_medium", "AR_large"]
AREA_PER_BOX_AREA = 0.53


class CocoEvaluationError(Exception):
    """A ground-truth or results file that cannot be scored (one line, meant for users)."""


def keypoint_name(name):
    """'Right-shoulder', 'Right Shoulder' and 'right_shoulder' are one name."""
    return re.sub(r"[\s\-]+", "_", name.strip().lower())


def coco17_map(names):
    """For each COCO-17 slot, the index of the same-named keypoint in `names`, or -1."""
    position = {keypoint_name(n): i for i, n in enumerate(names)}
    return np.array([position.get(n, -1) for n in COCO17_KEYPOINTS], dtype=np.int64)


def scored_joints(names):
    """The COCO-17 slots a ground truth with these keypoint names is scored on."""
    normalised = [keypoint_name(n) for n in names]
    return list(COCO17_KEYPOINTS) if normalised == COCO17_KEYPOINTS else list(LIMB_JOINTS)


def to_coco17(keypoints, names):
    """(N, len(names), 3) keypoints -> (N, 17, 3) in COCO-17 order, zeros where not mapped."""
    keypoints = np.asarray(keypoints, dtype=np.float64).reshape(len(keypoints), len(names), 3)
    slots = coco17_map(names)
    out = np.zeros((len(keypoints), len(COCO17_KEYPOINTS), 3))
    out[:, slots >= 0] = keypoints[:, slots[slots >= 0]]
    return out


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
    unscored = np.array([n not in scored for n in COCO17_KEYPOINTS])
    annotations = []
    for number, annotation in enumerate(data["annotations"]):
        keypoints = to_coco17([annotation["keypoints"]], names)[0]
        keypoints[unscored] = 0
        keypoints[keypoints[:, 2] <= 0] = 0
        keypoints[keypoints[:, 2] > 0, 2] = 2
        x, y, w, h = annotation.get("bbox") or _box_of(keypoints)
        area = annotation.get("area") or AREA_PER_BOX_AREA * w * h
        annotations.append({
            "id": number + 1, "image_id": annotation["image_id"], "category_id": 1,
            "keypoints": keypoints.ravel().tolist(), "bbox": [x, y, w, h], "area": float(area),
            "num_keypoints": int((keypoints[:, 2] > 0).sum()),
            "iscrowd": int(bool(annotation.get("iscrowd", 0)))})
    images = [{key: image[key] for key in ("id", "file_name", "width", "height")}
              | {"ignore_regions": _ignore_regions(image)} for image in data["images"]]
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
    """Zero the (N, 17, 3) predicted keypoints that fall inside any ignore polygon; returns
    which people keep at least one keypoint."""
    import cv2

    for polygon in regions:
        for person in keypoints:
            for keypoint in person:
                if keypoint[2] > 0 and cv2.pointPolygonTest(
                        polygon, (float(keypoint[0]), float(keypoint[1])), False) >= 0:
                    keypoint[:] = 0
    return (keypoints[:, :, 2] > 0).any(axis=1)


def evaluate(images, annotations, results):
    """pycocotools' ten keypoint figures (as percentages) for COCO-17 `results`, each a dict
    with image_id, keypoints (51 numbers), score; and the matched OKS per ground-truth person
    at the best-scoring matching (for diagnostics)."""
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError:
        raise CocoEvaluationError("COCO evaluation needs pycocotools: "
                                  "pip install \"staf[eval]\"") from None
    by_image = {image["id"]: image for image in images}
    kept = []
    for result in results:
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
        "categories": [{"id": 1, "name": "person", "keypoints": COCO17_KEYPOINTS}]}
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
