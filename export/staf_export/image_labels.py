"""Still images with keypoint labels, for training Model I: COCO's human labels and the teacher's
pseudo-labels, and the augmented crops drawn from them.

A labelled image holds its people (COCO-17, in pixels) and what the loss must leave out: the
boxes of people nobody labelled (COCO labels no one without keypoints, and no crowd), and around
keypoints the teacher was unsure of. Targets are drawn from the people as the pretrained network
was trained: Gaussian heatmaps and PAFs on the stride-8 grid, in COCO-18 with the neck at the
middle of the shoulders where both are labelled.

`../shared/data/train/` is read in place. A fixed split of `train/coco/` (every eighth image by
id) is held out to validate on, never trained on (`coco_split`).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from staf_deploy.coco import KEYPOINTS as COCO17
from staf_deploy.skeletons import SKELETONS
from .field_rendering import render_heatmaps, render_pafs
from .network import STRIDE

COCO18 = SKELETONS["COCO-18"]
HELD_OUT_EVERY = 8  # every eighth image of train/coco/, by id, is held out
# COCO-18 keypoint k is COCO-17 keypoint COCO18_FROM_17[k]; the neck (-1) is made.
COCO18_FROM_17 = np.array([COCO17.index(name) if name in COCO17 else -1
                           for name in COCO18["keypoints"]])
MAPPED = COCO18_FROM_17 >= 0
NECK = COCO18["keypoints"].index("neck")
SHOULDERS = [COCO17.index("left_shoulder"), COCO17.index("right_shoulder")]
MIRRORED_17 = np.array([COCO17.index(name.replace("left", "@").replace("right", "left")
                                     .replace("@", "right")) for name in COCO17])


@dataclass
class LabelledImage:
    path: Path
    people: np.ndarray  # (N, 17, 3) COCO-17 [x, y, 1 if labelled else 0], pixels
    masked_boxes: np.ndarray  # (M, 4) x0, y0, x1, y1: people the loss leaves out
    masked_points: np.ndarray  # (P, 2) x, y: unsure keypoints the loss leaves out
    source: str  # "human" or "teacher"


@dataclass
class PseudoLabelRules:
    """What of the teacher's output becomes a label."""
    keypoint_score: float = 0.4  # a keypoint this sure is a label, a less sure one is masked
    min_keypoints: int = 6  # sure keypoints a pseudo-labelled person needs; fewer: masked
    min_box_score: float = 0.4  # a less sure box is masked, never labelled
    min_mask_score: float = 0.25  # a box less sure than this is no one: neither
    same_person_iou: float = 0.4  # a teacher box overlapping a labelled one this much is them
    mask_growth: float = 1.2  # masked boxes grow by this (about their centre)


def read_coco(folder):
    """(images sorted by id, annotations by image id) of train/coco/person_keypoints.json."""
    data = json.loads((Path(folder) / "person_keypoints.json").read_text())
    by_image = {}
    for annotation in data["annotations"]:
        by_image.setdefault(annotation["image_id"], []).append(annotation)
    return sorted(data["images"], key=lambda image: image["id"]), by_image


def coco_split(images):
    """(training images, held-out images): every HELD_OUT_EVERY-th image by id is held out."""
    return ([image for n, image in enumerate(images) if n % HELD_OUT_EVERY],
            [image for n, image in enumerate(images) if not n % HELD_OUT_EVERY])


def box_iou(box, boxes):
    """IoU of one x0, y0, x1, y1 box with each of (N, 4)."""
    if len(boxes) == 0:
        return np.zeros(0)
    x0, y0 = np.maximum(box[0], boxes[:, 0]), np.maximum(box[1], boxes[:, 1])
    x1, y1 = np.minimum(box[2], boxes[:, 2]), np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    return inter / np.maximum(area(box) + area(boxes) - inter, 1e-9)


def grown(boxes, factor):
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    centre, half = (boxes[:, :2] + boxes[:, 2:]) / 2, (boxes[:, 2:] - boxes[:, :2]) / 2 * factor
    return np.concatenate([centre - half, centre + half], axis=1)


