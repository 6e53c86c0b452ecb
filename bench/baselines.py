"""Two trackers that ignore the TAFs, for comparison with STAF on the same per-frame poses.

Both give ids to poses already decoded in a frame (source-frame pixels, (N, K, 3) [x, y, c],
zeros where a keypoint is missing) by matching them to the previous frame's tracked poses:

- KeypointDistanceTracker: the previous frame's poses as they were (what simple trackers do);
- LucasKanadeTracker: the previous frame's keypoints first moved into this frame by pyramidal
  Lucas-Kanade optical flow (the paper's LK baseline).

Matching is greedy, closest first, by the mean distance over the keypoints two poses share,
relative to the size of the previous pose (the longer side of its keypoint box); a pair is
allowed when they share `min_shared` keypoints and that relative distance is at most `gate`.
Only consecutive frames are matched: a person missed in one frame comes back with a new id.
An unmatched pose starts a track when it has more than `min_keypoints_new` keypoints (as
PoseTracker does), else it gets id -1 and is not reported.
"""

import cv2
import numpy as np


def pose_sizes(poses):
    """(N,) longer side of each pose's keypoint box, at least 1 pixel."""
    present = poses[:, :, 2] > 0
    sizes = np.ones(len(poses))
    for n, (pose, found) in enumerate(zip(poses, present)):
        if found.any():
            extent = pose[found, :2].max(axis=0) - pose[found, :2].min(axis=0)
            sizes[n] = max(extent.max(), 1.0)
    return sizes


def match_greedy(reference, poses, sizes, gate, min_shared):
    """(N,) index of the reference pose each pose is matched to, -1 for none."""
    matches = np.full(len(poses), -1, dtype=np.int64)
    if len(reference) == 0 or len(poses) == 0:
        return matches
    shared = (reference[:, None, :, 2] > 0) & (poses[None, :, :, 2] > 0)  # (M, N, K)
    distance = np.linalg.norm(reference[:, None, :, :2] - poses[None, :, :, :2], axis=-1)
    num_shared = shared.sum(axis=-1)
    mean_distance = np.where(shared, distance, 0.0).sum(axis=-1) / np.maximum(num_shared, 1)
    relative = mean_distance / sizes[:, None]
    # Pairs sharing too few keypoints have no distance (not 0): they must not sort first.
    relative[(num_shared < min_shared) | (relative > gate)] = np.inf
    taken = np.zeros(len(reference), dtype=bool)
    closest_first = np.argsort(relative, axis=None, kind="stable")
    for r, p in zip(*np.unravel_index(closest_first, relative.shape)):
        if relative[r, p] == np.inf:
            break
        if not taken[r] and matches[p] < 0:
            taken[r] = True
            matches[p] = r
    return matches


class KeypointDistanceTracker:
    """Ids by greedy keypoint-distance matching to the previous frame's poses."""

    def __init__(self, gate=0.5, min_shared=3, min_keypoints_new=5):
        self.gate = gate
        self.min_shared = min_shared
        self.min_keypoints_new = min_keypoints_new
        self.next_id = 0
        self.reset()

    def reset(self):
        self.ids = np.zeros(0, dtype=np.int64)
        self.poses = np.zeros((0, 0, 3), dtype=np.float32)

    def step(self, poses, frame):
        """(N,) ids for this frame's poses (-1: not reported); `frame` is the BGR image."""
        reference = self._reference(frame)
        matches = match_greedy(reference, poses, pose_sizes(self.poses), self.gate,
                               self.min_shared)
        ids = np.full(len(poses), -1, dtype=np.int64)
        matched = matches >= 0
        ids[matched] = self.ids[matches[matched]]
        counts = (poses[:, :, 2] > 0).sum(axis=1)
        newcomers = np.flatnonzero(~matched & (counts > self.min_keypoints_new))
        ids[newcomers] = np.arange(self.next_id, self.next_id + len(newcomers))
        self.next_id += len(newcomers)
        tracked = ids >= 0
        self.ids, self.poses = ids[tracked], poses[tracked].copy()
        return ids

    def _reference(self, frame):
        return self.poses


class LucasKanadeTracker(KeypointDistanceTracker):
    """Ids by greedy keypoint-distance matching to the previous frame's poses moved on by
    pyramidal Lucas-Kanade flow (21 x 21 window, 3 pyramid levels); a keypoint the flow loses
    is left out of the match."""

    def __init__(self, gate=0.5, min_shared=3, min_keypoints_new=5, window=21, levels=3):
        super().__init__(gate, min_shared, min_keypoints_new)
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        self.flow_options = dict(winSize=(window, window), maxLevel=levels - 1, criteria=criteria)

    def reset(self):
        super().reset()
        self.previous_gray = None

    def _reference(self, frame):
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        previous_gray, self.previous_gray = self.previous_gray, gray
        return propagate(self.poses, previous_gray, gray, self.flow_options)


def propagate(poses, previous_gray, gray, flow_options):
    """The poses' keypoints moved from `previous_gray` into `gray` by LK flow; lost ones zeroed."""
    moved = poses.copy()
    present = poses[:, :, 2] > 0
    if previous_gray is None or not present.any():
        return moved
    points = np.ascontiguousarray(poses[present][:, :2], dtype=np.float32).reshape(-1, 1, 2)
    new_points, status, _ = cv2.calcOpticalFlowPyrLK(previous_gray, gray, points, None,
                                                     **flow_options)
    found = moved[present]
    found[:, :2] = new_points.reshape(-1, 2)
    found[status.ravel() == 0] = 0.0
    moved[present] = found
    return moved
