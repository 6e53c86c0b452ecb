"""COCO keypoint evaluation (staf_deploy.evaluation.coco): name mapping, limbs-only scoring,
ignore regions, and OKS AP checked against figures worked out by hand."""

import json
import math

import numpy as np
import pytest

from staf_deploy import coco as coco_format
from staf_deploy.evaluation import coco

pytest.importorskip("pycocotools")

AIC_NAMES = ["Right Shoulder", "Right Elbow", "Right Wrist", "Left Shoulder", "Left Elbow",
             "Left Wrist", "Right Hip", "Right Knee", "Right Ankle", "Left Hip", "Left Knee",
             "Left Ankle", "Head top", "Neck"]


def _person17(x0=100.0, y0=100.0):
    """A plausible upright COCO-17 person, 100 px wide and 200 px tall, all keypoints visible."""
    layout = {"nose": (50, 10), "left_eye": (55, 5), "right_eye": (45, 5), "left_ear": (60, 8),
              "right_ear": (40, 8), "left_shoulder": (70, 40), "right_shoulder": (30, 40),
              "left_elbow": (80, 70), "right_elbow": (20, 70), "left_wrist": (85, 100),
              "right_wrist": (15, 100), "left_hip": (62, 110), "right_hip": (38, 110),
              "left_knee": (63, 150), "right_knee": (37, 150), "left_ankle": (64, 195),
              "right_ankle": (36, 195)}
    return np.array([[x0 + x, y0 + y, 2.0] for x, y in (layout[n] for n in coco_format.KEYPOINTS)])


def _write_gt(tmp_path, names, people, area=None, image_extra=None):
    annotations = []
    for number, keypoints in enumerate(people):
        annotation = {"id": number + 1, "image_id": 7, "category_id": 1, "iscrowd": 0,
                      "keypoints": np.asarray(keypoints).ravel().tolist(),
                      "bbox": [100.0, 100.0, 100.0, 200.0]}
        if area is not None:
            annotation["area"] = area
        annotations.append(annotation)
    data = {"images": [{"id": 7, "file_name": "a.jpg", "width": 400, "height": 400}
                       | (image_extra or {})],
            "annotations": annotations,
            "categories": [{"id": 1, "name": "person", "keypoints": names}]}
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(data))
    return coco.read_ground_truth(path)


def _result(keypoints17, score=0.9):
    return {"image_id": 7, "keypoints": np.asarray(keypoints17).ravel().tolist(), "score": score}


def test_names_are_mapped_to_coco17_whatever_their_spelling():
    slots = coco_format.slots_of(AIC_NAMES)
    assert slots[coco_format.KEYPOINTS.index("right_shoulder")] == 0
    assert slots[coco_format.KEYPOINTS.index("left_ankle")] == 11
    assert slots[coco_format.KEYPOINTS.index("nose")] == -1
    assert coco.scored_joints(AIC_NAMES) == coco_format.LIMB_JOINTS
    assert coco.scored_joints(coco_format.KEYPOINTS) == coco_format.KEYPOINTS


def test_the_ground_truth_against_itself_scores_100(tmp_path):
    person = _person17()
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [person], area=10000.0)
    figures = coco.evaluate(images, annotations, [_result(person)])
    assert figures["AP"] == pytest.approx(100.0)
    assert figures["AR"] == pytest.approx(100.0)


def test_a_skeleton_other_than_coco17_is_scored_on_the_limbs_only(tmp_path):
    person = _person17()
    aic = np.zeros((len(AIC_NAMES), 3))
    slots = coco_format.slots_of(AIC_NAMES)
    for slot, index in enumerate(slots):
        if index >= 0:
            aic[index] = person[slot]
    aic[12] = [150.0, 90.0, 2.0]  # head top and neck: no COCO-17 counterpart
    aic[13] = [150.0, 135.0, 2.0]
    images, annotations, scored = _write_gt(tmp_path, AIC_NAMES, [aic], area=10000.0)
    assert scored == coco_format.LIMB_JOINTS
    assert annotations[0]["num_keypoints"] == 12
    wrong_head = person.copy()
    wrong_head[:5, :2] += 300.0  # far off, and not scored
    assert coco.evaluate(images, annotations, [_result(wrong_head)])["AP"] == pytest.approx(100.0)


