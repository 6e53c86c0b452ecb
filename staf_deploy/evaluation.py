"""PoseTrack evaluation: per-joint AP at PCKh@0.5 and per-joint MOTA, MOTP, precision, recall.

Our own implementation of the PoseTrack protocol, checked against the official evaluator
(poseval) in tests/test_poseval_parity.py. It has two sets of rules:

* the default, `corrected=False`, computes what poseval computes, its quirks included, so that
  the numbers can be compared with published ones;
* `corrected=True` fixes poseval's bugs (the README's Evaluating section lists every difference
  and which way it moves each number).

Input. Ground truth and predictions are PoseTrack 2017 `annolist` JSON or PoseTrack 2018
COCO-style JSON, a file or a folder with one file per sequence (paired by file name). 2018
keypoints are read by the names in `categories` where given, else by PoseTrack's 17-slot order;
the 15 PoseTrack joints are kept (`POSETRACK17_JOINTS`). Frames are paired by image name, else by
`frame_id`; a warning says where poseval, which pairs them by position, would pair them
otherwise, and where poseval would reject an input that is read here.

Distances. For a ground-truth person with head box diagonal D the head size is 0.6 * D; a
predicted joint is within PCKh@0.5 of the same ground-truth joint when |pred - gt| / head size
<= 0.5. Points inside a frame's ignore regions are removed from both sides, and a person left
without points is dropped.

Pose estimation (AP). Every (ground-truth, predicted) pair of people in a frame gets a PCKh
score: joints within threshold over the ground-truth person's joints. A predicted joint is a
true positive when its person is matched and the joint is within threshold of the matched
person's joint; every ground-truth joint is a positive. Per joint, detections over all frames
are ranked by score, and AP is the area under the monotone precision/recall steps (VOC style).

Tracking. Per sequence and joint, one `motmetrics.MOTAccumulator` is fed the frames in order:
objects are the ground-truth people with the joint, hypotheses the predicted track ids with it,
distances the normalised ones where <= 0.5 (NaN elsewhere). Counts are summed over sequences;
MOTA = 1 - (misses + switches + false positives) / objects, precision = matches / (matches +
false positives), recall = matches / objects, in percent.

Pseudo-ground-truth (e.g. our own tracker's output) may have no head boxes. A ground-truth
person without one gets the square head box of `derived_head_box`. A person whose keypoints
give none (all at one point) is dropped, and so is the prediction matched to it (matched with
the median head size of the sequence's other people), as an ignore region would drop it.
"""

import glob
import json
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .skeletons import POSETRACK17_JOINTS, POSETRACK18_KEYPOINTS

JOINTS = POSETRACK17_JOINTS
JOINT_GROUPS = {
    "Head": ("head_bottom", "nose", "head_top"),
    "Shoulder": ("left_shoulder", "right_shoulder"),
    "Elbow": ("left_elbow", "right_elbow"),
    "Wrist": ("left_wrist", "right_wrist"),
    "Hip": ("left_hip", "right_hip"),
    "Knee": ("left_knee", "right_knee"),
    "Ankle": ("left_ankle", "right_ankle"),
}
PCKH_THRESHOLD = 0.5
HEAD_SIZE_FACTOR = 0.6
TRACKING_METRICS = ("mota", "motp", "precision", "recall")
HEAD_BOX_RULE = (
    "square head box of side |head_top - head_bottom|, else 2 |nose - head_bottom|, "
    "else 0.6 |left_shoulder - right_shoulder|, else 1/8 of the longer side of the keypoints' box")
# poseval's limits: a score it puts in for a missing one, and the track ids it accepts.
POSEVAL_MISSING_SCORE = -9999
POSEVAL_MAX_TRACK_ID = 10000
POSEVAL_SEQUENCE_TYPES = ("mpii", "bonn", "mpiinew")

_JOINT = {name: index for index, name in enumerate(JOINTS)}


class EvaluationError(Exception):
    """Input that cannot be evaluated; the message says what and where."""


@dataclass
class Pose:
    track_id: int | None
    joints: np.ndarray  # (15, 2) x, y in pixels; NaN where the joint is absent
    scores: np.ndarray  # (15,) keypoint scores; NaN where absent (always for ground truth)
    head_size: float = float("nan")  # 0.6 * head box diagonal; NaN when there is no head box
    head_box_derived: bool = False  # the file says its head box was derived from keypoints

    @property
    def present(self):
        return ~np.isnan(self.joints[:, 0])


@dataclass
class Frame:
    name: str
    frame_id: int | None
    labelled: bool
    people: list  # list[Pose]
    ignore_regions: list = field(default_factory=list)  # polygons, each (N, 2)
    listed: int = 0  # people listed in the file, with or without points (poseval drops on 0)


