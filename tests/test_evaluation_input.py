"""staf-eval on malformed and unusual input: one line and status 2 for what cannot be scored, a
warning where poseval would reject the input or score it differently."""

import copy
import re
import json

import pytest
from click.testing import CliRunner

import poseval_fixtures as fixtures
from staf_cli.evaluate import main as staf_eval
from staf_deploy.evaluation import Rules, evaluate
from staf_deploy.posetrack import KEYPOINTS

COCO_KEYPOINTS = [
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle"]


def one_sequence():
    ground_truth, predictions = fixtures.make_case("noise", 0)
    name = sorted(ground_truth)[0]
    return name, ground_truth[name], predictions[name]


def staf_eval_lines(tmp_path, ground_truth, predictions, *options):
    gt, pred = tmp_path / "gt.json", tmp_path / "pred.json"
    gt.write_text(ground_truth if isinstance(ground_truth, str) else json.dumps(ground_truth))
    pred.write_text(predictions if isinstance(predictions, str) else json.dumps(predictions))
    result = CliRunner().invoke(staf_eval, ["--gt", str(gt), "--pred", str(pred), *options])
    return result


def nan_score(document):
    document["annotations"][0]["scores"][0] = float("nan")


def point_id(value):
    def damage(document):
        document.clear()
        document["annolist"] = [{"image": [{"name": "a.jpg"}], "annorect": [{
            "track_id": [0], "annopoints": [{"point": [{"id": [value], "x": [1], "y": [2], "score": [0.5]}]}]}]}]
    return damage


@pytest.mark.parametrize("damage, message", [
    (lambda document: document.update(images=["a"], annotations=[]), "is not valid PoseTrack 2018 JSON"),
    (nan_score, "a keypoint score in frame .* is nan"),
    (point_id(-1), "has id -1; PoseTrack 2017 ids are 0 to 14"),
    (point_id(15), "has id 15"),
    (point_id(2.5), "has id 2.5"),
    (lambda document: document["annotations"][0].update(keypoints=[1, 2]), "is not valid PoseTrack 2018"),
    (lambda document: document["annotations"][0].update(track_id=float("inf")), "OverflowError"),
    (lambda document: document["annotations"][0]["keypoints"].__setitem__(0, float("nan")),
     "has coordinate nan"),
    (lambda document: document["images"][0].update(id=document["images"][1]["id"]), "appears twice"),
])
def test_bad_predictions_give_one_line(tmp_path, damage, message):
    _, ground_truth, predictions = one_sequence()
    damage(predictions)
    result = staf_eval_lines(tmp_path, ground_truth, predictions)
    assert result.exit_code == 2, result.output
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("Error: ") and re.search(message, line), line


def test_a_nan_head_box_gives_one_line(tmp_path):
    _, ground_truth, predictions = one_sequence()
    ground_truth["annotations"][0]["bbox_head"][2] = float("nan")
    result = staf_eval_lines(tmp_path, ground_truth, predictions)
    assert result.exit_code == 2
    (line,) = result.stderr.strip().splitlines()
    assert "gt.json: a keypoint or head box in frame" in line and "coordinate nan" in line


def test_json_nested_100000_deep_gives_one_line(tmp_path):
    deep = "[" * 100_000 + "]" * 100_000
    result = staf_eval_lines(tmp_path, deep, deep)
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        f"Error: {tmp_path / 'gt.json'} is nested too deeply to be PoseTrack JSON"]


def test_images_that_are_not_objects_give_one_line(tmp_path):
    document = {"images": ["a"], "annotations": []}
    result = staf_eval_lines(tmp_path, document, document)
    assert result.exit_code == 2
    (line,) = result.stderr.strip().splitlines()
    assert "gt.json is not valid PoseTrack 2018 JSON (AttributeError" in line


def test_keypoints_are_read_by_their_names_in_categories(tmp_path):
    _, ground_truth, predictions = one_sequence()
    # The same predictions with their slots in another order, and names to say so.
    order = list(reversed(range(17)))
    reordered = copy.deepcopy(predictions)
    reordered["categories"][0]["keypoints"] = [KEYPOINTS[slot] for slot in order]
    for annotation in reordered["annotations"]:
        keypoints, scores = annotation["keypoints"], annotation["scores"]
        annotation["keypoints"] = [value for slot in order for value in keypoints[3 * slot: 3 * slot + 3]]
        annotation["scores"] = [scores[slot] for slot in order]
    as_written = fixtures.write_documents(tmp_path / "a", {"seq": predictions})
    as_reordered = fixtures.write_documents(tmp_path / "b", {"seq": reordered})
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    assert evaluate(gt, as_reordered)["ap"] == evaluate(gt, as_written)["ap"]


