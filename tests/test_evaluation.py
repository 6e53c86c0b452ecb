import copy
import json
import random
import re

import numpy as np
import pytest
from click.testing import CliRunner

from staf_cli.evaluate import main as staf_eval
from staf_deploy.evaluation import EvaluationError, Rules, evaluate, format_report, read_sequences
from staf_deploy.evaluation.metrics import average_precision
from staf_deploy.posetrack import JOINTS, KEYPOINTS

# Head box 30 x 40: diagonal 50, head size 30, so a joint matches within 15 px.
HEAD_BOX = [0, 0, 30, 40]
ALL = 100.0
FIVE_OF_SIX = 100 * 5 / 6


# A scene is {sequence: [frame]}, frame = {"name", "labelled", "people", "ignore"}, person =
# {"track_id", "joints": {joint name: (x, y)}, "scores": {joint name: score}, "head_box"}.

def person(track_id, left, top, score=0.9):
    joints = {name: (left + 20.0 * (index % 3), top + 40.0 * (index // 3))
              for index, name in enumerate(JOINTS)}
    head_box = [left + HEAD_BOX[0], top + HEAD_BOX[1], HEAD_BOX[2], HEAD_BOX[3]]
    return {"track_id": track_id, "joints": joints, "scores": dict.fromkeys(joints, score),
            "head_box": head_box}


def two_people_three_frames():
    """Person 1 at x 100, person 2 at x 400, three labelled frames and one unlabelled."""
    frames = [{"name": f"images/seq/{index:06d}.jpg", "labelled": True, "ignore": [],
               "people": [person(1, 100 + index, 50), person(2, 400, 60 + index)]}
              for index in range(3)]
    frames.append({"name": "images/seq/000003.jpg", "labelled": False, "ignore": [], "people": []})
    return {"seq": frames}


def predictions_for(scene):
    """Perfect predictions: the ground truth, with a person on the unlabelled frame too."""
    predictions = copy.deepcopy(scene)
    for frames in predictions.values():
        for frame in frames:
            frame["ignore"] = []
            if not frame["labelled"]:
                frame["people"] = [person(7, 10, 10)]
    return predictions


def posetrack18(frames, with_head_boxes=True):
    images, annotations = [], []
    for image_id, frame in enumerate(frames):
        number = re.search(r"(\d+)\.jpg$", frame["name"])
        images.append({
            "id": image_id, "file_name": frame["name"], "vid_id": 1,
            "frame_id": int(number.group(1)) if number else image_id,
            "is_labeled": frame["labelled"],
            "ignore_regions_x": [[x for x, _ in region] for region in frame["ignore"]],
            "ignore_regions_y": [[y for _, y in region] for region in frame["ignore"]],
        })
        for body in frame["people"]:
            keypoints, scores = [0.0] * 51, [0.0] * 17
            for name, (x, y) in body["joints"].items():
                slot = KEYPOINTS.index(name)
                keypoints[3 * slot: 3 * slot + 3] = [x, y, 1]
                scores[slot] = body["scores"][name]
            annotation = {"image_id": image_id, "track_id": body["track_id"],
                          "keypoints": keypoints, "scores": scores}
            if with_head_boxes:
                annotation["bbox_head"] = body["head_box"]
            annotations.append(annotation)
    return {"images": images, "annotations": annotations,
            "categories": [{"name": "person", "keypoints": KEYPOINTS}]}


def posetrack17(frames):
    annolist = []
    for frame in frames:
        annorect = []
        for body in frame["people"]:
            x, y, width, height = body["head_box"]
            points = [{"id": [JOINTS.index(name)], "x": [px], "y": [py], "score": [body["scores"][name]]}
                      for name, (px, py) in body["joints"].items()]
            annorect.append({"track_id": [body["track_id"]], "score": [1.0],
                             "x1": [x], "y1": [y], "x2": [x + width], "y2": [y + height],
                             "annopoints": [{"point": points}]})
        annolist.append({
            "image": [{"name": frame["name"]}], "annorect": annorect,
            "is_labeled": [int(frame["labelled"])],
            "ignore_regions": [{"point": [{"x": [px], "y": [py]} for px, py in region]}
                               for region in frame["ignore"]],
        })
    return {"annolist": annolist}


def write(folder, scene, layout=posetrack18):
    folder.mkdir(parents=True, exist_ok=True)
    for name, frames in scene.items():
        (folder / f"{name}.json").write_text(json.dumps(layout(frames)))
    return folder


def run(tmp_path, scene, predictions, tracking=True, layout=posetrack18):
    """The corrected rules, which these hand-worked cases check; tests/test_poseval_parity.py
    checks the default (poseval's) rules against poseval itself."""
    return evaluate(write(tmp_path / "gt", scene, layout), write(tmp_path / "pred", predictions, layout),
                    tracking, rules=Rules.CORRECTED)


def joint(metric, name):
    return metric["joints"][name]


def test_perfect_predictions_score_100_everywhere(tmp_path):
    scene = two_people_three_frames()
    report = run(tmp_path, scene, predictions_for(scene))
    for metric in ("ap", "mota", "motp", "precision", "recall"):
        assert all(value == pytest.approx(ALL) for value in report[metric]["joints"].values())
        assert report[metric]["groups"]["Total"] == pytest.approx(ALL)
    assert report["labelled_frames"] == 3
    assert report["ground_truth"]["pseudo"] is False
    assert report["tracking_counts"]["nose"] == {
        "num_objects": 6, "num_misses": 0, "num_switches": 0, "num_false_positives": 0,
        "num_detections": 6}


def test_one_missed_joint(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    missed = predictions["seq"][0]["people"][0]
    del missed["joints"]["left_wrist"]
    report = run(tmp_path, scene, predictions)
    # 5 of 6 ground-truth left wrists found, all correct: AP = recall 5/6 x precision 1.
    assert joint(report["ap"], "left_wrist") == pytest.approx(FIVE_OF_SIX)
    assert joint(report["ap"], "right_wrist") == pytest.approx(ALL)
    assert report["ap"]["groups"]["Wrist"] == pytest.approx((ALL + FIVE_OF_SIX) / 2)
    assert report["ap"]["groups"]["Total"] == pytest.approx((14 * ALL + FIVE_OF_SIX) / 15)
    # One miss in 6: MOTA 1 - 1/6.
    assert joint(report["mota"], "left_wrist") == pytest.approx(FIVE_OF_SIX)
    assert joint(report["recall"], "left_wrist") == pytest.approx(FIVE_OF_SIX)
    assert joint(report["precision"], "left_wrist") == pytest.approx(ALL)
    assert report["mota"]["groups"]["Total"] == pytest.approx((14 * ALL + FIVE_OF_SIX) / 15)


def test_one_missed_person(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    del predictions["seq"][2]["people"][1]
    report = run(tmp_path, scene, predictions)
    for metric in ("ap", "mota", "recall"):
        assert report[metric]["groups"]["Total"] == pytest.approx(FIVE_OF_SIX)
    assert report["precision"]["groups"]["Total"] == pytest.approx(ALL)


def test_one_id_switch(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    predictions["seq"][2]["people"][1]["track_id"] = 3
    report = run(tmp_path, scene, predictions)
    assert report["ap"]["groups"]["Total"] == pytest.approx(ALL)
    # One switch per joint in 6 ground-truth joints; a switch still counts as a match.
    assert report["tracking_counts"]["head_top"]["num_switches"] == 1
    assert report["mota"]["groups"]["Total"] == pytest.approx(FIVE_OF_SIX)
    assert report["precision"]["groups"]["Total"] == pytest.approx(ALL)
    assert report["recall"]["groups"]["Total"] == pytest.approx(ALL)


def test_one_false_positive_scored_above_the_true_ones(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    predictions["seq"][1]["people"].append(person(9, 700, 50, score=0.95))
    report = run(tmp_path, scene, predictions)
    # Ranked: the false positive first, then 6 true ones; precision made monotone is 6/7 at
    # every recall, so AP = 6/7.
    assert report["ap"]["groups"]["Total"] == pytest.approx(100 * 6 / 7)
    assert report["mota"]["groups"]["Total"] == pytest.approx(FIVE_OF_SIX)
    assert report["precision"]["groups"]["Total"] == pytest.approx(100 * 6 / 7)
    assert report["recall"]["groups"]["Total"] == pytest.approx(ALL)


def test_mislocated_joint_with_tied_scores(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    knee = predictions["seq"][2]["people"][1]["joints"]  # ranked last among the tied scores
    knee["left_knee"] = (knee["left_knee"][0] + 20, knee["left_knee"][1])  # 20 px > 15 px
    report = run(tmp_path, scene, predictions)
    # All six scores tie: one threshold with precision 5/6 at recall 5/6, AP = 25/36.
    assert joint(report["ap"], "left_knee") == pytest.approx(100 * 25 / 36)
    # One miss and one false positive in 6.
    assert joint(report["mota"], "left_knee") == pytest.approx(100 * 4 / 6)


def test_motp_is_one_minus_the_mean_normalised_distance(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    for frame in predictions["seq"]:
        for body in frame["people"]:
            body["joints"] = {name: (x + 3, y) for name, (x, y) in body["joints"].items()}
    report = run(tmp_path, scene, predictions)
    assert report["motp"]["groups"]["Total"] == pytest.approx(100 * (1 - 3 / 30))
    assert report["ap"]["groups"]["Total"] == pytest.approx(ALL)
    assert report["mota"]["groups"]["Total"] == pytest.approx(ALL)


def test_people_in_ignore_regions_are_dropped(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    predictions["seq"][1]["people"].append(person(9, 700, 50, score=0.95))
    scene["seq"][1]["ignore"] = [[(650, 0), (800, 0), (800, 400), (650, 400)]]
    report = run(tmp_path, scene, predictions)
    assert report["ap"]["groups"]["Total"] == pytest.approx(ALL)
    assert report["mota"]["groups"]["Total"] == pytest.approx(ALL)


def test_aggregates_over_sequences(tmp_path):
    scene = two_people_three_frames()
    scene["other"] = copy.deepcopy(scene["seq"])
    predictions = predictions_for(scene)
    predictions["seq"][2]["people"][1]["track_id"] = 3
    report = run(tmp_path, scene, predictions)
    # One switch in 12 ground-truth joints.
    assert report["mota"]["groups"]["Total"] == pytest.approx(100 * 11 / 12)
    assert report["sequences"] == 2


def shuffled(scene, seed):
    rng = random.Random(seed)
    scene = copy.deepcopy(scene)
    for frames in scene.values():
        rng.shuffle(frames)
        for frame in frames:
            rng.shuffle(frame["people"])
    return dict(rng.sample(sorted(scene.items()), len(scene)))


def test_input_order_changes_nothing(tmp_path):
    scene = two_people_three_frames()
    scene["other"] = copy.deepcopy(scene["seq"])
    predictions = predictions_for(scene)
    predictions["seq"][2]["people"][1]["track_id"] = 3
    predictions["other"][1]["people"].append(person(9, 700, 50, score=0.95))
    expected = run(tmp_path / "ordered", scene, predictions)
    for seed in range(3):
        report = run(tmp_path / f"shuffled{seed}", shuffled(scene, seed), shuffled(predictions, seed + 10))
        assert any("poseval pairs frames by position" in warning for warning in report.pop("warnings"))
        assert report == {key: value for key, value in expected.items() if key != "warnings"}


def test_both_formats_give_the_same_numbers(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    predictions["seq"][2]["people"][1]["track_id"] = 3
    predictions["seq"][1]["people"].append(person(9, 700, 50, score=0.95))
    scene["seq"][1]["ignore"] = [[(650, 0), (800, 0), (800, 400), (650, 400)]]
    from_2018 = run(tmp_path / "2018", scene, predictions, layout=posetrack18)
    from_2017 = run(tmp_path / "2017", scene, predictions, layout=posetrack17)
    assert from_2018["ap"]["groups"]["Total"] == pytest.approx(ALL)
    assert from_2018["mota"]["groups"]["Total"] == pytest.approx(FIVE_OF_SIX)
    assert from_2017 == from_2018
    mixed = evaluate(write(tmp_path / "mixed_gt", scene, posetrack17),
                     write(tmp_path / "mixed_pred", predictions, posetrack18), rules=Rules.CORRECTED)
    assert mixed == from_2018


def test_two_files_are_one_sequence_whatever_their_names(tmp_path):
    scene = two_people_three_frames()
    gt_file, pred_file = tmp_path / "ground_truth.json", tmp_path / "tracker_output.json"
    gt_file.write_text(json.dumps(posetrack18(scene["seq"])))
    pred_file.write_text(json.dumps(posetrack18(predictions_for(scene)["seq"])))
    assert evaluate(gt_file, pred_file, rules=Rules.CORRECTED)["ap"]["groups"]["Total"] == pytest.approx(ALL)


def test_pseudo_ground_truth_derives_head_boxes_from_keypoints(tmp_path):
    body = person(1, 100, 50)
    # head_bottom -> head_top 30 px: a 30 px square head box, head size 0.6 * 30 * sqrt(2)
    # = 25.46, so joints match within 12.73 px.
    body["joints"]["head_bottom"] = (100.0, 80.0)
    body["joints"]["head_top"] = (100.0, 50.0)
    scene = {"seq": [{"name": "a.jpg", "labelled": True, "ignore": [], "people": [body]}]}
    near, far = copy.deepcopy(scene), copy.deepcopy(scene)
    near["seq"][0]["people"][0]["joints"]["nose"] = (body["joints"]["nose"][0] + 12.5, body["joints"]["nose"][1])
    far["seq"][0]["people"][0]["joints"]["nose"] = (body["joints"]["nose"][0] + 13, body["joints"]["nose"][1])
    gt_folder = tmp_path / "gt"
    gt_folder.mkdir()
    (gt_folder / "seq.json").write_text(json.dumps(posetrack18(scene["seq"], with_head_boxes=False)))
    near_report = evaluate(gt_folder, write(tmp_path / "near", near), rules=Rules.CORRECTED)
    far_report = evaluate(gt_folder, write(tmp_path / "far", far), rules=Rules.CORRECTED)
    assert joint(near_report["ap"], "nose") == pytest.approx(ALL)
    assert joint(far_report["ap"], "nose") == 0.0
    assert near_report["ground_truth"]["pseudo"] is True
    assert near_report["ground_truth"]["head_boxes_derived_from_keypoints"] == 1
    assert near_report["ground_truth"]["people_dropped_without_head_box"] == 0
    assert "Note: pseudo-ground-truth: 1 ground-truth people had no head box" in format_report(near_report)


def test_pseudo_ground_truth_legs_only_get_a_head_box_from_their_keypoints_box(tmp_path):
    legs_only = person(1, 100, 50)
    legs_only["joints"] = {name: xy for name, xy in legs_only["joints"].items()
                           if name.endswith(("knee", "ankle"))}
    # Knees and ankles span 40 x 40 px: a 5 px square head box, head size 0.6 * 5 * sqrt(2)
    # = 4.24, so joints match within 2.12 px.
    near, far = copy.deepcopy(legs_only), copy.deepcopy(legs_only)
    near["joints"]["left_knee"] = (near["joints"]["left_knee"][0] + 2.0, near["joints"]["left_knee"][1])
    far["joints"]["left_knee"] = (far["joints"]["left_knee"][0] + 2.3, far["joints"]["left_knee"][1])
    gt_folder = tmp_path / "gt"
    gt_folder.mkdir()
    frame = {"name": "a.jpg", "labelled": True, "ignore": []}
    (gt_folder / "seq.json").write_text(
        json.dumps(posetrack18([dict(frame, people=[legs_only])], with_head_boxes=False)))
    for body, expected in ((near, ALL), (far, 0.0)):
        report = evaluate(gt_folder, write(tmp_path / str(expected), {"seq": [dict(frame, people=[body])]}),
                          rules=Rules.CORRECTED)
        assert joint(report["ap"], "left_knee") == expected
        assert report["ground_truth"]["head_boxes_derived_from_keypoints"] == 1
        assert report["ground_truth"]["people_dropped_without_head_box"] == 0


def test_a_person_without_any_head_box_is_dropped_with_its_matched_prediction(tmp_path):
    # Person 2 has one keypoint: no head box can be derived. It is dropped, and its identical
    # prediction with it (matched with the sequence's median head size), as an ignore region
    # would drop it; a false positive elsewhere is still one.
    one_point = person(2, 400, 60)
    one_point["joints"] = {"left_knee": one_point["joints"]["left_knee"]}
    scene = {"seq": [{"name": f"{index:06d}.jpg", "labelled": True, "ignore": [],
                      "people": [person(1, 100 + index, 50), one_point]} for index in range(2)]}
    predictions = copy.deepcopy(scene)
    predictions["seq"][1]["people"].append(person(9, 700, 50, score=0.95))
    gt_folder = tmp_path / "gt"
    gt_folder.mkdir()
    (gt_folder / "seq.json").write_text(json.dumps(posetrack18(scene["seq"], with_head_boxes=False)))
    report = evaluate(gt_folder, write(tmp_path / "pred", predictions), rules=Rules.CORRECTED)
    assert report["ground_truth"]["people_dropped_without_head_box"] == 2
    assert report["ground_truth"]["predictions_dropped_with_them"] == 2
    assert report["tracking_counts"]["left_knee"]["num_objects"] == 2
    assert report["tracking_counts"]["left_knee"]["num_false_positives"] == 1
    assert report["tracking_counts"]["nose"]["num_false_positives"] == 1


def test_prediction_frames_named_otherwise_are_paired_by_position_with_a_warning(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    expected = run(tmp_path / "named", scene, predictions)
    for number, frame in enumerate(predictions["seq"], 1):  # numbered from 1, the truth from 0
        frame["name"] = f"images/seq/{number:06d}.jpg"
    report = run(tmp_path / "renamed", scene, predictions)
    assert report.pop("warnings") == [
        "sequence 'seq': the prediction's frames are named otherwise than the ground truth's "
        "(4 of 4 differ), so they are paired by position, as poseval pairs them: prediction "
        "'images/seq/000001.jpg' with ground truth 'images/seq/000000.jpg' and 3 more; each "
        "ground-truth frame's number is the prediction's -1"]
    assert report == {key: value for key, value in expected.items() if key != "warnings"}


def test_prediction_frames_unknown_to_the_ground_truth_raise(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    predictions["seq"].append(dict(predictions["seq"][0], name="images/elsewhere/000009.jpg"))
    with pytest.raises(EvaluationError, match="1 frame\\(s\\) not in the ground truth of sequence 'seq'"):
        run(tmp_path, scene, predictions)


def test_average_precision_by_hand():
    # Ranked T F T with 4 positives: P/R points (1/4, 1), (2/4, 2/3); AP = 1/4 + 1/4 * 2/3.
    assert average_precision([0.9, 0.8, 0.7], [True, False, True], 4) == pytest.approx(100 * 5 / 12)
    assert average_precision([], [], 3) == 0.0
    assert np.isnan(average_precision([0.5], [False], 0))


def test_unlabelled_frames_do_not_count(tmp_path):
    scene = two_people_three_frames()
    for frame in scene["seq"][1:]:
        frame["labelled"] = False
    report = run(tmp_path, scene, predictions_for(two_people_three_frames()))
    assert report["labelled_frames"] == 1
    assert report["tracking_counts"]["nose"]["num_objects"] == 2


@pytest.mark.parametrize("damage, message", [
    (lambda gt, pred: pred.update(other=pred.pop("seq")), "no prediction file for ground-truth "
     "sequence(s): seq (poseval scores no split with a prediction missing, and neither does "
     "staf-eval)"),
    (lambda gt, pred: pred["seq"][0]["people"][1].update(track_id=1), "track id 1 appears twice in frame"),
])
def test_inconsistent_inputs_raise(tmp_path, damage, message):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    damage(scene, predictions)
    with pytest.raises(EvaluationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        run(tmp_path, scene, predictions)


def test_missing_prediction_scores_raise(tmp_path):
    scene = two_people_three_frames()
    pred = posetrack18(predictions_for(scene)["seq"])
    del pred["annotations"][0]["scores"]
    (tmp_path / "pred.json").write_text(json.dumps(pred))
    with pytest.raises(EvaluationError, match="pred.json: a predicted joint in frame .* has no score"):
        read_sequences(tmp_path / "pred.json", predictions=True, rules=Rules.CORRECTED)
    # poseval ranks them last with score -9999; so do the default rules, and say so.
    (sequence,) = read_sequences(tmp_path / "pred.json", predictions=True).values()
    assert sequence.frames[0].people[0].scores[0] == -9999
    assert any("ranked last with score -9999, as poseval does" in warning
               for warning in sequence.warnings)


def test_unreadable_inputs_raise(tmp_path):
    (tmp_path / "broken.json").write_text("{not json")
    (tmp_path / "other.json").write_text(json.dumps({"people": []}))
    (tmp_path / "bad.json").write_text(json.dumps({"annolist": [{"image": []}]}))
    with pytest.raises(EvaluationError, match="broken.json is not valid JSON"):
        read_sequences(tmp_path / "broken.json")
    with pytest.raises(EvaluationError, match="neither PoseTrack 2017"):
        read_sequences(tmp_path / "other.json")
    with pytest.raises(EvaluationError, match="bad.json is not valid PoseTrack 2017 JSON"):
        read_sequences(tmp_path / "bad.json")
    with pytest.raises(EvaluationError, match="no such file or folder"):
        read_sequences(tmp_path / "missing")


def test_cli_prints_the_table_and_writes_json(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    predictions["seq"][2]["people"][1]["track_id"] = 3
    gt, pred = write(tmp_path / "gt", scene), write(tmp_path / "pred", predictions)
    result = CliRunner().invoke(staf_eval, ["--gt", str(gt), "--pred", str(pred), "--corrected",
                                            "--json", str(tmp_path / "out.json")])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines.pop(0).startswith("Scored with corrected rules (--corrected)")
    header = "      & Head & Shoulder & Elbow & Wrist & Hip & Knee & Ankle & Total\\\\"
    assert lines[:3] == [
        "Average Precision (AP) metric:", header,
        "AP    & 100.0 &    100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0\\\\"]
    assert lines[4:] == [
        "Multiple Object Tracking (MOT) metrics:", header,
        "MOTA  & 83.3 &     83.3 &  83.3 &  83.3 & 83.3 & 83.3 &  83.3 &  83.3\\\\",
        "MOTP  & 100.0 &    100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0\\\\",
        "Prec  & 100.0 &    100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0\\\\",
        "Rec   & 100.0 &    100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0 & 100.0\\\\"]
    written = json.loads((tmp_path / "out.json").read_text())
    assert written["mota"]["joints"]["nose"] == pytest.approx(FIVE_OF_SIX)


def test_cli_reports_errors_in_one_line_with_status_2(tmp_path):
    scene = two_people_three_frames()
    gt = write(tmp_path / "gt", scene)
    pred = write(tmp_path / "pred", {"elsewhere": scene["seq"]})
    result = CliRunner().invoke(staf_eval, ["--gt", str(gt), "--pred", str(pred)])
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        "Error: no prediction file for ground-truth sequence(s): seq (poseval scores no split "
        "with a prediction missing, and neither does staf-eval)"]


def test_files_named_as_no_ground_truth_sequence_are_left_out_with_a_note(tmp_path):
    scene = two_people_three_frames()
    predictions = predictions_for(scene)
    expected = run(tmp_path / "alone", scene, predictions)
    pred = write(tmp_path / "with_others", predictions | {"extra": predictions["seq"]})
    (pred / "summary.json").write_text('{"totals": {}, "videos": []}')
    report = evaluate(write(tmp_path / "gt", scene), pred, rules=Rules.CORRECTED)
    assert report.pop("notes") == [f"{pred}: 2 file(s) named as no ground-truth sequence left "
                                   "out, as poseval leaves them: extra.json, summary.json"]
    assert expected.pop("notes") == [] and report == expected
