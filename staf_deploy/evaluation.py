"""PoseTrack evaluation: per-joint AP at PCKh@0.5 and per-joint MOTA, MOTP, precision, recall.

Written from the PoseTrack protocol (the official poseval code is not used). Ground truth and
predictions are read from PoseTrack 2017 `annolist` JSON or PoseTrack 2018 COCO-style JSON, a
file or a folder with one file per sequence, into one form over the 15 PoseTrack joints
(`POSETRACK17_JOINTS`; the 2018 ears are dropped).

Distances. For a ground-truth person with head box diagonal D the head size is 0.6 * D; the
distance of a predicted joint to the same ground-truth joint is |pred - gt| / head size, and
the joint is within PCKh@0.5 when that distance is <= 0.5.

Pose estimation (AP). Per labelled frame, predicted points inside the frame's ignore regions
are removed and a predicted person left with no points is dropped. Every (ground-truth,
predicted) pair of people gets a PCKh score: the number of joints within threshold divided by
the number of joints the ground-truth person has. Pairs are matched greedily, highest score
first, each person at most once, only with a score above 0 (equal scores go to the pair whose
matching joints lie closer). A predicted joint is a true positive when its person is matched
and the joint is within threshold of the matched person's joint, otherwise a false positive;
every ground-truth joint is a positive. Per joint, over all frames and sequences, detections
are ranked by keypoint score, precision and recall are taken at each distinct score (tied
scores form one threshold, so input order cannot matter), precision is made monotone from the
right, and AP is the area under the precision/recall steps (VOC style), in percent.

Tracking. Per sequence and joint, one `motmetrics.MOTAccumulator` is fed every labelled frame
in frame order (natural sort of frame names): objects are the ground-truth people that have the
joint, hypotheses the predicted track ids that have it, and the distance matrix holds the
PCKh-normalised distance where it is <= 0.5 and NaN (no match possible) elsewhere. The counts
are summed over sequences per joint; then
MOTA = 1 - (misses + id switches + false positives) / ground-truth joints,
MOTP = 1 - summed distance of matches / matches, precision = matches / (matches + false
positives), recall = matches / ground-truth joints, in percent.

Reported groups: Head = mean of head_bottom, nose, head_top; Shoulder, Elbow, Wrist, Hip, Knee,
Ankle = mean of left and right; Total = mean over the 15 joints (for AP and for each tracking
metric alike). A joint with no ground truth has no value (NaN, null in JSON) and is left out of
the means.

Pseudo-ground-truth (e.g. our own tracker's output) has no head boxes. A ground-truth person
without one (or with a zero-sized one) gets a square head box of side s derived from its
keypoints, so its head size is 0.6 * sqrt(2) * s:
s = |head_top - head_bottom| if both are present, else 2 * |nose - head_bottom|, else
0.6 * |left_shoulder - right_shoulder|; a person with none of these is dropped. The report
says how many people were derived or dropped.
"""

import json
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
    "else 0.6 |left_shoulder - right_shoulder|")

_FROM_POSETRACK18 = [POSETRACK18_KEYPOINTS.index(name) for name in JOINTS]
_JOINT = {name: index for index, name in enumerate(JOINTS)}


class EvaluationError(Exception):
    """Input that cannot be evaluated; the message says what and where."""


@dataclass
class Pose:
    track_id: int | None
    joints: np.ndarray  # (15, 2) x, y in pixels; NaN where the joint is absent
    scores: np.ndarray  # (15,) keypoint scores; NaN where absent (always for ground truth)
    head_size: float = float("nan")  # 0.6 * head box diagonal; NaN when there is no head box

    @property
    def present(self):
        return ~np.isnan(self.joints[:, 0])


@dataclass
class Frame:
    name: str
    labelled: bool
    people: list  # list[Pose]
    ignore_regions: list = field(default_factory=list)  # polygons, each (N, 2)


@dataclass
class Sequence:
    name: str
    source: str  # the file it was read from
    frames: dict  # frame key (image file name, else frame_id) -> Frame


# ---------------------------------------------------------------------------------------------
# Reading


