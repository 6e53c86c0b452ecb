"""PoseTrack evaluation: per-joint AP at PCKh@0.5 and per-joint MOTA, MOTP, precision, recall.

Our own implementation of the PoseTrack protocol, checked against the official evaluator
(poseval) in tests/test_poseval_parity.py. It scores by one of two sets of rules (rules.Rules):

* the default, Rules.POSEVAL, computes what poseval computes, its quirks included, so that
  the numbers can be compared with published ones;
* Rules.CORRECTED fixes poseval's bugs (each field of Rules is one of them; `staf-eval --help`
  lists them too).

Input (reader). Ground truth and predictions are PoseTrack 2017 `annolist` JSON or PoseTrack
2018 COCO-style JSON, a file or a folder with one file per sequence (paired by file name). 2018
keypoints are read by the names in `categories` where given, else by PoseTrack's 17-slot order;
the 15 PoseTrack joints are kept (`posetrack.JOINTS`). Frames are paired by image name, else by
`frame_id`; a warning says where poseval, which pairs them by position, would pair them
otherwise, and where poseval would reject an input that is read here.

Distances (matching). For a ground-truth person with head box diagonal D the head size is
0.6 * D; a predicted joint is within PCKh@0.5 of the same ground-truth joint when |pred - gt| /
head size <= 0.5. Points inside a frame's ignore regions are removed from both sides, and a
person left without points is dropped.

Pose estimation (metrics). Every (ground-truth, predicted) pair of people in a frame gets a
PCKh score: joints within threshold over the ground-truth person's joints. A predicted joint is
a true positive when its person is matched and the joint is within threshold of the matched
person's joint; every ground-truth joint is a positive. Per joint, detections over all frames
are ranked by score, and AP is the area under the monotone precision/recall steps (VOC style).

Tracking (metrics). Per sequence and joint, one `motmetrics.MOTAccumulator` is fed the frames
in order: objects are the ground-truth people with the joint, hypotheses the predicted track ids
with it, distances the normalised ones where <= 0.5 (NaN elsewhere). Counts are summed over
sequences; MOTA = 1 - (misses + switches + false positives) / objects, precision = matches /
(matches + false positives), recall = matches / objects, in percent.

Pseudo-ground-truth (e.g. our own tracker's output) may have no head boxes. A ground-truth
person without one gets the square head box of `posetrack.derived_head_box`. A person whose
keypoints give none (all at one point) is dropped, and so is the prediction matched to it
(matched with the median head size of the sequence's other people), as an ignore region would
drop it.

The report (report): evaluate() reads, scores and returns it as a dictionary; format_report()
prints it as poseval does, report_as_json() as JSON.
"""

from .reader import EvaluationError, read_sequences
from .report import evaluate, evaluate_sequences, format_report, report_as_json
from .rules import Rules

__all__ = ["EvaluationError", "Rules", "evaluate", "evaluate_sequences", "format_report",
           "read_sequences", "report_as_json"]