@dataclass
class Sequence:
    name: str
    source: str  # the file it was read from
    frames: list  # list[Frame] in file order
    warnings: list = field(default_factory=list)  # what poseval would do differently


# ---------------------------------------------------------------------------------------------
# Reading


def read_sequences(path, predictions=False, corrected=False):
    """Sequences from a PoseTrack 2017 or 2018 JSON file, or a folder of them, by file stem.

    With `predictions` every joint must carry a score (by default, as poseval does, a missing
    one is read as -9999 with a warning). Folders are read in poseval's order (the directory's
    own), or sorted by name with `corrected`.
    """
    path = Path(path)
    if path.is_dir():
        files = [Path(name) for name in glob.glob(os.path.join(glob.escape(str(path)), "*.json"))]
        if corrected:
            files.sort()
        if not files:
            raise EvaluationError(f"no .json files in folder {path}")
    elif path.is_file():
        files = [path]
    else:
        raise EvaluationError(f"no such file or folder: {path}")
    return {file.stem: _read_sequence_file(file, predictions, corrected) for file in files}


def _read_sequence_file(path, predictions, corrected):
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as error:
        raise EvaluationError(f"cannot read {path}: {error}") from None
    except json.JSONDecodeError as error:
        raise EvaluationError(f"{path} is not valid JSON: {error}") from None
    except RecursionError:
        raise EvaluationError(f"{path} is nested too deeply to be PoseTrack JSON") from None
    if isinstance(data, dict) and "annolist" in data:
        layout, read = "PoseTrack 2017", _read_annolist
    elif isinstance(data, dict) and "images" in data and "annotations" in data:
        layout, read = "PoseTrack 2018", _read_coco_style
    else:
        raise EvaluationError(
            f"{path} is neither PoseTrack 2017 ('annolist') nor PoseTrack 2018 "
            "('images' and 'annotations') JSON")
    sequence = Sequence(path.stem, str(path), [])
    reader = _Reader(predictions, corrected)
    try:
        sequence.frames = list(read(data, reader))
    except EvaluationError as error:
        raise EvaluationError(f"{path}: {error}") from None
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, OverflowError) as error:
        raise EvaluationError(
            f"{path} is not valid {layout} JSON ({type(error).__name__}: {error})") from None
    names = [frame.name for frame in sequence.frames]
    if len(set(names)) != len(names):
        twice = next(name for name in names if names.count(name) > 1)
        raise EvaluationError(f"{path}: frame {twice!r} appears twice")
    for frame in sequence.frames:
        _check_unique_track_ids(frame, path)
    sequence.warnings = [f"{path}: {warning}" for warning in reader.warnings]
    return sequence


class _Reader:
    """Field checks shared by both layouts; collects what poseval would do otherwise."""

    def __init__(self, predictions, corrected):
        self.predictions = predictions
        self.corrected = corrected
        self.warnings = []
        self._warned = set()

    def warn(self, message, kind=None):
        """Add a warning, once per message, or once per kind where given."""
        kind = kind or message
        if kind not in self._warned:
            self._warned.add(kind)
            self.warnings.append(message)

    def coordinate(self, value, frame_name):
        number = float(_scalar(value))
        if not np.isfinite(number):
            raise EvaluationError(f"a keypoint or head box in frame {frame_name!r} has coordinate {number}")
        return number

    def score(self, value, frame_name):
        value = _scalar(value) if value is not None and value != [] else None
        if value is None:
            if not self.predictions:
                return np.nan
            if self.corrected:
                raise EvaluationError(
                    f"a predicted joint in frame {frame_name!r} has no score (PoseTrack 2018: "
                    "'scores' per annotation; 2017: 'score' per point)")
            self.warn(f"predicted joints without a score are ranked last with score "
                      f"{POSEVAL_MISSING_SCORE}, as poseval does")
            return float(POSEVAL_MISSING_SCORE)
        score = float(value)
        if not np.isfinite(score):
            raise EvaluationError(f"a keypoint score in frame {frame_name!r} is {score}")
        return score

    def track_id(self, record):
        track_id = record.get("track_id")
        if track_id is None or track_id == []:
            return None
        track_id = int(_scalar(track_id))
        if track_id >= POSEVAL_MAX_TRACK_ID:
            self.warn(f"track id {track_id} is >= {POSEVAL_MAX_TRACK_ID}, which poseval rejects",
                      kind="track_id")
        return track_id