def teacher_people(teacher_image, rules, known_boxes=()):
    """The teacher's people in one image that no known box covers, as (labelled people (N, 17,
    3), masked boxes, masked points) under the rules."""
    boxes = np.asarray(teacher_image["boxes"], np.float32).reshape(-1, 5)
    keypoints = np.asarray(teacher_image["keypoints"], np.float32).reshape(-1, 17, 3)
    known = np.asarray(known_boxes, np.float32).reshape(-1, 4)
    people, masked_boxes, masked_points = [], [], []
    for box, person in zip(boxes, keypoints):
        if box[4] < rules.min_mask_score:
            continue
        if len(known) and box_iou(box[:4], known).max() >= rules.same_person_iou:
            continue
        sure = person[:, 2] >= rules.keypoint_score
        if box[4] < rules.min_box_score or sure.sum() < rules.min_keypoints:
            masked_boxes.append(box[:4])
            continue
        labelled = person.copy()
        labelled[:, 2] = sure
        labelled[~sure, :2] = 0
        people.append(labelled)
        masked_points += person[~sure, :2].tolist()
    return (np.asarray(people, np.float32).reshape(-1, 17, 3),
            grown(masked_boxes, rules.mask_growth), np.asarray(masked_points, np.float32)
            .reshape(-1, 2))


def human_labelled(folder, images, by_image, teacher_labels, rules, pseudo_labels):
    """COCO images with their human labels. The people the teacher finds that no label covers
    are masked, or, with `pseudo_labels`, labelled by the teacher where it is sure. The
    teacher's labels are keyed by path relative to the folder's parent."""
    folder, labelled = Path(folder), []
    for image in images:
        annotations = by_image.get(image["id"], [])
        people = np.array([a["keypoints"] for a in annotations], np.float32).reshape(-1, 17, 3)
        people[..., 2] = people[..., 2] > 0
        people[people[..., 2] == 0] = 0
        known = np.array([[x, y, x + w, y + h] for x, y, w, h in
                          (a["bbox"] for a in annotations)], np.float32).reshape(-1, 4)
        extra, boxes, points = teacher_people(
            teacher_labels[f"{folder.name}/{image['file_name']}"], rules, known)
        if not pseudo_labels:
            boxes = np.concatenate([boxes, grown(people_boxes(extra), rules.mask_growth)])
            extra, points = extra[:0], points[:0]
        labelled.append(LabelledImage(folder / image["file_name"], np.concatenate([people, extra]),
                                      boxes, points, "human"))
    return labelled


def teacher_labelled(root, teacher_labels, rules, exclude):
    """The images labelled by the teacher alone, less those whose path (relative to the labels'
    root) starts with `exclude`; images where it finds no one it is sure of are left out."""
    labelled = []
    for name, teacher_image in sorted(teacher_labels.items()):
        if name.startswith(exclude):
            continue
        people, boxes, points = teacher_people(teacher_image, rules)
        if len(people):
            labelled.append(LabelledImage(Path(root) / name, people, boxes, points, "teacher"))
    return labelled


def people_boxes(people):
    """(N, 4) boxes of the labelled keypoints of each person."""
    boxes = []
    for person in people:
        found = person[person[:, 2] > 0, :2]
        boxes.append([*found.min(axis=0), *found.max(axis=0)])
    return np.asarray(boxes, np.float32).reshape(-1, 4)


# -- augmented crops ---------------------------------------------------------------------------

@dataclass
class Augmentation:
    """OpenPose's: scale, rotation, crop and flip (left and right swapped); and colour."""
    crop: int = 368  # square crop side, pixels; the runtime's default height
    height: int = 368  # an image is first sized to this height, as the runtime sizes a frame
    scale_range: tuple = (0.65, 1.5)  # then scaled by a log-uniform factor in this range
    max_rotation: float = 30.0  # degrees
    flip: float = 0.5
    colour: bool = True
    centre_jitter: float = 0.3  # of the crop: the crop centres on a random person, moved by this
    sigma: float = 1.0  # grid cells: heatmap Gaussians
    paf_width: float = 1.0  # grid cells: a PAF's half-width
    mask_radius: float = 1.5  # grid cells around a masked point
    # Drawn PAFs and heatmaps are scaled by these: 1 as OpenPose draws them, or the network's
    # own calibration (image_training.fitted_target_scales).
    paf_scale: float = 1.0
    heatmap_scale: float = 1.0


