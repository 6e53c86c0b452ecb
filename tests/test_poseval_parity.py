"""staf-eval against the official evaluator, poseval, run from ../shared/reference/poseval.

The default rules must give poseval's numbers (per joint, per group and Total, to 0.05) on
generated fixtures; poseval must read staf-track's posetrack18 output and score it 100 against
itself.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner

import poseval_fixtures as fixtures
from poseval_fixtures import assert_same_figures
from conftest import SAMPLE
from staf_cli.evaluate import main as staf_eval
from staf_cli.track import main as staf_track
from staf_deploy.evaluation import Rules, evaluate
from staf_deploy.formats import PoseTrack18Writer
from staf_deploy.posetrack import JOINTS
from staf_deploy.results import FrameResult, Person
from staf_deploy.skeletons import SKELETONS

pytestmark = pytest.mark.skipif(
    not fixtures.poseval_available(),
    reason=f"the reference poseval is not at {fixtures.POSEVAL_ROOT}")



@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("case", fixtures.CASES)
def test_default_rules_give_poseval_numbers(tmp_path, case, seed):
    gt, pred = fixtures.write_case(tmp_path, case, seed)
    reference = fixtures.run_poseval(gt, pred, tmp_path / "poseval")
    report = evaluate(gt, pred)
    assert_same_figures(fixtures.staf_figures(report), reference, f"{case} seed {seed}")
    expected_warnings = ["head_top is absent from the ground truth: poseval scores its AP 0 and "
                         "counts it in Total (--corrected leaves it out)"] if case in ("absent_joints", "everything") else []
    assert report["warnings"] == expected_warnings


@pytest.mark.parametrize("case", ["everything", "overlap"])
def test_default_rules_give_poseval_numbers_on_posetrack17_files(tmp_path, case):
    gt, pred = fixtures.write_case(tmp_path, case, 0, layout=fixtures.as_posetrack17)
    reference = fixtures.run_poseval(gt, pred, tmp_path / "poseval")
    assert_same_figures(fixtures.staf_figures(evaluate(gt, pred)), reference, f"{case} 2017")


@pytest.mark.parametrize("case, metric, direction", [
    ("noise", "motp", +1),           # MOTP from the matches only, not every event
    ("empty_frames", "ap", -1),      # predictions on an empty ground-truth frame are false
    ("empty_frames", "mota", -1),    # an empty prediction frame misses everybody on it
    ("overlap", "ap", +1),           # best pairs first, not each prediction's best person
    ("ties", "ap", -1),              # tied scores as one threshold
    ("absent_joints", "ap", +1),     # head_top, absent, is left out rather than 0
])
def test_corrected_rules_move_the_numbers_as_the_readme_says(tmp_path, case, metric, direction):
    gt, pred = fixtures.write_case(tmp_path, case, 0)
    default = evaluate(gt, pred)[metric]["groups"]["Total"]
    corrected = evaluate(gt, pred, rules=Rules.CORRECTED)[metric]["groups"]["Total"]
    assert np.sign(corrected - default) == direction, (default, corrected)


def test_corrected_rules_keep_the_last_frame(tmp_path):
    # An id switch on the last frame only: poseval does not see it.
    ground_truth, predictions = fixtures.make_case("noise", 0)
    for document in predictions.values():
        last = max(image["id"] for image in document["images"])
        for annotation in document["annotations"]:
            if annotation["image_id"] == last:
                annotation["track_id"] += 100
    gt = fixtures.write_documents(tmp_path / "gt", ground_truth)
    pred = fixtures.write_documents(tmp_path / "pred", predictions)
    assert evaluate(gt, pred)["tracking_counts"]["nose"]["num_switches"] == 0
    assert evaluate(gt, pred, rules=Rules.CORRECTED)["tracking_counts"]["nose"]["num_switches"] > 0


def frames_of_a_body21a_tracker():
    """Three people walking for 6 frames, BODY_21A keypoints (it has a head top)."""
    skeleton = SKELETONS["BODY_21A"]
    frames = []
    for index in range(6):
        people = []
        for track_id in range(3):
            keypoints = np.zeros((len(skeleton["keypoints"]), 3))
            for k in range(len(skeleton["keypoints"])):
                keypoints[k] = (100 + 150 * track_id + 3 * index + 7 * (k % 4), 80 + 9 * k, 0.3 + 0.03 * k)
            people.append(Person(id=track_id, score=0.9, keypoints=keypoints))
        frames.append(FrameResult(index=index, time=index / 25, people=people))
    return skeleton, frames


def test_poseval_reads_our_output_and_scores_it_100_against_itself(tmp_path):
    skeleton, frames = frames_of_a_body21a_tracker()
    for folder in ("gt", "pred"):
        (tmp_path / folder).mkdir()
        video = {"path": "/videos/walk.mp4"}
        model = {"name": "staf-body21a", "type": "staf", "topology": "B"}
        with PoseTrack18Writer(tmp_path / folder / "walk.json", video, model, skeleton) as writer:
            for frame in frames:
                writer.write(frame)
    reference = fixtures.run_poseval(tmp_path / "gt", tmp_path / "pred", tmp_path / "poseval")
    for metric in ("ap", "mota", "precision", "recall"):
        assert reference["joints"][metric][-1] == pytest.approx(100), metric
    assert_same_figures(fixtures.staf_figures(evaluate(tmp_path / "gt", tmp_path / "pred")),
                        reference, "our output")


@pytest.fixture(scope="module")
def tracked_sample(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tracked")
    (folder / "gt").mkdir()
    out = folder / "gt" / "vtest-walkers.json"
    result = CliRunner().invoke(staf_track, [str(SAMPLE), "-o", str(out), "--max-frames", "12",
                                             "--format", "posetrack18", "--quiet"])
    assert result.exit_code == 0, result.output
    (folder / "pred").mkdir()
    (folder / "pred" / out.name).write_text(out.read_text())
    return folder


def test_poseval_reads_staf_track_output_and_staf_eval_agrees(tmp_path, tracked_sample):
    gt, pred = tracked_sample / "gt", tracked_sample / "pred"
    document = json.loads((gt / "vtest-walkers.json").read_text())
    assert document["images"][0]["file_name"] == "images/000000_mpii_vtest-walkers/000000.jpg"
    assert all(annotation["bbox_head_derived"] for annotation in document["annotations"])
    reference = fixtures.run_poseval(gt, pred, tmp_path / "poseval")
    report = evaluate(gt, pred)
    assert_same_figures(fixtures.staf_figures(report), reference, "staf-track output")
    # COCO-18 has no head top: poseval scores its AP 0 and counts it in Total (14 / 15).
    for index, joint in enumerate(JOINTS):
        assert reference["joints"]["ap"][index] == pytest.approx(0 if joint == "head_top" else 100)
    assert reference["joints"]["mota"][-1] == pytest.approx(100)
    assert any("head_top" in warning for warning in report["warnings"])
    corrected = evaluate(gt, pred, rules=Rules.CORRECTED)
    for metric in ("ap", "mota", "precision", "recall"):
        assert corrected[metric]["groups"]["Total"] == pytest.approx(100), metric


def test_staf_eval_on_its_own_file_gives_100_100(tracked_sample):
    out = tracked_sample / "gt" / "vtest-walkers.json"
    result = CliRunner().invoke(staf_eval, ["--gt", str(out), "--pred", str(out), "--corrected"])
    assert result.exit_code == 0, result.output
    rows = {line.split()[0]: line for line in result.stdout.splitlines() if "&" in line}
    assert rows["AP"].rstrip("\\").split("&")[-1].strip() == "100.0"
    assert rows["MOTA"].rstrip("\\").split("&")[-1].strip() == "100.0"