def _read_annolist(data, reader):
    for entry in data["annolist"]:
        name = _image_name(entry["image"][0]["name"])
        people = []
        rects = entry.get("annorect") or []
        for rect in rects:
            annopoints = rect.get("annopoints") or []
            if not annopoints or "point" not in annopoints[0]:
                continue  # no point list: poseval removes such a person
            joints, scores = _empty_joints()
            for point in annopoints[0]["point"] or []:
                joint = _joint_id(point["id"], name)
                joints[joint] = (reader.coordinate(point["x"], name),
                                 reader.coordinate(point["y"], name))
                scores[joint] = reader.score(point.get("score"), name)
            head_box = [rect.get(key) for key in ("x1", "y1", "x2", "y2")]
            head_size = float("nan")
            if None not in head_box and [] not in head_box:
                x1, y1, x2, y2 = (reader.coordinate(value, name) for value in head_box)
                head_size = _head_size(x1, y1, x2, y2)
            people.append(Pose(reader.track_id(rect), joints, scores, head_size))
        regions = [
            np.array([[float(_scalar(p["x"])), float(_scalar(p["y"]))] for p in region["point"]])
            for region in entry.get("ignore_regions") or []
        ]
        labelled = bool(_scalar(entry.get("is_labeled", [1])))
        yield Frame(name, None, labelled, people, regions, listed=len(rects))


def _image_name(name):
    if not isinstance(name, str):
        raise EvaluationError(f"an image name is {name!r}, not a string")
    return name


def _joint_id(value, frame_name):
    value = _scalar(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) \
            or not 0 <= value < len(JOINTS):
        raise EvaluationError(
            f"a point in frame {frame_name!r} has id {value!r}; PoseTrack 2017 ids are 0 to "
            f"{len(JOINTS) - 1}")
    return int(value)


def _read_coco_style(data, reader):
    slot_joints = _slot_joints(data.get("categories"), reader)
    frames = {}
    for image in data["images"]:
        name = _image_name(image.get("file_name") or str(image["frame_id"]))
        frame_id = image.get("frame_id")
        regions = [
            np.column_stack([np.asarray(xs, float), np.asarray(ys, float)])
            for xs, ys in zip(image.get("ignore_regions_x") or [], image.get("ignore_regions_y") or [])
        ]
        labelled = bool(_scalar(image.get("is_labeled", True)))
        if image["id"] in frames:
            raise EvaluationError(f"image id {image['id']!r} appears twice")
        frames[image["id"]] = Frame(name, None if frame_id is None else int(frame_id), labelled,
                                    [], regions)
        if not reader.corrected and image.get("file_name") and not _poseval_reads_name(name):
            reader.warn(f"poseval cannot read this file: file_name {name!r} is not PoseTrack-style "
                        "('NNNNNN_mpii_.../NNNNNN.jpg')", kind="file_name")
    for annotation in data["annotations"]:
        if annotation["image_id"] not in frames:
            raise EvaluationError(
                f"annotation refers to image_id {annotation['image_id']!r}, which no image has")
        frame = frames[annotation["image_id"]]
        frame.listed += 1
        keypoints = np.asarray(annotation.get("keypoints") or np.zeros(3 * len(slot_joints)), float)
        keypoints = keypoints.reshape(len(slot_joints), 3)
        given_scores = annotation.get("scores") or None
        joints, scores = _empty_joints()
        for slot, joint in enumerate(slot_joints):
            x, y, visibility = keypoints[slot]
            if joint is None or (x == 0 and y == 0 and visibility == 0):
                continue
            joints[joint] = reader.coordinate(x, frame.name), reader.coordinate(y, frame.name)
            score = given_scores[slot] if given_scores is not None else None
            scores[joint] = reader.score(score, frame.name)
        head_size = float("nan")
        if annotation.get("bbox_head"):
            x, y, width, height = (reader.coordinate(value, frame.name) for value in annotation["bbox_head"])
            head_size = _head_size(x, y, x + width, y + height)
        frame.people.append(Pose(reader.track_id(annotation), joints, scores, head_size,
                                 bool(annotation.get("bbox_head_derived"))))
    yield from frames.values()


def _slot_joints(categories, reader):
    """The joint index of each keypoint slot (None for the ears and unknown names)."""
    names = None
    if isinstance(categories, list) and categories and isinstance(categories[0], dict):
        names = categories[0].get("keypoints")
    if not names:
        reader.warn("no keypoint names in 'categories', which poseval needs: slots read in "
                    "PoseTrack's 17-slot order")
        names = POSETRACK18_KEYPOINTS
    if not all(isinstance(name, str) for name in names):
        raise EvaluationError("the keypoint names in 'categories' are not all strings")
    missing = [name for name in JOINTS if name not in names]
    if missing:
        reader.warn(f"poseval rejects this file: 'categories' lacks {', '.join(missing)} "
                    "(COCO keypoint names?); read by name, those joints are absent")
    return [_JOINT.get(name) for name in names]


def _poseval_reads_name(file_name):
    parts = os.path.basename(os.path.dirname(file_name)).split("_")
    frame = os.path.basename(file_name).split(".")[0]
    return (len(parts) > 1 and parts[0].isdigit() and parts[1] in POSEVAL_SEQUENCE_TYPES
            and frame.isdigit() and int(frame) < 10000)