def crop_matrix(image_shape, centre, rng, augmentation):
    """The 2x3 map from image pixels to the crop, and whether it mirrors."""
    a = augmentation
    scale = a.height / image_shape[0] * np.exp(rng.uniform(*np.log(a.scale_range)))
    angle = rng.uniform(-a.max_rotation, a.max_rotation)
    matrix = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle, scale)
    matrix[:, 2] += np.array([a.crop / 2, a.crop / 2]) - np.asarray(centre, np.float64)
    matrix[:, 2] += rng.uniform(-a.centre_jitter, a.centre_jitter, size=2) * a.crop
    mirror = rng.random() < a.flip
    if mirror:
        matrix = np.array([[-1.0, 0, a.crop - 1], [0, 1, 0]]) @ np.vstack([matrix, [0, 0, 1]])
    return matrix, mirror


def transform_points(points, matrix):
    points = np.asarray(points, np.float64).reshape(-1, 2)
    return points @ matrix[:, :2].T + matrix[:, 2]


def to_grid(pixels):
    """Crop pixels -> grid coordinates (a cell's centre is pixel STRIDE * j + 3.5)."""
    return (pixels + 0.5) / STRIDE - 0.5


def coco18_people(people17, matrix, mirror, crop):
    """(N, 18, 3) COCO-18 people in crop grid coordinates; absent or outside: zeros."""
    people17 = people17[:, MIRRORED_17] if mirror else people17
    grid = len(range(0, crop, STRIDE))
    xy = to_grid(transform_points(people17[..., :2], matrix)).reshape(len(people17), 17, 2)
    present = people17[..., 2] > 0
    people = np.zeros((len(people17), len(COCO18_FROM_17), 3), np.float32)
    people[:, MAPPED, :2] = xy[:, COCO18_FROM_17[MAPPED]]
    people[:, MAPPED, 2] = present[:, COCO18_FROM_17[MAPPED]]
    both = present[:, SHOULDERS].all(axis=1)
    people[both, NECK, :2] = xy[both][:, SHOULDERS].mean(axis=1)
    people[both, NECK, 2] = 1
    inside = (people[..., :2] >= 0).all(axis=-1) & (people[..., :2] <= grid - 1).all(axis=-1)
    people[~inside | (people[..., 2] <= 0)] = 0
    return people


def colour_jitter(image, rng):
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-8, 8)) % 180
    hsv[..., 1] *= rng.uniform(0.7, 1.3)
    hsv[..., 2] = hsv[..., 2] * rng.uniform(0.7, 1.3) + rng.uniform(-20, 20)
    return cv2.cvtColor(hsv.clip(0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)


def training_sample(image, labelled, rng, augmentation=Augmentation()):
    """One augmented crop: (crop (S, S, 3) uint8 BGR, targets (38 + 19, S/8, S/8) float32: PAFs
    in the pretrained network's channels, then heatmaps with background; loss weights (S/8,
    S/8): 0 where the loss leaves a person or keypoint out)."""
    a = augmentation
    if len(labelled.people):
        person = labelled.people[int(rng.integers(len(labelled.people)))]
        centre = person[person[:, 2] > 0, :2].mean(axis=0)
    else:
        centre = np.array(image.shape[1::-1], np.float64) / 2
    matrix, mirror = crop_matrix(image.shape, centre, rng, a)
    crop = cv2.warpAffine(image, matrix, (a.crop, a.crop), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(128, 128, 128))
    if a.colour:
        crop = colour_jitter(crop, rng)
    grid = (len(range(0, a.crop, STRIDE)),) * 2
    people = coco18_people(labelled.people, matrix, mirror, a.crop)
    heatmaps = render_heatmaps(people, grid, a.sigma)
    heatmaps[:-1] *= a.heatmap_scale
    heatmaps[-1] = 1 - heatmaps[:-1].max(axis=0)
    targets = np.concatenate([
        a.paf_scale * render_pafs(people, COCO18["limbs"], grid, a.paf_width,
                                  COCO18["paf_channels"]), heatmaps])
    weights = np.ones(grid, np.float32)
    for box in labelled.masked_boxes:
        corners = to_grid(transform_points([[box[0], box[1]], [box[2], box[1]],
                                            [box[0], box[3]], [box[2], box[3]]], matrix))
        x0, y0 = np.floor(corners.min(axis=0)).astype(int)
        x1, y1 = np.ceil(corners.max(axis=0)).astype(int)
        weights[max(y0, 0):max(y1 + 1, 0), max(x0, 0):max(x1 + 1, 0)] = 0
    rows, columns = np.mgrid[0:grid[0], 0:grid[1]]
    for x, y in to_grid(transform_points(labelled.masked_points, matrix)):
        weights[(columns - x) ** 2 + (rows - y) ** 2 <= a.mask_radius ** 2] = 0
    return crop, targets, weights
