"""bench.peers: the numpy NMS, the letterbox geometry, and MoveNet on a real still.
(YOLO11n-pose's ONNX is AGPL and made outside the repo; bench/peers/check_yolo_parity.py checks
it against ultralytics.)"""
from itertools import combinations

import cv2
import numpy as np
import pytest

from bench.peers import MOVENET_ONNX, PEERS, REPO, PeerUnavailable, make_yolo
from bench.peers.yolo import box_iou, letterbox, non_max_suppression


def test_nms_keeps_no_overlapping_pair_and_drops_only_covered_boxes():
    random = np.random.default_rng(0)
    corners = random.uniform(0, 100, (200, 2))
    boxes = np.concatenate([corners, corners + random.uniform(5, 40, (200, 2))], axis=1)
    scores = random.uniform(0, 1, 200)
    # IoU by hand: two 2 x 2 boxes overlapping in a 1 x 1 square, and a box with itself.
    np.testing.assert_allclose(box_iou(np.array([0, 0, 2, 2.]),
                                       np.array([[1, 1, 3, 3.], [0, 0, 2, 2.]])), [1 / 7, 1])
    kept = non_max_suppression(boxes, scores, iou_threshold=0.5, max_detections=1000)
    assert 0 < len(kept) < 200
    assert np.all(np.diff(scores[kept]) <= 0)
    for a, b in combinations(kept, 2):
        assert box_iou(boxes[a], boxes[b][None])[0] <= 0.5
    for dropped in sorted(set(range(200)) - set(kept)):
        better_kept = kept[scores[kept] > scores[dropped]]
        assert box_iou(boxes[dropped], boxes[better_kept]).max() > 0.5
    assert len(non_max_suppression(boxes, scores, 0.5, max_detections=3)) == 3


def test_letterbox_maps_a_marked_pixel_back():
    image = np.zeros((881, 1280, 3), np.uint8)
    image[600:610, 300:310] = 255
    padded, (scale_x, scale_y), (left, top) = letterbox(image, 640)
    assert padded.shape == (640, 640, 3) and padded[0, 0, 0] == 114
    rows, columns = np.nonzero(padded[..., 0] > 200)
    source = ((columns.mean() - left) / scale_x, (rows.mean() - top) / scale_y)
    assert source == pytest.approx((304.5, 604.5), abs=1)


def test_missing_yolo_export_says_how_to_make_it(tmp_path, monkeypatch):
    monkeypatch.setattr("bench.peers.PEERS_DIR", tmp_path)
    with pytest.raises(PeerUnavailable, match="export_yolo.py"):
        make_yolo(640)


@pytest.mark.skipif(not MOVENET_ONNX.exists(), reason="needs ../shared/data/peers")
def test_movenet_finds_the_two_walkers_on_the_beach():
    image = cv2.imread(str(REPO.parent / "shared" / "data" / "kite.jpg"))  # 1352 x 900
    keypoints, scores = PEERS["MoveNet MultiPose 480"]().detect(image)
    assert keypoints.shape == (6, 17, 3) and keypoints.dtype == np.float32
    assert np.all(np.diff(scores) <= 0)
    hips = keypoints[:2, 11:13, :2].mean(axis=1)  # the two best: the walkers at the lower left
    assert np.all((hips[:, 0] > 100) & (hips[:, 0] < 300) & (hips[:, 1] > 650) & (hips[:, 1] < 800))


def test_the_teacher_cascade_is_a_peer_that_finds_the_people_in_a_still():
    from bench.peers import TEACHERS

    if not (TEACHERS / "movenet-thunder.onnx").exists():
        with pytest.raises(PeerUnavailable):
            PEERS["teacher cascade"]()
        return
    image = cv2.imread(str(REPO.parent / "shared" / "data" / "kite.jpg"))
    keypoints, scores = PEERS["teacher cascade"]().detect(image)
    assert keypoints.shape[1:] == (17, 3) and len(keypoints) == len(scores) >= 2
    assert np.all(np.diff(scores) <= 0)
    sure = keypoints[0][keypoints[0][:, 2] > 0.3]
    assert len(sure) >= 10
    assert (sure[:, 0] <= image.shape[1]).all() and (sure[:, 1] <= image.shape[0]).all()
