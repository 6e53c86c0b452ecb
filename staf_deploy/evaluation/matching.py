"""Which frames are scored, the people in each with a head size, their PCKh distances and matches."""

from dataclasses import dataclass, replace

import numpy as np

from .. import posetrack
from ..video import natural_order
from .reader import EvaluationError, box_head_size

PCKH_THRESHOLD = 0.5


@dataclass
class FramePair:
    """One ground-truth frame and its predictions, as they are scored."""
    gt_people: list
    pred_people: list
    distances: np.ndarray  # (G, P, 15) normalised distances, NaN where a side lacks the joint


def frame_pairs(gt_sequence, pred_sequence, head_boxes, rules):
    """The FramePairs to score, in order, and warnings about poseval's pairing by position.

    head_boxes: {"derived", "dropped", "predictions_dropped"} counts, added to.
    """
    pred_frames, warnings = _paired_predictions(gt_sequence, pred_sequence)
    borrowed_head_size = _median_head_size(gt_sequence)
    if rules.frames_in_order:
        order = _frame_order(gt_sequence.frames)
    else:
        order = list(range(len(gt_sequence.frames)))
    pairs = []
    for index in order:
        gt_frame = gt_sequence.frames[index]
        if rules.is_labeled_respected and not gt_frame.labelled:
            continue
        if not rules.is_labeled_respected and gt_frame.listed == 0:
            continue  # poseval drops ground-truth frames with nobody in them
        pred_frame = pred_frames[index]
        pred_people = pred_frame.people if pred_frame else []
        gt_people, pred_people = _sized_people(
            gt_frame.people, pred_people, borrowed_head_size, head_boxes)
        if gt_frame.ignore_regions:
            gt_people = _outside_ignore_regions(gt_people, gt_frame.ignore_regions)
            pred_people = _outside_ignore_regions(pred_people, gt_frame.ignore_regions)
        pairs.append(FramePair(gt_people, pred_people, _normalised_distances(gt_people, pred_people)))
    return pairs, warnings


def _paired_predictions(gt_sequence, pred_sequence):
    """The prediction frame (or None) for each ground-truth frame, by name, else by frame_id,
    else, where the two have as many frames, by position as poseval pairs them all."""
    by_name = {frame.name: frame for frame in pred_sequence.frames}
    by_id = {frame.frame_id: frame for frame in pred_sequence.frames if frame.frame_id is not None}
    paired = []
    for gt_frame in gt_sequence.frames:
        pred_frame = by_name.get(gt_frame.name)
        if pred_frame is None and gt_frame.frame_id is not None:
            pred_frame = by_id.get(gt_frame.frame_id)
        paired.append(pred_frame)
    gt_count, pred_count = len(gt_sequence.frames), len(pred_sequence.frames)
    used = {id(frame) for frame in paired if frame is not None}
    unknown = [frame for frame in pred_sequence.frames if id(frame) not in used]
    if unknown and pred_count == gt_count:
        return list(pred_sequence.frames), [_paired_by_position_warning(gt_sequence, pred_sequence)]
    if unknown:
        raise EvaluationError(
            f"{pred_sequence.source}: {len(unknown)} frame(s) not in the ground truth of "
            f"sequence {gt_sequence.name!r}, e.g. {unknown[0].name!r}")
    warnings = []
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


def _paired_by_position_warning(gt_sequence, pred_sequence):
    """What is said where some prediction frames have neither the name nor the frame_id of a
    ground-truth frame, and so every frame is paired by position, as poseval pairs them: how
    many frames are named otherwise, the first, and the shift of their numbers where it is one
    (a sequence numbered from 0 against one numbered from 1)."""
    differing = [(gt_frame.name, pred_frame.name) for gt_frame, pred_frame
                 in zip(gt_sequence.frames, pred_sequence.frames)
                 if gt_frame.name != pred_frame.name
                 and (gt_frame.frame_id is None or gt_frame.frame_id != pred_frame.frame_id)]
    (gt_name, pred_name), more = differing[0], len(differing) - 1
    numbers = [(posetrack.frame_number(gt), posetrack.frame_number(pred)) for gt, pred in differing]
    shifts = {gt - pred for gt, pred in numbers if None not in (gt, pred)}
    shift = f"; each ground-truth frame's number is the prediction's {shifts.pop():+d}" \
        if len(shifts) == 1 and None not in {number for pair in numbers for number in pair} else ""
    return (f"sequence {gt_sequence.name!r}: the prediction's frames are named otherwise than "
            f"the ground truth's ({len(differing)} of {len(gt_sequence.frames)} differ), so they are "
            f"paired by position, as poseval pairs them: prediction {pred_name!r} with ground "
            f"truth {gt_name!r}{f' and {more} more' if more else ''}{shift}")


def _frame_order(frames):
    """Frame indices by frame_id where every frame has one, else by natural order of names."""
    if all(frame.frame_id is not None for frame in frames):
        return sorted(range(len(frames)), key=lambda index: frames[index].frame_id)
    return sorted(range(len(frames)), key=lambda index: natural_order(frames[index].name))


def _median_head_size(sequence):
    """The median head size of the sequence's ground-truth people, derived where missing."""
    sizes = []
    for frame in sequence.frames:
        for person in frame.people:
            box = None if person.head_size > 0 else posetrack.derived_head_box(person.joints)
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
        box = posetrack.derived_head_box(person.joints)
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


def _head_size_from_box(box):
    x, y, width, height = box
    return box_head_size(x, y, x + width, y + height)


def _outside_ignore_regions(people, regions):
    kept = []
    for person in people:
        inside = inside_any(person.joints, regions)
        if inside.any():
            joints, scores = person.joints.copy(), person.scores.copy()
            joints[inside], scores[inside] = np.nan, np.nan
            person = replace(person, joints=joints, scores=scores)
        if person.present.any():
            kept.append(person)
    return kept


def inside_any(points, polygons):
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
        return np.full((len(gt_people), len(pred_people), len(posetrack.JOINTS)), np.nan)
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


def match(gt_people, distances, rules):
    """{pred index: gt index} of a frame's people, matched by the rules' way."""
    if rules.best_pairs_first:
        return _match_best_pairs_first(gt_people, distances)
    return _match_best_ground_truth_only(gt_people, distances)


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