def _head_size(x1, y1, x2, y2):
    return HEAD_SIZE_FACTOR * float(np.linalg.norm(np.subtract([x2, y2], [x1, y1])))


def _empty_joints():
    return np.full((len(JOINTS), 2), np.nan), np.full(len(JOINTS), np.nan)


def _scalar(value):
    """PoseTrack 2017 wraps single values in one-element lists; accept either."""
    return value[0] if isinstance(value, list) else value


def _check_unique_track_ids(frame, path):
    track_ids = [person.track_id for person in frame.people if person.track_id is not None]
    for track_id in set(track_ids):
        if track_ids.count(track_id) > 1:
            raise EvaluationError(f"{path}: track id {track_id} appears twice in frame {frame.name!r}")


# ---------------------------------------------------------------------------------------------
# Head boxes for pseudo-ground-truth


def derived_head_box(joints):
    """[x, y, w, h] of a square head box from a person's (15, 2) joints, NaN where absent.

    Side: |head_top - head_bottom|, else 2 |nose - head_bottom|, else 0.6 |left_shoulder -
    right_shoulder|, else 1/8 of the longer side of the box around the keypoints; centred on
    the head keypoints present, else on the keypoints' box. None when every rule gives 0.
    """
    def length(a, b):
        return float(np.linalg.norm(joints[_JOINT[a]] - joints[_JOINT[b]]))

    present = joints[~np.isnan(joints[:, 0])]
    if len(present) == 0:
        return None
    low, high = present.min(axis=0), present.max(axis=0)
    sides = [length("head_top", "head_bottom"), 2 * length("nose", "head_bottom"),
             0.6 * length("left_shoulder", "right_shoulder"), float(np.max(high - low)) / 8]
    side = next((side for side in sides if side > 0), None)
    if side is None:
        return None
    head = joints[[_JOINT[name] for name in JOINT_GROUPS["Head"]]]
    head = head[~np.isnan(head[:, 0])]
    centre = head.mean(axis=0) if len(head) else (low + high) / 2
    return [float(centre[0] - side / 2), float(centre[1] - side / 2), side, side]


def _head_size_from_box(box):
    x, y, width, height = box
    return _head_size(x, y, x + width, y + height)


# ---------------------------------------------------------------------------------------------
# Evaluation


def evaluate(gt_path, pred_path, tracking=True, corrected=False):
    """Read ground truth and predictions (files or folders) and evaluate them; see evaluate_sequences."""
    if tracking:
        _import_motmetrics()  # a missing extra fails now, not after reading every file
    ground_truth = read_sequences(gt_path, corrected=corrected)
    predictions = read_sequences(pred_path, predictions=True, corrected=corrected)
    if Path(gt_path).is_file() and Path(pred_path).is_file():
        # Two files are one sequence, whatever their names.
        (pred_sequence,) = predictions.values()
        predictions = {name: pred_sequence for name in ground_truth}
    return evaluate_sequences(ground_truth, predictions, tracking, corrected)


def evaluate_sequences(ground_truth, predictions, tracking=True, corrected=False):
    """The report: AP and, with `tracking`, MOTA/MOTP/precision/recall, per joint and grouped.

    Both arguments map sequence name -> Sequence (as read_sequences returns them), in the order
    poseval would take them.
    """
    _check_same_sequences(ground_truth, predictions)
    warnings = []
    for sequences in (ground_truth, predictions):
        for sequence in sequences.values():
            warnings += [warning for warning in sequence.warnings if warning not in warnings]
    head_boxes = {"derived": 0, "dropped": 0, "predictions_dropped": 0}
    frames_by_sequence = {}
    for name in ground_truth:
        frames, sequence_warnings = _frame_pairs(
            ground_truth[name], predictions[name], head_boxes, corrected)
        frames_by_sequence[name] = frames
        warnings += sequence_warnings
    report = {
        "rules": "corrected" if corrected else "poseval",
        "warnings": warnings,
        "ground_truth": {
            "pseudo": any(head_boxes.values()),
            "head_box_rule": HEAD_BOX_RULE,
            "head_boxes_derived_from_keypoints": head_boxes["derived"],
            "people_dropped_without_head_box": head_boxes["dropped"],
            "predictions_dropped_with_them": head_boxes["predictions_dropped"],
        },
        "sequences": len(frames_by_sequence),
        "labelled_frames": sum(len(frames) for frames in frames_by_sequence.values()),
    }
    if corrected:
        report["ap"] = _grouped(_corrected_average_precision(frames_by_sequence), skip_nan=True)
    else:
        report["ap"] = _grouped(_poseval_average_precision(frames_by_sequence), skip_nan=False)
        report["warnings"] += [
            f"{joint} is absent from the ground truth: poseval scores its AP 0 and counts it in "
            "Total (--corrected leaves it out)"
            for joint, positives in zip(JOINTS, _positives(frames_by_sequence)) if positives == 0]
    if tracking:
        metrics, counts, tracking_warnings = _tracking_metrics(frames_by_sequence, corrected)
        report["warnings"] += tracking_warnings
        report.update({name: _grouped(values, skip_nan=corrected) for name, values in metrics.items()})
        report["tracking_counts"] = {
            joint: {name: int(values[index]) for name, values in counts.items()}
            for index, joint in enumerate(JOINTS)
        }
    return report


