import os

import cv2
import numpy as np
import pytest

from staf_deploy.render import OverlayWriter, track_colour
from staf_deploy.results import FrameResult, Person
from staf_deploy.skeletons import SKELETONS
from staf_deploy.atomic import OutputError

SKELETON = SKELETONS["COCO-18"]
WIDTH, HEIGHT = 320, 240


def standing_person(track_id, x):
    """Neck at (x, 60), right shoulder to its left, right elbow below that; all else missing."""
    keypoints = np.zeros((18, 3), np.float32)
    keypoints[1] = (x, 60, 0.9)  # neck
    keypoints[2] = (x - 40, 60, 0.8)  # right shoulder
    keypoints[3] = (x - 40, 150, 0.7)  # right elbow
    return Person(id=track_id, score=0.9, keypoints=keypoints)


def read_video(path):
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def test_track_colours_are_stable_and_distinct():
    assert track_colour(3) == track_colour(3)
    colours = [np.array(track_colour(i), float) for i in range(10)]
    closest = min(np.abs(a - b).max() for i, a in enumerate(colours) for b in colours[i + 1:])
    assert closest > 40


def test_overlay_video(tmp_path):
    path = tmp_path / "overlay.mp4"
    black = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    results = [FrameResult(index=n, time=n / 10, people=[standing_person(1, 100), standing_person(2, 260)])
               for n in range(5)]
    results[4].people = []
    with OverlayWriter(path, 10, WIDTH, HEIGHT, SKELETON) as writer:
        for result in results:
            writer.write(black, result)
    assert black.max() == 0  # the caller's frame is not drawn on
    assert sorted(os.listdir(tmp_path)) == ["overlay.mp4"]

    frames = read_video(path)
    assert len(frames) == 5
    assert frames[0].shape == (HEIGHT, WIDTH, 3)
    for track_id, x in ((1, 100), (2, 260)):
        expected = np.array(track_colour(track_id), float)
        # Mid-way along the neck-shoulder and shoulder-elbow limbs.
        for px, py in ((x - 20, 60), (x - 40, 105)):
            patch = frames[0][py - 1:py + 2, px - 1:px + 2].reshape(-1, 3).astype(float)
            assert np.abs(patch.mean(axis=0) - expected).max() < 50, (track_id, px, py)
    # Nothing drawn where no limb has both ends: the missing nose-neck limb, an empty corner.
    assert frames[0][20:40, 150:160].max() < 30
    assert frames[4].max() < 30  # nobody in the last frame


def test_id_label_is_drawn_above_the_bbox(tmp_path):
    path = tmp_path / "overlay.mp4"
    black = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    with OverlayWriter(path, 10, WIDTH, HEIGHT, SKELETON) as writer:
        writer.write(black, FrameResult(index=0, time=0.0, people=[standing_person(5, 150)]))
    frame = read_video(path)[0]
    # The bbox spans x 110..150 from y 60; the label sits just above it.
    assert frame[30:58, 110:150].max() > 100
    assert frame[30:58, 200:240].max() < 30


def test_failure_mid_way_leaves_nothing(tmp_path):
    black = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    with pytest.raises(RuntimeError):
        with OverlayWriter(tmp_path / "overlay.mp4", 10, WIDTH, HEIGHT, SKELETON) as writer:
            writer.write(black, FrameResult(index=0, time=0.0))
            raise RuntimeError("tracker crashed")
    assert os.listdir(tmp_path) == []


def test_wrong_frame_size_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="320x240"):
        with OverlayWriter(tmp_path / "overlay.mp4", 10, WIDTH, HEIGHT, SKELETON) as writer:
            writer.write(np.zeros((100, 100, 3), np.uint8), FrameResult(index=0, time=0.0))
    assert os.listdir(tmp_path) == []


def test_unwritable_path(tmp_path):
    with pytest.raises(OutputError):
        OverlayWriter(tmp_path / "missing" / "overlay.mp4", 10, WIDTH, HEIGHT, SKELETON)