def read_sequences(path, predictions=False):
    """Sequences from a PoseTrack 2017 or 2018 JSON file, or a folder of them, by file stem.

    With `predictions` every joint must carry a score.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise EvaluationError(f"no .json files in folder {path}")
    elif path.is_file():
        files = [path]
    else:
        raise EvaluationError(f"no such file or folder: {path}")
    return {file.stem: _read_sequence_file(file, predictions) for file in files}


def _read_sequence_file(path, predictions):
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as error:
        raise EvaluationError(f"cannot read {path}: {error}") from None
    except json.JSONDecodeError as error:
        raise EvaluationError(f"{path} is not valid JSON: {error}") from None
    if isinstance(data, dict) and "annolist" in data:
        layout, read = "PoseTrack 2017", _read_annolist
    elif isinstance(data, dict) and "images" in data and "annotations" in data:
        layout, read = "PoseTrack 2018", _read_coco_style
    else:
        raise EvaluationError(
            f"{path} is neither PoseTrack 2017 ('annolist') nor PoseTrack 2018 "
            "('images' and 'annotations') JSON")
    sequence = Sequence(path.stem, str(path), {})
    try:
        for key, frame in read(data, predictions):
            if key in sequence.frames:
                raise EvaluationError(f"frame {key!r} appears twice")
            sequence.frames[key] = frame
    except EvaluationError as error:
        raise EvaluationError(f"{path}: {error}") from None
    except (KeyError, IndexError, TypeError, ValueError) as error:
        raise EvaluationError(
            f"{path} is not valid {layout} JSON ({type(error).__name__}: {error})") from None
    for frame in sequence.frames.values():
        _check_unique_track_ids(frame, path)
    return sequence


def _read_annolist(data, predictions):
    for entry in data["annolist"]:
        name = entry["image"][0]["name"]
        people = []
        for rect in entry.get("annorect") or []:
            joints, scores = _empty_joints()
            annopoints = rect.get("annopoints") or []
            for point in annopoints[0]["point"] if annopoints else []:
                joint = int(_scalar(point["id"]))
                joints[joint] = float(_scalar(point["x"])), float(_scalar(point["y"]))
                scores[joint] = _keypoint_score(point.get("score"), predictions, name)
            head_box = [rect.get(key) for key in ("x1", "y1", "x2", "y2")]
            head_size = float("nan")
            if None not in head_box:
                x1, y1, x2, y2 = (float(_scalar(value)) for value in head_box)
                head_size = HEAD_SIZE_FACTOR * float(np.hypot(x2 - x1, y2 - y1))
            people.append(Pose(_track_id(rect), joints, scores, head_size))
        regions = [
            np.array([[float(_scalar(p["x"])), float(_scalar(p["y"]))] for p in region["point"]])
            for region in entry.get("ignore_regions") or []
        ]
        labelled = bool(_scalar(entry.get("is_labeled", [1])))
        yield name, Frame(name, labelled, people, regions)


def _read_coco_style(data, predictions):
    frames = {}
    for image in data["images"]:
        key = image.get("file_name") or str(image["frame_id"])
        regions = [
            np.column_stack([np.asarray(xs, float), np.asarray(ys, float)])
            for xs, ys in zip(image.get("ignore_regions_x") or [], image.get("ignore_regions_y") or [])
        ]
        labelled = bool(_scalar(image.get("is_labeled", True)))
        frames[image["id"]] = key, Frame(key, labelled, [], regions)
    for annotation in data["annotations"]:
        if annotation["image_id"] not in frames:
            raise EvaluationError(
                f"annotation refers to image_id {annotation['image_id']!r}, which no image has")
        key, frame = frames[annotation["image_id"]]
        keypoints = np.asarray(annotation.get("keypoints") or np.zeros(51), float).reshape(17, 3)
        given_scores = annotation.get("scores")
        joints, scores = _empty_joints()
        for joint, slot in enumerate(_FROM_POSETRACK18):
            x, y, visibility = keypoints[slot]
            if x == 0 and y == 0 and visibility == 0:
                continue
            joints[joint] = x, y
            score = given_scores[slot] if given_scores is not None else None
            scores[joint] = _keypoint_score(score, predictions, key)
        head_size = float("nan")
        if annotation.get("bbox_head"):
            _, _, width, height = (float(value) for value in annotation["bbox_head"])
            head_size = HEAD_SIZE_FACTOR * float(np.hypot(width, height))
        frame.people.append(Pose(_track_id(annotation), joints, scores, head_size))
    yield from frames.values()


def _empty_joints():
    return np.full((len(JOINTS), 2), np.nan), np.full(len(JOINTS), np.nan)


def _scalar(value):
    """PoseTrack 2017 wraps single values in one-element lists; accept either."""
    return value[0] if isinstance(value, list) else value


def _track_id(record):
    track_id = record.get("track_id")
    return None if track_id is None or track_id == [] else int(_scalar(track_id))


def _keypoint_score(score, predictions, frame_name):
    score = _scalar(score) if score is not None and score != [] else None
    if score is None:
        if predictions:
            raise EvaluationError(
                f"a predicted joint in frame {frame_name!r} has no score (PoseTrack 2018: "
                "'scores' per annotation; 2017: 'score' per point)")
        return np.nan
    return float(score)


def _check_unique_track_ids(frame, path):
    track_ids = [person.track_id for person in frame.people if person.track_id is not None]
    for track_id in set(track_ids):
        if track_ids.count(track_id) > 1:
            raise EvaluationError(f"{path}: track id {track_id} appears twice in frame {frame.name!r}")


# ---------------------------------------------------------------------------------------------
# Evaluation


def evaluate(gt_path, pred_path, tracking=True):
    """Read ground truth and predictions (files or folders) and evaluate them; see evaluate_sequences."""
    if tracking:
        _import_motmetrics()  # a missing extra fails now, not after reading every file
    ground_truth = read_sequences(gt_path)
    predictions = read_sequences(pred_path, predictions=True)
    if Path(gt_path).is_file() and Path(pred_path).is_file():
        # Two files are one sequence, whatever their names.
        (pred_sequence,) = predictions.values()
        predictions = {name: pred_sequence for name in ground_truth}
    return evaluate_sequences(ground_truth, predictions, tracking)


def evaluate_sequences(ground_truth, predictions, tracking=True):
    """The report: AP and, with `tracking`, MOTA/MOTP/precision/recall, per joint and grouped.

    Both arguments map sequence name -> Sequence (as read_sequences returns them).
    """
    _check_same_sequences(ground_truth, predictions)
    head_boxes = {"derived": 0, "dropped": 0}
    frames_by_sequence = {
        name: _labelled_frame_pairs(ground_truth[name], predictions[name], head_boxes)
        for name in sorted(ground_truth)
    }
    report = {
        "ground_truth": {
            "pseudo": head_boxes["derived"] > 0 or head_boxes["dropped"] > 0,
            "head_box_rule": HEAD_BOX_RULE,
            "head_boxes_derived_from_keypoints": head_boxes["derived"],
            "people_dropped_without_head_box": head_boxes["dropped"],
        },
        "sequences": len(frames_by_sequence),
        "labelled_frames": sum(len(frames) for frames in frames_by_sequence.values()),
        "ap": _grouped(_joint_average_precision(frames_by_sequence)),
    }
    if tracking:
        metrics, counts = _tracking_metrics(frames_by_sequence)
        report.update({name: _grouped(values) for name, values in metrics.items()})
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


def _with_head_boxes(gt_people, counts):
    """The people, each with a head size: derived where there is no head box (counted)."""
    kept = []
    for person in gt_people:
        if not person.head_size > 0 and person.present.any():
            side = derived_head_box_side(person.joints)
            if np.isnan(side):
                counts["dropped"] += 1
                continue
            person = replace(person, head_size=HEAD_SIZE_FACTOR * np.sqrt(2) * side)
            counts["derived"] += 1
        kept.append(person)
    return kept


def derived_head_box_side(joints):
    """Side of the square head box for a person without one (see the module notes); NaN if none."""
    def length(a, b):
        return float(np.linalg.norm(joints[_JOINT[a]] - joints[_JOINT[b]]))

    for first, second, factor in (("head_top", "head_bottom", 1.0), ("nose", "head_bottom", 2.0),
                                  ("left_shoulder", "right_shoulder", 0.6)):
        side = factor * length(first, second)
        if side > 0:
            return side
    return float("nan")


def _labelled_frame_pairs(gt_sequence, pred_sequence, head_box_counts):
    """[(gt people, predicted people, normalised distances (G, P, 15))] in frame order."""
    unknown = sorted(set(pred_sequence.frames) - set(gt_sequence.frames))
    if unknown:
        raise EvaluationError(
            f"{pred_sequence.source}: {len(unknown)} frame(s) not in the ground truth of "
            f"sequence {gt_sequence.name!r}, e.g. {unknown[0]!r}")
    pairs = []
    for key in sorted(gt_sequence.frames, key=_natural_order):
        gt_frame = gt_sequence.frames[key]
        if not gt_frame.labelled:
            continue
        gt_people = _with_head_boxes(gt_frame.people, head_box_counts)
        pred_frame = pred_sequence.frames.get(key)
        pred_people = pred_frame.people if pred_frame else []
        if gt_frame.ignore_regions:
            pred_people = _outside_ignore_regions(pred_people, gt_frame.ignore_regions)
        pairs.append((gt_people, pred_people, _normalised_distances(gt_people, pred_people)))
    return pairs


def _natural_order(name):
    return [(0, int(part), "") if part.isdigit() else (1, 0, part) for part in re.split(r"(\d+)", name)]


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
    return np.linalg.norm(offsets, axis=-1) / head_sizes[:, None, None]


def _match_people(gt_people, distances):
    """Greedy one-to-one matching by PCKh score; returns {pred index: gt index}.

    Equal scores go to the pair whose matching joints lie closer, so that the order of people
    in the input cannot change the result.
    """
    within = distances <= PCKH_THRESHOLD
    gt_joint_counts = np.array([max(person.present.sum(), 1) for person in gt_people])
    pckh = within.sum(axis=2) / gt_joint_counts[:, None]
    distance_of_matching_joints = np.where(within, distances, 0).sum(axis=2)
    matches, used_gt = {}, set()
    for flat in np.lexsort((distance_of_matching_joints.ravel(), -pckh.ravel())):
        gt_index, pred_index = (int(index) for index in np.unravel_index(flat, pckh.shape))
        if pckh[gt_index, pred_index] <= 0:
            break
        if gt_index not in used_gt and pred_index not in matches:
            matches[pred_index] = gt_index
            used_gt.add(gt_index)
    return matches


def _joint_average_precision(frames_by_sequence):
    scores = [[] for _ in JOINTS]
    labels = [[] for _ in JOINTS]
    positives = np.zeros(len(JOINTS))
    for frames in frames_by_sequence.values():
        for gt_people, pred_people, distances in frames:
            positives += sum((person.present for person in gt_people), np.zeros(len(JOINTS)))
            within = distances <= PCKH_THRESHOLD
            matches = _match_people(gt_people, distances)
            for pred_index, person in enumerate(pred_people):
                gt_index = matches.get(pred_index)
                for joint in np.flatnonzero(person.present):
                    scores[joint].append(person.scores[joint])
                    labels[joint].append(gt_index is not None and within[gt_index, pred_index, joint])
    return np.array([
        average_precision(scores[joint], labels[joint], positives[joint])
        for joint in range(len(JOINTS))
    ])


def average_precision(scores, labels, positives):
    """VOC-style AP in percent of detections ranked by score; NaN when there are no positives."""
    if positives == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores, float), kind="stable")
    ranked_scores = np.asarray(scores, float)[order]
    true_positives = np.cumsum(np.asarray(labels, bool)[order])
    last_of_each_score = np.append(ranked_scores[1:] != ranked_scores[:-1], True)[: len(order)]
    detections = np.arange(1, len(order) + 1)[last_of_each_score]
    true_positives = true_positives[last_of_each_score]
    recall = np.concatenate([[0], true_positives / positives, [1]])
    precision = np.concatenate([[0], true_positives / detections, [0]])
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


def _tracking_metrics(frames_by_sequence):
    motmetrics = _import_motmetrics()

    counted = ("num_objects", "num_misses", "num_switches", "num_false_positives", "num_detections")
    counts = {name: np.zeros(len(JOINTS)) for name in counted}
    matched_distance = np.zeros(len(JOINTS))
    metrics_host = motmetrics.metrics.create()
    for sequence_name, frames in frames_by_sequence.items():
        accumulators = [motmetrics.MOTAccumulator(auto_id=True) for _ in JOINTS]
        for gt_people, pred_people, distances in frames:
            for person in gt_people + pred_people:
                if person.track_id is None:
                    raise EvaluationError(
                        f"sequence {sequence_name!r}: a person has no track_id "
                        "(evaluate with tracking off to skip the tracking metrics)")
            for joint, accumulator in enumerate(accumulators):
                gt_indices = [i for i, person in enumerate(gt_people) if person.present[joint]]
                pred_indices = [i for i, person in enumerate(pred_people) if person.present[joint]]
                rows, columns = np.array(gt_indices, int), np.array(pred_indices, int)
                joint_distances = distances[:, :, joint][np.ix_(rows, columns)]
                joint_distances[~(joint_distances <= PCKH_THRESHOLD)] = np.nan
                accumulator.update(
                    [gt_people[i].track_id for i in gt_indices],
                    [pred_people[i].track_id for i in pred_indices],
                    joint_distances)
        summary = metrics_host.compute_many(
            accumulators, metrics=[*counted, "motp"], names=JOINTS)
        for name in counted:
            counts[name] += summary[name].to_numpy()
        # motmetrics' motp is the mean distance of a sequence's matches; MOTP pools them.
        matched_distance += np.nan_to_num(
            summary["motp"].to_numpy() * summary["num_detections"].to_numpy())

    objects, detections = counts["num_objects"], counts["num_detections"]
    errors = counts["num_misses"] + counts["num_switches"] + counts["num_false_positives"]
    with np.errstate(divide="ignore", invalid="ignore"):
        metrics = {
            "mota": 100 * (1 - errors / objects),
            "motp": 100 * (1 - matched_distance / detections),
            "precision": 100 * detections / (detections + counts["num_false_positives"]),
            "recall": 100 * detections / objects,
        }
    undefined_as_nan = {name: np.where(np.isfinite(values), values, np.nan)
                        for name, values in metrics.items()}
    return undefined_as_nan, counts


def _grouped(per_joint):
    joints = dict(zip(JOINTS, (float(value) for value in per_joint)))
    groups = {group: _mean([joints[name] for name in names]) for group, names in JOINT_GROUPS.items()}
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
            f"ground-truth people had no head box and got one derived from their keypoints "
            f"({ground_truth['head_box_rule']}); "
            f"{ground_truth['people_dropped_without_head_box']} without head keypoints or "
            "shoulders were dropped.")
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
