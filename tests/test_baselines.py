"""The benchmark's baseline trackers (bench/baselines.py) on tiny synthetic inputs."""

import cv2
import numpy as np

from bench.baselines import (KeypointDistanceTracker, LucasKanadeTracker, match_greedy,
                             pose_sizes, propagate)

# A stick figure of 8 keypoints, 40 px tall, its feet at the origin.
FIGURE = np.array([[0, -40], [0, -32], [-8, -30], [8, -30], [-4, -18], [4, -18], [-4, 0], [4, 0]],
                  dtype=np.float32)


def person(x, y, missing=()):
    pose = np.ones((len(FIGURE), 3), dtype=np.float32)
    pose[:, :2] = FIGURE + [x, y]
    pose[list(missing)] = 0.0
    return pose


def frame_of(*people):
    return np.stack(people) if people else np.zeros((0, len(FIGURE), 3), np.float32)


def texture(height=240, width=320, seed=0):
    """Blurred noise stretched to 0..255: texture at every pyramid level LK uses."""
    noise = np.random.default_rng(seed).uniform(0, 1, (height, width)).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), 4.0)
    return 255 * (blurred - blurred.min()) / (blurred.max() - blurred.min())


def bgr(gray):
    return cv2.cvtColor(np.clip(gray, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def test_two_people_moving_apart_keep_their_ids():
    tracker = KeypointDistanceTracker()
    blank = np.zeros((240, 320, 3), np.uint8)
    first = tracker.step(frame_of(person(150, 200), person(170, 200)), blank)
    assert sorted(first) == [0, 1]
    for t in range(1, 12):
        # Listed in the other order each frame, so the ids cannot come from the order.
        poses = frame_of(person(170 + 4 * t, 200), person(150 - 4 * t, 200))
        ids = tracker.step(poses, blank)
        assert list(ids) == [first[1], first[0]]


def test_a_jump_past_the_gate_starts_a_new_track():
    tracker = KeypointDistanceTracker(gate=0.5)
    blank = np.zeros((240, 320, 3), np.uint8)
    (first,) = tracker.step(frame_of(person(100, 200)), blank)
    (near,) = tracker.step(frame_of(person(115, 200)), blank)   # 15 px, size 40: 0.375
    (far,) = tracker.step(frame_of(person(140, 200)), blank)    # 25 px: 0.625
    assert near == first and far not in (first, -1)


def test_a_small_unmatched_pose_is_not_reported_and_missing_keypoints_are_skipped():
    tracker = KeypointDistanceTracker(min_keypoints_new=5)
    blank = np.zeros((240, 320, 3), np.uint8)
    ids = tracker.step(frame_of(person(100, 200), person(250, 200, missing=range(3, 8))), blank)
    assert ids[0] == 0 and ids[1] == -1
    # Only the 4 keypoints both poses have count; the missing ones (zeros) do not pull it away.
    (same,) = tracker.step(frame_of(person(102, 201, missing=(0, 1, 2, 3))), blank)
    assert same == 0


def test_match_greedy_takes_the_closest_pair_first():
    reference = frame_of(person(100, 200), person(130, 200))
    poses = frame_of(person(118, 200))  # 18 px from the first, 12 from the second
    matches = match_greedy(reference, poses, pose_sizes(reference), gate=1.0, min_shared=3)
    assert list(matches) == [1]


def test_a_pair_without_shared_keypoints_does_not_block_the_others():
    # The first reference shares no keypoint with the pose (no distance, not distance 0).
    reference = frame_of(person(100, 200, missing=range(4, 8)), person(105, 200))
    poses = frame_of(person(104, 200, missing=range(4)))
    matches = match_greedy(reference, poses, pose_sizes(reference), gate=0.5, min_shared=3)
    assert list(matches) == [1]


def test_lucas_kanade_follows_a_translating_texture():
    image = texture()
    shift = np.array([3.0, 2.0], np.float32)
    moved = cv2.warpAffine(image, np.float32([[1, 0, shift[0]], [0, 1, shift[1]]]),
                           (image.shape[1], image.shape[0]), borderMode=cv2.BORDER_REFLECT)
    poses = frame_of(person(120, 180), person(200, 150, missing=(2,)))
    options = dict(winSize=(21, 21), maxLevel=2,
                   criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    result = propagate(poses, image.astype(np.uint8), moved.astype(np.uint8), options)
    present = poses[:, :, 2] > 0
    assert np.allclose(result[present][:, :2], poses[present][:, :2] + shift, atol=0.1)
    assert (result[~present] == 0).all()


def test_lucas_kanade_keeps_ids_through_motion_the_distance_gate_loses():
    image = texture(seed=1)
    step = 15.0  # px per frame: past a gate of 0.25 x 40 px, within 3 levels of LK's reach
    frames = [bgr(cv2.warpAffine(image, np.float32([[1, 0, step * t], [0, 1, 0]]),
                                 (image.shape[1], image.shape[0]), borderMode=cv2.BORDER_REFLECT))
              for t in range(4)]
    distance, flow = KeypointDistanceTracker(gate=0.25), LucasKanadeTracker(gate=0.25)
    distance_ids, flow_ids = [], []
    for t, frame in enumerate(frames):
        poses = frame_of(person(40 + step * t, 120), person(60 + step * t, 220))
        distance_ids.append(list(distance.step(poses, frame)))
        flow_ids.append(list(flow.step(poses, frame)))
    assert flow_ids == [[0, 1]] * 4
    assert len({i for ids in distance_ids for i in ids}) == 8
