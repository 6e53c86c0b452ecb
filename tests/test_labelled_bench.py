"""bench labelled's detectors: a still as a first frame, or at the last of N showings of it."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from conftest import SHARED_DATA
from staf_deploy.pipeline import Tracker

pytest.importorskip("pycocotools")
from bench.labelled import StafDetector, plain_options, settled_showings  # noqa: E402

MODEL_TWO = "models/staf-II-B-coco18.onnx"
STILLS = SHARED_DATA / "labelled" / "coco"


@pytest.fixture(scope="module")
def stills():
    paths = sorted(STILLS.glob("*.jpg"))[:2]
    if len(paths) < 2:
        pytest.skip(f"no labelled stills in {STILLS}")
    return [cv2.imread(str(path)) for path in paths]


def test_a_still_shown_n_times_is_scored_at_its_last_showing_from_a_fresh_state(stills):
    options = replace(plain_options(), model=MODEL_TWO)
    shown_three_times = StafDetector("II-B x3", options, showings=3)
    shown_three_times.detect(stills[1])
    keypoints, scores = shown_three_times.detect(stills[0])  # nothing kept from the other still
    tracker = Tracker(options)
    for _ in range(3):
        expected = tracker.track_frame(stills[0]).detections
    assert np.array_equal(scores, expected.scores)
    assert len(keypoints) == len(expected.keypoints) > 0
    first_frame_scores = StafDetector("II-B", options).detect(stills[0])[1]
    assert not np.array_equal(first_frame_scores, scores)  # the recurrent state moved on


@pytest.mark.parametrize("showings, keyframe_every, expected", [(8, None, 8), (8, 6, 6), (4, 6, 4)])
def test_a_keyframed_model_is_scored_at_most_at_its_last_showing_before_a_keyframe(
        showings, keyframe_every, expected):
    assert settled_showings(showings, keyframe_every) == expected


def test_model_one_is_scored_at_one_showing_only_and_model_two_at_each():
    from bench.labelled import Labelled, load_labelled, pooled_ap_by_showings

    labelled = load_labelled()
    images = [image for image in labelled.images if image["set"] == "coco"][:2]
    if len(images) < 2:
        pytest.skip("no labelled coco stills")
    ids = {image["id"] for image in images}
    two = Labelled(images, [a for a in labelled.annotations if a["image_id"] in ids])
    assert len(pooled_ap_by_showings(two, "models/staf-I-B-coco18.onnx", [1, 3])) == 1
    figures = pooled_ap_by_showings(two, MODEL_TWO, [1, 3])
    assert len(figures) == 2 and figures[0] > 0.0  # people found and scored on a first frame
