"""The PoseTrack format's facts, shared by the PoseTrack 2018 writer and the evaluator.

PoseTrack 2017 (annolist) has 15 joints, numbered as in JOINTS; PoseTrack 2018 is COCO-style,
17 keypoint slots (KEYPOINTS), with head_bottom and head_top in the eye slots and the ears
zero. Sequences are named "NNNNNN_{type}_...", a number then one of SEQUENCE_TYPES, and the
official evaluator (poseval) reads no other. Pseudo-ground-truth, which has no annotated head
boxes, gets the square head box of derived_head_box.
"""

import os

import numpy as np

JOINTS = [
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
    "head_bottom", "nose", "head_top",
]
KEYPOINTS = [
    "nose", "head_bottom", "head_top", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
]
SKELETON = [  # limbs between KEYPOINTS, numbered from 1 as COCO's categories number them
    [16, 14], [14, 12], [17, 15], [15, 13], [12, 13], [6, 12], [7, 13], [6, 7], [6, 8],
    [7, 9], [8, 10], [9, 11], [2, 3], [1, 2], [1, 3], [2, 4], [3, 5], [4, 6], [5, 7],
]
HEAD_JOINTS = ("head_bottom", "nose", "head_top")
SEQUENCE_TYPES = ("mpii", "bonn", "mpiinew")
FRAME_NUMBER_LIMIT = 10**4  # poseval's frame ids keep four digits for the frame's number
HEAD_BOX_RULE = (
    "square head box of side |head_top - head_bottom|, else 2 |nose - head_bottom|, "
    "else 0.6 |left_shoulder - right_shoulder|, else 1/8 of the longer side of the keypoints' box")

_JOINT = {name: index for index, name in enumerate(JOINTS)}


def is_sequence_name(name):
    """Whether `name` is PoseTrack-style, "NNNNNN_mpii_..." (or _bonn_, _mpiinew_)."""
    parts = name.split("_")
    return len(parts) > 1 and parts[0].isdigit() and parts[1] in SEQUENCE_TYPES


def first_frame_id(sequence_name):
    """poseval's numeric id of a sequence's frame 0 (T SSSSSS 0000: type, sequence number)."""
    number, sequence_type = sequence_name.split("_")[:2]
    return (SEQUENCE_TYPES.index(sequence_type) + 1) * 10**10 + int(number) * 10**4


def frame_number(file_name):
    """The frame's number that poseval reads from its file name (000001.jpg: 1), or None where
    the name is not a number below FRAME_NUMBER_LIMIT."""
    stem = os.path.basename(file_name).split(".")[0]
    return int(stem) if stem.isdigit() and int(stem) < FRAME_NUMBER_LIMIT else None


def frame_file_name(frame_file, sequence):
    """PoseTrack's file_name for a frame read from the image `frame_file` of `sequence`:
    "images/{split/}{sequence}/{the image's own name}", where split is what lies between the
    last folder called images above the image and the image's own folder (so a frame of
    PoseTrack's images/val/SEQ/ gets the name its annotation file gives it), else nothing."""
    folders = os.path.abspath(frame_file).split(os.sep)[:-2]
    split = folders[len(folders) - folders[::-1].index("images"):] if "images" in folders else []
    return "/".join(["images", *split, sequence, os.path.basename(frame_file)])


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
    head = joints[[_JOINT[name] for name in HEAD_JOINTS]]
    head = head[~np.isnan(head[:, 0])]
    centre = head.mean(axis=0) if len(head) else (low + high) / 2
    return [float(centre[0] - side / 2), float(centre[1] - side / 2), side, side]
