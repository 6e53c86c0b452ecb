"""A cheap appearance descriptor for re-identification: colour histograms of torso and legs.

Each part is the box around its keypoints (shoulders and hips; hips, knees and ankles), widened
a little, and is described by a hue x saturation histogram plus a brightness histogram of its
pixels, normalised to sum 1. Two people look alike when their histograms overlap
(Bhattacharyya coefficient, 1 = the same colours) on the parts both show.
"""

import cv2
import numpy as np

PARTS = {"torso": ("right_shoulder", "left_shoulder", "right_hip", "left_hip"),
         "legs": ("right_hip", "left_hip", "right_knee", "left_knee", "right_ankle", "left_ankle")}
HUE_BINS, SATURATION_BINS, VALUE_BINS = 8, 3, 4
BINS = HUE_BINS * SATURATION_BINS + VALUE_BINS
MIN_PIXELS = 16  # a part smaller than this (in source pixels) is not described


def part_keypoints(skeleton):
    """{part: keypoint indices} for the parts a staf_deploy.card.Skeleton has."""
    names = skeleton.keypoints
    return {part: [names.index(n) for n in members if n in names] for part, members in PARTS.items()}


def describe(frame_bgr, keypoints, parts):
    """(N, parts, BINS) float32 descriptors of the people whose keypoints (N, K, 3) are in
    `frame_bgr`'s pixels; a part with fewer than two keypoints found is all zeros."""
    height, width = frame_bgr.shape[:2]
    looks = np.zeros((len(keypoints), len(parts), BINS), np.float32)
    for n, person in enumerate(keypoints):
        for p, members in enumerate(parts.values()):
            found = person[members][person[members, 2] > 0]
            if len(found) < 2:
                continue
            x0, y0 = found[:, :2].min(axis=0)
            x1, y1 = found[:, :2].max(axis=0)
            pad = 0.2 * max(x1 - x0, y1 - y0)
            x0, x1 = int(max(x0 - pad, 0)), int(min(x1 + pad, width - 1)) + 1
            y0, y1 = int(max(y0, 0)), int(min(y1, height - 1)) + 1
            if (x1 - x0) * (y1 - y0) < MIN_PIXELS:
                continue
            looks[n, p] = _histogram(frame_bgr[y0:y1, x0:x1])
    return looks


def _histogram(crop_bgr):
    hsv = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2HSV)
    colour = cv2.calcHist([hsv], [0, 1], None, [HUE_BINS, SATURATION_BINS], [0, 180, 0, 256])
    value = cv2.calcHist([hsv], [2], None, [VALUE_BINS], [0, 256])
    colour, value = colour.ravel(), value.ravel()
    return np.concatenate([colour / colour.sum(), value / value.sum()]) / 2


def similarity(looks_a, looks_b):
    """(A, B) mean Bhattacharyya coefficient over the parts both describe (0 where none)."""
    if len(looks_a) == 0 or len(looks_b) == 0:
        return np.zeros((len(looks_a), len(looks_b)), np.float32)
    overlap = np.sqrt(looks_a[:, None] * looks_b[None]).sum(axis=-1)  # (A, B, parts)
    both = (looks_a.sum(axis=-1) > 0)[:, None] & (looks_b.sum(axis=-1) > 0)[None]
    return np.where(both, overlap, 0.0).sum(axis=-1) / np.maximum(both.sum(axis=-1), 1)
