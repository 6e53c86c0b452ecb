"""The report: what evaluate() returns (a dictionary of figures per joint and group), and its text."""

import json
from pathlib import Path

import numpy as np

from ..posetrack import HEAD_BOX_RULE, HEAD_JOINTS, JOINTS
from .matching import frame_pairs
from .metrics import import_motmetrics, joint_average_precisions, positives, tracking_metrics
from .reader import EvaluationError, read_sequences
from .rules import Rules

JOINT_GROUPS = {
    "Head": HEAD_JOINTS,
    "Shoulder": ("left_shoulder", "right_shoulder"),
    "Elbow": ("left_elbow", "right_elbow"),
    "Wrist": ("left_wrist", "right_wrist"),
    "Hip": ("left_hip", "right_hip"),
    "Knee": ("left_knee", "right_knee"),
    "Ankle": ("left_ankle", "right_ankle"),
}
TRACKING_METRICS = ("mota", "motp", "precision", "recall")


def evaluate(gt_path, pred_path, tracking=True, rules=Rules.POSEVAL):
    """Read ground truth and predictions (files or folders) and evaluate them; see evaluate_sequences."""
    if tracking:
        import_motmetrics()  # a missing extra fails now, not after reading every file
    ground_truth = read_sequences(gt_path, rules=rules)
    predictions = read_sequences(pred_path, predictions=True, rules=rules)
    if Path(gt_path).is_file() and Path(pred_path).is_file():
        # Two files are one sequence, whatever their names.
        (pred_sequence,) = predictions.values()
        predictions = {name: pred_sequence for name in ground_truth}
    return evaluate_sequences(ground_truth, predictions, tracking, rules)


def evaluate_sequences(ground_truth, predictions, tracking=True, rules=Rules.POSEVAL):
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
        frames, sequence_warnings = frame_pairs(
            ground_truth[name], predictions[name], head_boxes, rules)
        frames_by_sequence[name] = frames
        warnings += sequence_warnings
    report = {
        "rules": rules.name,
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
    skip_nan = rules.absent_joints_left_out
    report["ap"] = _grouped(joint_average_precisions(frames_by_sequence, rules), skip_nan)
    if not rules.absent_joints_left_out:
        report["warnings"] += [
            f"{joint} is absent from the ground truth: poseval scores its AP 0 and counts it in "
            "Total (--corrected leaves it out)"
            for joint, count in zip(JOINTS, positives(frames_by_sequence)) if count == 0]
    if tracking:
        metrics, counts, tracking_warnings = tracking_metrics(frames_by_sequence, rules)
        report["warnings"] += tracking_warnings
        report.update({name: _grouped(values, skip_nan) for name, values in metrics.items()})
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
    scored_by = ("corrected rules (--corrected): not comparable with published poseval numbers"
                 if report["rules"] == Rules.CORRECTED.name else "poseval's rules, its quirks included")
    lines.append(f"Scored with {scored_by}.")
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
