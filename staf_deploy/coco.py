"""The COCO keypoint format's facts, shared by the COCO results writer and the evaluator.

COCO keypoint results are a JSON list, one entry per person: image_id, category_id 1, keypoints
as 17 x (x, y, score) in COCO-17 order (KEYPOINTS), and a person score. Other skeletons are
mapped to COCO-17 by keypoint name; a name is the same whatever its case, spaces or hyphens.
"""

import re

import numpy as np

KEYPOINTS = [
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
]
LIMB_JOINTS = KEYPOINTS[5:]  # shoulders, elbows, wrists, hips, knees, ankles


def keypoint_name(name):
    """'Right-shoulder', 'Right Shoulder' and 'right_shoulder' are one name."""
    return re.sub(r"[\s\-]+", "_", name.strip().lower())


def slots_of(names):
    """For each COCO-17 slot, the index of the same-named keypoint in `names`, or -1."""
    position = {keypoint_name(n): i for i, n in enumerate(names)}
    return np.array([position.get(n, -1) for n in KEYPOINTS], dtype=np.int64)


def to_coco17(keypoints, slots):
    """(N, K, 3) keypoints -> (N, 17, 3) in COCO-17 order, zeros where not mapped; `slots` is
    slots_of(the K keypoint names)."""
    out = np.zeros((len(keypoints), len(KEYPOINTS), 3))
    if len(keypoints) == 0:  # a frame without people
        return out
    keypoints = np.asarray(keypoints, dtype=np.float64).reshape(len(keypoints), -1, 3)
    out[:, slots >= 0] = keypoints[:, slots[slots >= 0]]
    return out