def _check_same_sequences(ground_truth, predictions):
    without_prediction = sorted(set(ground_truth) - set(predictions))
    without_ground_truth = sorted(set(predictions) - set(ground_truth))
    if without_prediction:
        raise EvaluationError(
            f"no prediction file for ground-truth sequence(s): {', '.join(without_prediction)}")
    if without_ground_truth:
        raise EvaluationError(
            f"no ground-truth file for predicted sequence(s): {', '.join(without_ground_truth)}")


@dataclass
class _FramePair:
    gt_people: list
    pred_people: list
    distances: np.ndarray  # (G, P, 15) normalised distances, NaN where a side lacks the joint


def _frame_pairs(gt_sequence, pred_sequence, head_boxes, corrected):
    """The frames to score, in order, and warnings about poseval's pairing by position."""
    pred_frames, warnings = _paired_predictions(gt_sequence, pred_sequence)
    borrowed_head_size = _median_head_size(gt_sequence)
    if corrected:
        order = _frame_order(gt_sequence.frames)
    else:
        order = list(range(len(gt_sequence.frames)))
    pairs = []
    for index in order:
        gt_frame = gt_sequence.frames[index]
        if corrected and not gt_frame.labelled:
            continue
        if not corrected and gt_frame.listed == 0:
            continue  # poseval drops ground-truth frames with nobody in them
        pred_frame = pred_frames[index]
        pred_people = pred_frame.people if pred_frame else []
        gt_people, pred_people = _sized_people(
            gt_frame.people, pred_people, borrowed_head_size, head_boxes)
        if gt_frame.ignore_regions:
            gt_people = _outside_ignore_regions(gt_people, gt_frame.ignore_regions)
            pred_people = _outside_ignore_regions(pred_people, gt_frame.ignore_regions)
        pairs.append(_FramePair(gt_people, pred_people, _normalised_distances(gt_people, pred_people)))
    return pairs, warnings


def _paired_predictions(gt_sequence, pred_sequence):
    """The prediction frame (or None) for each ground-truth frame, by name, else by frame_id."""
    by_name = {frame.name: frame for frame in pred_sequence.frames}
    by_id = {frame.frame_id: frame for frame in pred_sequence.frames if frame.frame_id is not None}
    paired, used = [], set()
    for gt_frame in gt_sequence.frames:
        pred_frame = by_name.get(gt_frame.name)
        if pred_frame is None and gt_frame.frame_id is not None:
            pred_frame = by_id.get(gt_frame.frame_id)
        paired.append(pred_frame)
        if pred_frame is not None:
            used.add(id(pred_frame))
    unknown = [frame.name for frame in pred_sequence.frames if id(frame) not in used]
    if unknown:
        raise EvaluationError(
            f"{pred_sequence.source}: {len(unknown)} frame(s) not in the ground truth of "
            f"sequence {gt_sequence.name!r}, e.g. {unknown[0]!r}")
    warnings = []
    gt_count, pred_count = len(gt_sequence.frames), len(pred_sequence.frames)
    if pred_count != gt_count:
        warnings.append(
            f"sequence {gt_sequence.name!r}: {pred_count} prediction frames for {gt_count} "
            "ground-truth frames, which poseval rejects (missing frames are scored as empty here)")
    else:
        for position, (gt_frame, pred_frame) in enumerate(zip(gt_sequence.frames, paired)):
            if pred_frame is not pred_sequence.frames[position]:
                warnings.append(
                    f"sequence {gt_sequence.name!r}: poseval pairs frames by position and would "
                    f"score this input differently (ground-truth frame {position} is "
                    f"{gt_frame.name!r}, prediction frame {position} is "
                    f"{pred_sequence.frames[position].name!r})")
                break
    return paired, warnings


def _frame_order(frames):
    """Frame indices by frame_id where every frame has one, else by natural order of names."""
    if all(frame.frame_id is not None for frame in frames):
        return sorted(range(len(frames)), key=lambda index: frames[index].frame_id)
    return sorted(range(len(frames)), key=lambda index: _natural_order(frames[index].name))


def _natural_order(name):
    return [(0, int(part), "") if part.isdigit() else (1, 0, part) for part in re.split(r"(\d+)", name)]


