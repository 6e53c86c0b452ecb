"""The figures from the scored frame pairs: per-joint AP, and MOTA, MOTP, precision, recall."""

import numpy as np

from ..posetrack import JOINTS
from .matching import PCKH_THRESHOLD, match
from .reader import EvaluationError


def positives(frames_by_sequence):
    """Ground-truth joints per joint."""
    return sum((person.present for frames in frames_by_sequence.values() for pair in frames
                for person in pair.gt_people), np.zeros(len(JOINTS)))


def _detections(frames_by_sequence, rules):
    """Per joint: scores and true/false labels of the predicted joints in order, and positives."""
    scores = [[] for _ in JOINTS]
    labels = [[] for _ in JOINTS]
    for frames in frames_by_sequence.values():
        for pair in frames:
            within = pair.distances <= PCKH_THRESHOLD
            matches = match(pair.gt_people, pair.distances, rules) \
                if pair.gt_people and pair.pred_people else {}
            for pred_index, person in enumerate(pair.pred_people):
                gt_index = matches.get(pred_index)
                for joint in np.flatnonzero(person.present):
                    scores[joint].append(person.scores[joint])
                    labels[joint].append(gt_index is not None and within[gt_index, pred_index, joint])
    return scores, labels, positives(frames_by_sequence)


def joint_average_precisions(frames_by_sequence, rules):
    """AP per joint, in percent: {sequence: [FramePair]} in, (15,) array out."""
    scores, labels, joint_positives = _detections(frames_by_sequence, rules)
    ap = average_precision if rules.tied_scores_one_threshold else poseval_average_precision
    return np.array([ap(scores[joint], labels[joint], joint_positives[joint])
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


def import_motmetrics():
    try:
        import motmetrics
    except ImportError as error:  # the `eval` extra: the tracking runtime does not need it
        raise EvaluationError(
            f"the tracking metrics need motmetrics and pandas ({error}): "
            "pip install 'staf[eval]', or pass --no-tracking for AP only") from None
    return motmetrics


def tracking_metrics(frames_by_sequence, rules):
    """{"mota", "motp", "precision", "recall"}: (15,) arrays in percent, the per-joint
    motmetrics counts summed over sequences, and warnings."""
    motmetrics = import_motmetrics()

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
        if not rules.last_frame_kept:
            if len(frames) == 1:
                warnings.append(
                    f"sequence {sequence_name!r} has one ground-truth frame with people, on which "
                    "poseval's tracking fails; it adds nothing to the tracking figures here")
            frames = frames[:-1]  # poseval leaves out the last frame of every sequence
        if not frames:
            continue
        accumulators = [motmetrics.MOTAccumulator(auto_id=True) for _ in JOINTS]
        for pair in frames:
            _feed(accumulators, pair, rules)
        summary = metrics_host.compute_many(accumulators, metrics=[*counted, "motp"], names=JOINTS)
        for name in counted:
            counts[name] += summary[name].to_numpy()
        if rules.motp_from_matches:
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
    if not rules.motp_from_matches:
        metrics["motp"][detections == 0] = 0.0  # poseval's MOTP without matches
    return metrics, counts, warnings


def _feed(accumulators, pair, rules):
    """One frame into the per-joint accumulators."""
    if not rules.empty_frames_counted and not (pair.gt_people and pair.pred_people):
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