def test_oks_thresholds_match_a_hand_computed_displacement(tmp_path):
    """Every keypoint moved by d px: OKS = mean_k exp(-d^2 / (2 area (2 sigma_k)^2)). Choose d
    so that OKS lies between 0.5 and 0.75: AP50 is 100 and AP75 is 0."""
    area, person = 10000.0, _person17()
    k = 2 * coco.OKS_SIGMAS

    def oks(d):
        return float(np.mean(np.exp(-d * d / (2 * area * k * k))))

    d = next(d for d in np.arange(1.0, 60.0, 0.5) if 0.55 < oks(d) < 0.7)
    moved = person.copy()
    moved[:, 0] += d
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [person], area=area)
    figures = coco.evaluate(images, annotations, [_result(moved)])
    assert figures["AP50"] == pytest.approx(100.0)
    assert figures["AP75"] == pytest.approx(0.0)
    # AP averages thresholds 0.50, 0.55, ..., 0.95: the prediction passes those <= its OKS.
    passed = sum(t <= oks(d) for t in np.linspace(0.5, 0.95, 10))
    assert figures["AP"] == pytest.approx(10.0 * passed)


def test_a_box_without_area_gets_the_coco_ratio_of_its_box(tmp_path):
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [_person17()])
    assert annotations[0]["area"] == pytest.approx(coco.AREA_PER_BOX_AREA * 100.0 * 200.0)


def test_a_false_positive_ranked_above_the_true_person_lowers_ap(tmp_path):
    person = _person17()
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [person], area=10000.0)
    stray = _person17(250.0, 150.0)
    first = coco.evaluate(images, annotations, [_result(person, 0.9), _result(stray, 0.1)])
    second = coco.evaluate(images, annotations, [_result(person, 0.1), _result(stray, 0.9)])
    assert first["AP"] == pytest.approx(100.0)
    assert second["AP"] < 60.0


def test_predicted_keypoints_inside_ignore_regions_are_dropped(tmp_path):
    person = _person17()
    region = {"ignore_regions_x": [[240, 360, 360, 240]], "ignore_regions_y": [[140, 140, 360, 360]]}
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [person], area=10000.0,
                                       image_extra=region)
    stray = _person17(250.0, 150.0)  # wholly inside the region: not a false positive
    figures = coco.evaluate(images, annotations, [_result(person, 0.1), _result(stray, 0.9)])
    assert figures["AP"] == pytest.approx(100.0)


def test_a_result_for_an_unknown_image_is_one_clear_error(tmp_path):
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [_person17()])
    with pytest.raises(coco.CocoEvaluationError, match="image_id 8"):
        coco.evaluate(images, annotations, [_result(_person17()) | {"image_id": 8}])


def test_a_file_that_is_not_coco_ground_truth_is_one_clear_error(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("[1, 2]")
    with pytest.raises(coco.CocoEvaluationError, match="not COCO-style"):
        coco.read_ground_truth(path)


def test_no_ground_truth_in_a_size_range_is_nan_not_zero(tmp_path):
    person = _person17()
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [person], area=5000.0)
    figures = coco.evaluate(images, annotations, [_result(person)])
    assert figures["AP_medium"] == pytest.approx(100.0)  # 32^2 to 96^2 px is COCO's "medium"
    assert math.isnan(figures["AP_large"])


def test_a_labelled_person_inside_an_ignore_region_is_not_a_miss(tmp_path):
    person, hidden = _person17(), _person17(250.0, 150.0)
    region = {"ignore_regions_x": [[240, 360, 360, 240]], "ignore_regions_y": [[140, 140, 360, 360]]}
    images, annotations, _ = _write_gt(tmp_path, coco_format.KEYPOINTS, [person, hidden],
                                       area=10000.0, image_extra=region)
    assert [a["num_keypoints"] for a in annotations] == [17, 0]  # pycocotools ignores the 0
    figures = coco.evaluate(images, annotations, [_result(person)])
    assert figures["AP"] == pytest.approx(100.0) and figures["AR"] == pytest.approx(100.0)


def test_results_named_by_file_find_their_image_by_path_then_by_unique_name():
    images = [{"id": 1, "file_name": "images/a/000000.jpg"},
              {"id": 2, "file_name": "images/b/000000.jpg"},
              {"id": 3, "file_name": "images/b/000001.jpg"}]
    named = coco.with_image_ids(images, [{"file_name": "images/b/000000.jpg"},
                                         {"file_name": "elsewhere/000001.jpg"}, {"image_id": 1}])
    assert [r["image_id"] for r in named] == [2, 3, 1]
    with pytest.raises(coco.CocoEvaluationError, match="matches 2 ground-truth images"):
        coco.with_image_ids(images, [{"file_name": "000000.jpg"}])


def test_a_frame_without_people_maps_to_no_coco_keypoints():
    slots = coco_format.slots_of(AIC_NAMES)
    assert coco_format.to_coco17(np.zeros((0, len(AIC_NAMES), 3), np.float32), slots).shape == \
        (0, 17, 3)
    two = coco_format.to_coco17(np.ones((2, len(AIC_NAMES), 3)), slots)
    assert two.shape == (2, 17, 3) and (two[:, slots >= 0] == 1).all() and (two[:, :5] == 0).all()