def _median_head_size(sequence):
    """The median head size of the sequence's ground-truth people, derived where missing."""
    sizes = []
    for frame in sequence.frames:
        for person in frame.people:
            box = None if person.head_size > 0 else derived_head_box(person.joints)
            sizes.append(_head_size_from_box(box) if box else person.head_size)
    sizes = [size for size in sizes if size > 0]
    return float(np.median(sizes)) if sizes else float("nan")


def _sized_people(gt_people, pred_people, borrowed_head_size, counts):
    """Ground truth with a head size each (derived where missing), and the predictions left.

    A person whose keypoints give no head box is dropped with the prediction matched to it,
    matched as if it had the sequence's median head size.
    """
    sized, unsized = [], []
    for person in gt_people:
        if person.head_size > 0 or not person.present.any():
            counts["derived"] += person.head_box_derived
            sized.append(person)
            continue
        box = derived_head_box(person.joints)
        if box is None:
            unsized.append(person)
            continue
        sized.append(replace(person, head_size=_head_size_from_box(box)))
        counts["derived"] += 1
    if unsized:
        counts["dropped"] += len(unsized)
        if pred_people and borrowed_head_size > 0:
            stand_ins = sized + [replace(person, head_size=borrowed_head_size) for person in unsized]
            matches = _match_best_pairs_first(
                stand_ins, _normalised_distances(stand_ins, pred_people))
            dropped = {pred for pred, gt in matches.items() if gt >= len(sized)}
            counts["predictions_dropped"] += len(dropped)
            pred_people = [person for index, person in enumerate(pred_people) if index not in dropped]
    return sized, pred_people


def _outside_ignore_regions(people, regions):
    kept = []
    for person in people:
        inside = _inside_any(person.joints, regions)
        if inside.any():
            joints, scores = person.joints.copy(), person.scores.copy()
            joints[inside], scores[inside] = np.nan, np.nan
            person = replace(person, joints=joints, scores=scores)
        if person.present.any():
            kept.append(person)
    return kept


def _inside_any(points, polygons):
    """Even-odd rule; NaN points are never inside."""
    inside = np.zeros(len(points), bool)
    x, y = points[:, :1], points[:, 1:]
    for polygon in polygons:
        x1, y1 = polygon[:, 0], polygon[:, 1]
        x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            crossing_x = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        crossings = ((y1 > y) != (y2 > y)) & (x < crossing_x)
        inside |= crossings.sum(axis=1) % 2 == 1
    return inside


def _normalised_distances(gt_people, pred_people):
    if not gt_people or not pred_people:
        return np.full((len(gt_people), len(pred_people), len(JOINTS)), np.nan)
    gt_joints = np.stack([person.joints for person in gt_people])
    pred_joints = np.stack([person.joints for person in pred_people])
    head_sizes = np.array([person.head_size for person in gt_people])
    offsets = gt_joints[:, None] - pred_joints[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.linalg.norm(offsets, axis=-1) / head_sizes[:, None, None]


def _pckh(gt_people, distances):
    """(G, P) share of each ground-truth person's joints within threshold of each prediction."""
    within = distances <= PCKH_THRESHOLD
    gt_joint_counts = np.array([max(person.present.sum(), 1) for person in gt_people])
    return within.sum(axis=2) / gt_joint_counts[:, None]


def _match_best_pairs_first(gt_people, distances):
    """Greedy one-to-one matching, best PCKh first; returns {pred index: gt index}.

    Equal scores go to the pair whose matching joints lie closer, so that the order of people
    in the input cannot change the result.
    """
    pckh = _pckh(gt_people, distances)
    distance_of_matching_joints = np.where(distances <= PCKH_THRESHOLD, distances, 0).sum(axis=2)
    matches, used_gt = {}, set()
    for flat in np.lexsort((distance_of_matching_joints.ravel(), -pckh.ravel())):
        gt_index, pred_index = (int(index) for index in np.unravel_index(flat, pckh.shape))
        if pckh[gt_index, pred_index] <= 0:
            break
        if gt_index not in used_gt and pred_index not in matches:
            matches[pred_index] = gt_index
            used_gt.add(gt_index)
    return matches


def _match_best_ground_truth_only(gt_people, distances):
    """poseval's matching: each prediction keeps only its best ground-truth person (the first
    of equals); each ground-truth person then takes the first of its best remaining predictions."""
    pckh = _pckh(gt_people, distances)
    predictions = np.arange(pckh.shape[1])
    best_gt = np.argmax(pckh, axis=0)
    kept = np.zeros_like(pckh)
    kept[best_gt, predictions] = pckh[best_gt, predictions]
    chosen = np.argmax(kept, axis=1)
    return {int(chosen[gt]): gt for gt in range(len(gt_people)) if kept[gt, chosen[gt]] > 0}


def _positives(frames_by_sequence):
    """Ground-truth joints per joint."""
    return sum((person.present for frames in frames_by_sequence.values() for pair in frames
                for person in pair.gt_people), np.zeros(len(JOINTS)))


def _detections(frames_by_sequence, corrected):
    """Per joint: scores and true/false labels of the predicted joints in order, and positives."""
    scores = [[] for _ in JOINTS]
    labels = [[] for _ in JOINTS]
    match = _match_best_pairs_first if corrected else _match_best_ground_truth_only
    for frames in frames_by_sequence.values():
        for pair in frames:
            within = pair.distances <= PCKH_THRESHOLD
            matches = match(pair.gt_people, pair.distances) if pair.gt_people and pair.pred_people else {}
            for pred_index, person in enumerate(pair.pred_people):
                gt_index = matches.get(pred_index)
                for joint in np.flatnonzero(person.present):
                    scores[joint].append(person.scores[joint])
                    labels[joint].append(gt_index is not None and within[gt_index, pred_index, joint])
    return scores, labels, _positives(frames_by_sequence)


def _corrected_average_precision(frames_by_sequence):
    scores, labels, positives = _detections(frames_by_sequence, corrected=True)
    return np.array([average_precision(scores[joint], labels[joint], positives[joint])
                     for joint in range(len(JOINTS))])


def _poseval_average_precision(frames_by_sequence):
    scores, labels, positives = _detections(frames_by_sequence, corrected=False)
    return np.array([poseval_average_precision(scores[joint], labels[joint], positives[joint])
                     for joint in range(len(JOINTS))])


def average_precision(scores, labels, positives):
    """VOC-style AP in percent of detections ranked by score, tied scores forming one
    threshold; NaN when there are no positives."""
    if positives == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores, float), kind="stable")
    ranked_scores = np.asarray(scores, float)[order]
    true_positives = np.cumsum(np.asarray(labels, bool)[order])
    last_of_each_score = np.append(ranked_scores[1:] != ranked_scores[:-1], True)[: len(order)]
    detections = np.arange(1, len(order) + 1)[last_of_each_score]
    true_positives = true_positives[last_of_each_score]
    return _area_under_steps(true_positives / positives, true_positives / detections)


