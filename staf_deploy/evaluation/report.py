"""The report: what evaluate() returns (a dictionary of figures per joint and group), and its text."""

import json
from pathlib import Path

import numpy as np

from ..posetrack import HEAD_BOX_RULE, HEAD_JOINTS, JOINTS
from .matching import frame_pairs
from .metrics import import_motmetrics, joint_average_precisions, positives, tracking_metrics
from .reader import EvaluationError, read_sequence_files, read_sequences, sequence_files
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


def evaluate(gt_path, pred_path, tracking=True, rules=Rules.POSEVAL, progress=None):
    """Read ground truth and predictions (files or folders) and evaluate them; see
    evaluate_sequences. Of a folder of predictions beside a folder of ground truth only the
    files named as a ground-truth sequence are read, as poseval reads them (staf-batch's
    summary.json among the others); a note names the others."""
    if tracking:
        import_motmetrics()  # a missing extra fails now, not after reading every file
    ground_truth = read_sequences(gt_path, rules=rules)
    notes = []
    if Path(gt_path).is_dir() and Path(pred_path).is_dir():
        files = sequence_files(pred_path, rules)
        left_out = sorted(file.name for file in files if file.stem not in ground_truth)
        if left_out:
            notes.append(f"{pred_path}: {len(left_out)} file(s) named as no ground-truth "
                         f"sequence left out, as poseval leaves them: {', '.join(left_out)}")
        predictions = read_sequence_files([file for file in files if file.stem in ground_truth],
                                          predictions=True, rules=rules)
    else:
        predictions = read_sequences(pred_path, predictions=True, rules=rules)
    if Path(gt_path).is_file() and Path(pred_path).is_file():
        # Two files are one sequence, whatever their names.
        (pred_sequence,) = predictions.values()
        predictions = {name: pred_sequence for name in ground_truth}
    report = evaluate_sequences(ground_truth, predictions, tracking, rules, progress)
    report["notes"] = notes
    return report


def evaluate_sequences(ground_truth, predictions, tracking=True, rules=Rules.POSEVAL,
                       progress=None):
    """The report: AP and, with `tracking`, MOTA/MOTP/precision/recall, per joint and grouped;
    with more than one sequence also each one's AP and MOTA ("per_sequence").

    Both arguments map sequence name -> Sequence (as read_sequences returns them), in the order
    poseval would take them. `progress`, where given, wraps the sequences as they are scored
    (e.g. a progress bar: progress(names, total=count)).
    """
    _check_same_sequences(ground_truth, predictions)
    warnings = []
    for sequences in (ground_truth, predictions):
        for sequence in sequences.values():
            warnings += [warning for warning in sequence.warnings if warning not in warnings]
    head_boxes = {"derived": 0, "dropped": 0, "predictions_dropped": 0}
    frames_by_sequence = {}
    for name in ground_truth if progress is None else progress(ground_truth, total=len(ground_truth)):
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
    if len(frames_by_sequence) > 1:
        report["per_sequence"] = {
            name: _sequence_figures({name: frames}, tracking, rules)
            for name, frames in frames_by_sequence.items()}
    return report


def _sequence_figures(frames_by_sequence, tracking, rules):
    """One sequence's frame count, AP and MOTA, as poseval scores it alone."""
    skip_nan = rules.absent_joints_left_out
    (frames,) = frames_by_sequence.values()
    figures = {"labelled_frames": len(frames),
               "ap": _grouped(joint_average_precisions(frames_by_sequence, rules), skip_nan)}
    if tracking:
        metrics, _, _ = tracking_metrics(frames_by_sequence, rules)
        figures["mota"] = _grouped(metrics["mota"], skip_nan)
    return figures


def _check_same_sequences(ground_truth, predictions):
    without_prediction = sorted(set(ground_truth) - set(predictions))
    without_ground_truth = sorted(set(predictions) - set(ground_truth))
    if without_prediction:
        raise EvaluationError(
            f"no prediction file for ground-truth sequence(s): {', '.join(without_prediction)} "
            "(poseval scores no split with a prediction missing, and neither does staf-eval)")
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
    if "per_sequence" in report:
        lines += ["", "Per sequence (Total over the joints, each sequence scored alone):"]
        lines += _sequence_rows(report)
    return "\n".join(lines)


def _sequence_rows(report):
    """A row per sequence, then the split's: frames scored, AP and, where tracked, MOTA."""
    metrics = ["ap", "mota"] if "mota" in report else ["ap"]
    rows = [(name, figures["labelled_frames"], [figures[metric]["groups"]["Total"]
                                                for metric in metrics])
            for name, figures in report["per_sequence"].items()]
    rows.append(("Total", report["labelled_frames"],
                 [report[metric]["groups"]["Total"] for metric in metrics]))
    width = max(map(len, ["sequence", *(name for name, _, _ in rows)]))
    header = f"{'sequence':<{width}} & frames" + "".join(f" & {m.upper():>5}" for m in metrics)
    return [header + "\\\\"] + [
        f"{name:<{width}} & {frames:>6}" + "".join(f" & {value:>5.1f}" for value in values)
        + "\\\\" for name, frames, values in rows]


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
