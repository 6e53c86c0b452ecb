"""The two sets of rules the evaluator scores by: poseval's, quirks included, or corrected."""

from dataclasses import dataclass, fields
from typing import ClassVar


@dataclass(frozen=True)
class Rules:
    """How each of the official evaluator's (poseval's) quirks is scored; every field that is
    True fixes one. Rules.POSEVAL keeps them all, so the numbers compare with published ones;
    Rules.CORRECTED (staf-eval --corrected) fixes them all (tests/test_poseval_parity.py checks
    which way the fixes move the numbers)."""

    POSEVAL: ClassVar["Rules"]
    CORRECTED: ClassVar["Rules"]

    name: str  # what the report calls them
    # Reading the input
    folders_sorted: bool  # a folder's files in name order; poseval: the directory's own order
    scores_required: bool  # a predicted joint without a score is an error; poseval: -9999
    any_file_names: bool  # no warning where poseval could not read a PoseTrack 2018 file_name
    # Which frames are scored, in which order
    frames_in_order: bool  # by frame_id (else by name); poseval: in file order
    is_labeled_respected: bool  # skip unlabelled frames; poseval: skip frames that list nobody
    # Pose estimation (AP)
    best_pairs_first: bool  # matching; poseval: each prediction tries its best person only
    tied_scores_one_threshold: bool  # poseval ranks tied scores one by one, by position
    absent_joints_left_out: bool  # joints without a figure leave the group means; poseval: AP 0
    # Tracking (MOTA, MOTP, precision, recall)
    last_frame_kept: bool  # poseval leaves out the last frame of every sequence
    motp_from_matches: bool  # poseval sums the distance of every motmetrics event
    empty_frames_counted: bool  # as misses or false positives; poseval: one dummy of each


_FIXES = [field.name for field in fields(Rules) if field.name != "name"]
Rules.POSEVAL = Rules("poseval", **dict.fromkeys(_FIXES, False))
Rules.CORRECTED = Rules("corrected", **dict.fromkeys(_FIXES, True))