def poseval_average_precision(scores, labels, positives):
    """AP as poseval computes it: detections ranked one by one in the order of numpy's
    default argsort, reversed (so tied scores are ranked by position); 0 when there are no
    detections, NaN when there are detections but no positives."""
    if len(scores) == 0:
        return 0.0
    order = np.array(scores, float).argsort()[::-1]
    true_positives = np.cumsum(np.asarray(labels, bool)[order])
    with np.errstate(divide="ignore", invalid="ignore"):
        recall = true_positives / np.float64(positives)
    return _area_under_steps(recall, true_positives / np.arange(1, len(order) + 1))


def _area_under_steps(recall, precision):
    recall = np.concatenate([[0], recall, [1]])
    precision = np.concatenate([[0], precision, [0]])
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.flatnonzero(recall[1:] != recall[:-1])
    return float(100 * np.sum((recall[steps + 1] - recall[steps]) * precision[steps + 1]))


def _import_motmetrics():
    try:
        import motmetrics
    except ImportError as error:  # the `eval` extra: the tracking runtime does not need it
        raise EvaluationError(
            f"the tracking metrics need motmetrics and pandas ({error}): "
            "pip install 'staf[eval]', or pass --no-tracking for AP only") from None
    return motmetrics


def _tracking_metrics(frames_by_sequence, corrected):
    motmetrics = _import_motmetrics()

    counted = ("num_objects", "num_misses", "num_switches", "num_false_positives", "num_detections")
    counts = {name: np.zeros(len(JOINTS)) for name in counted}
    summed_distance = np.zeros(len(JOINTS))
    warnings = []
    metrics_host = motmetrics.metrics.create()
    for sequence_name, frames in frames_by_sequence.items():
        for pair in frames:
            for person in pair.gt_people + pair.pred_people:
                if person.track_id is None:
                    raise EvaluationError(
                        f"sequence {sequence_name!r}: a person has no track_id "
                        "(evaluate with tracking off to skip the tracking metrics)")
        if not corrected:
            if len(frames) == 1:
                warnings.append(
                    f"sequence {sequence_name!r} has one ground-truth frame with people, on which "
                    "poseval's tracking fails; it adds nothing to the tracking figures here")
            frames = frames[:-1]  # poseval leaves out the last frame of every sequence
        if not frames:
            continue
        accumulators = [motmetrics.MOTAccumulator(auto_id=True) for _ in JOINTS]
        for pair in frames:
            _feed(accumulators, pair, corrected)
        summary = metrics_host.compute_many(accumulators, metrics=[*counted, "motp"], names=JOINTS)
        for name in counted:
            counts[name] += summary[name].to_numpy()
        if corrected:
            # motmetrics' motp is the mean distance of a sequence's matches; MOTP pools them.
            summed_distance += np.nan_to_num(
                summary["motp"].to_numpy() * summary["num_detections"].to_numpy())
        else:
            # poseval sums the distance of every motmetrics event, not only of the matches.
            summed_distance += [np.nan_to_num(accumulator.events["D"].sum())
                                for accumulator in accumulators]

    objects, detections = counts["num_objects"], counts["num_detections"]
    false_positives = counts["num_false_positives"]
    errors = counts["num_misses"] + counts["num_switches"] + false_positives
    with np.errstate(divide="ignore", invalid="ignore"):
        metrics = {
            "mota": 100 * (1 - errors / objects),
            "motp": 100 * (1 - summed_distance / detections),
            "precision": 100 * detections / (detections + false_positives),
            "recall": 100 * detections / objects,
        }
    metrics = {name: np.where(np.isfinite(values), values, np.nan) for name, values in metrics.items()}
    if not corrected:
        metrics["motp"][detections == 0] = 0.0  # poseval's MOTP without matches
    return metrics, counts, warnings