def test_coco_keypoint_names_are_not_read_as_head_joints(tmp_path):
    _, ground_truth, predictions = one_sequence()
    predictions["categories"][0]["keypoints"] = COCO_KEYPOINTS
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    pred = fixtures.write_documents(tmp_path / "pred", {"seq": predictions})
    report = evaluate(gt, pred)
    # The eye slots hold head_bottom and head_top; named left_eye and right_eye they are
    # nobody's head: no predictions there.
    assert report["tracking_counts"]["head_top"]["num_detections"] == 0
    assert report["tracking_counts"]["nose"]["num_detections"] > 0
    assert any("poseval rejects this file: 'categories' lacks head_bottom, head_top" in warning
               for warning in report["warnings"])


def test_frames_are_paired_by_name_and_poseval_pairing_by_position_is_flagged(tmp_path):
    _, ground_truth, predictions = one_sequence()
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    in_order = evaluate(gt, fixtures.write_documents(tmp_path / "pred", {"seq": predictions}))
    predictions["images"].reverse()
    reversed_report = evaluate(gt, fixtures.write_documents(tmp_path / "reversed", {"seq": predictions}))
    (warning,) = reversed_report.pop("warnings")
    assert "poseval pairs frames by position and would score this input differently" in warning
    in_order.pop("warnings")
    assert reversed_report == in_order


def test_missing_prediction_frames_are_empty_and_flagged(tmp_path):
    _, ground_truth, predictions = one_sequence()
    dropped = predictions["images"].pop(3)
    predictions["annotations"] = [annotation for annotation in predictions["annotations"]
                                  if annotation["image_id"] != dropped["id"]]
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    report = evaluate(gt, fixtures.write_documents(tmp_path / "pred", {"seq": predictions}),
                      rules=Rules.CORRECTED)
    assert report["warnings"] == [
        "sequence 'seq': 7 prediction frames for 8 ground-truth frames, which poseval rejects "
        "(missing frames are scored as empty here)"]
    assert report["tracking_counts"]["nose"]["num_misses"] >= 2


def test_track_ids_poseval_rejects_and_one_frame_sequences_are_flagged(tmp_path):
    _, ground_truth, predictions = one_sequence()
    predictions["annotations"][0]["track_id"] = 12345
    keep = ground_truth["images"][0]["id"]
    ground_truth["annotations"] = [annotation for annotation in ground_truth["annotations"]
                                   if annotation["image_id"] == keep]
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    warnings = evaluate(gt, fixtures.write_documents(tmp_path / "pred", {"seq": predictions}))["warnings"]
    assert any("track id 12345 is >= 10000, which poseval rejects" in warning for warning in warnings)
    assert any("has one ground-truth frame with people, on which poseval's tracking fails" in warning
               for warning in warnings)


def test_is_labeled_is_ignored_as_poseval_does_and_respected_when_corrected(tmp_path):
    _, ground_truth, predictions = one_sequence()
    ground_truth["images"][1]["is_labeled"] = False  # a frame with people, said to be unlabelled
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    pred = fixtures.write_documents(tmp_path / "pred", {"seq": predictions})
    assert evaluate(gt, pred)["labelled_frames"] == 8
    assert evaluate(gt, pred, rules=Rules.CORRECTED)["labelled_frames"] == 7


def test_names_poseval_cannot_read_are_flagged(tmp_path):
    _, ground_truth, predictions = one_sequence()
    for document in (ground_truth, predictions):
        for image in document["images"]:
            image["file_name"] = image["file_name"].replace("000100_mpii_test", "cam01")
    gt = fixtures.write_documents(tmp_path / "gt", {"seq": ground_truth})
    pred = fixtures.write_documents(tmp_path / "pred", {"seq": predictions})
    warnings = evaluate(gt, pred)["warnings"]
    assert len(warnings) == 2 and all("poseval cannot read this file: file_name" in w for w in warnings)
    assert evaluate(gt, pred, rules=Rules.CORRECTED)["warnings"] == []


def test_help_documents_both_rules():
    result = CliRunner().invoke(staf_eval, ["--help"])
    text = " ".join(result.output.split())
    assert "By default the numbers are those of the official evaluator, poseval" in text
    assert "--corrected" in text and "Fix poseval's bugs" in text