def _feed(accumulators, pair, corrected):
    """One frame into the per-joint accumulators."""
    if not corrected and not (pair.gt_people and pair.pred_people):
        # poseval: a frame with nobody on one side is one dummy object and one dummy
        # hypothesis per joint, never matched.
        for accumulator in accumulators:
            accumulator.update([0], [0], np.full((1, 1), np.nan))
        return
    for joint, accumulator in enumerate(accumulators):
        gt_indices = [i for i, person in enumerate(pair.gt_people) if person.present[joint]]
        pred_indices = [i for i, person in enumerate(pair.pred_people) if person.present[joint]]
        rows, columns = np.array(gt_indices, int), np.array(pred_indices, int)
        joint_distances = pair.distances[:, :, joint][np.ix_(rows, columns)]
        joint_distances[~(joint_distances <= PCKH_THRESHOLD)] = np.nan
        accumulator.update(
            [pair.gt_people[i].track_id for i in gt_indices],
            [pair.pred_people[i].track_id for i in pred_indices],
            joint_distances)


def _grouped(per_joint, skip_nan):
    """Per-joint values with the group means and Total. Total leaves out joints without a value;
    the groups do too with `skip_nan`, and are otherwise NaN then, as poseval's are."""
    joints = dict(zip(JOINTS, (float(value) for value in per_joint)))
    group_mean = _mean if skip_nan else (lambda values: float(np.mean(values)))
    groups = {group: group_mean([joints[name] for name in names])
              for group, names in JOINT_GROUPS.items()}
    groups["Total"] = _mean(list(joints.values()))
    return {"joints": joints, "groups": groups}


def _mean(values):
    known = [value for value in values if not np.isnan(value)]
    return float(np.mean(known)) if known else float("nan")


# ---------------------------------------------------------------------------------------------
# Output


def format_report(report):
    """The notes and the table poseval prints, one row per metric."""
    lines = []
    ground_truth = report["ground_truth"]
    if ground_truth["pseudo"]:
        lines.append(
            f"Note: pseudo-ground-truth: {ground_truth['head_boxes_derived_from_keypoints']} "
            f"ground-truth people had no head box from an annotator and got one derived from "
            f"their keypoints ({ground_truth['head_box_rule']}); "
            f"{ground_truth['people_dropped_without_head_box']} whose keypoints give none were "
            f"dropped with the {ground_truth['predictions_dropped_with_them']} predictions "
            "matched to them.")
    rules = ("corrected rules (--corrected): not comparable with published poseval numbers"
             if report["rules"] == "corrected" else "poseval's rules, its quirks included")
    lines.append(f"Scored with {rules}.")
    header = "     " + "".join(f" & {group}" for group in [*JOINT_GROUPS, "Total"]) + "\\\\"
    lines += ["Average Precision (AP) metric:", header, _row("AP", report["ap"])]
    if "mota" in report:
        lines += ["", "Multiple Object Tracking (MOT) metrics:", header]
        lines += [_row(label, report[name])
                  for label, name in zip(("MOTA", "MOTP", "Prec", "Rec"), TRACKING_METRICS)]
    return "\n".join(lines)


def _row(label, metric):
    cells = [f"{value:.1f}".rjust(len(group)) for group, value in metric["groups"].items()]
    return f"{label:<5}" + "".join(f" & {cell}" for cell in cells) + "\\\\"


def report_as_json(report):
    """The report as JSON text, with null for the figures that have no value."""
    def no_nan(value):
        if isinstance(value, dict):
            return {key: no_nan(item) for key, item in value.items()}
        return None if isinstance(value, float) and np.isnan(value) else value

    return json.dumps(no_nan(report), indent=2)
