"""A PoseTrack split tracked by staf-batch and scored by staf-eval, two commands, against poseval.

The split is built in a temporary folder as PoseTrack lays one out (images/val/SEQUENCE/ and
annotations/val/SEQUENCE.json), twice: its frames numbered from 0 (PoseTrack 2018) and from 1
(PoseTrack 2017). Its sequences: the shared PoseTrack 2018 val sequence with its human labels
(its one labelled frame shown twice: poseval's tracking leaves out a sequence's last frame and
fails on a sequence with no other), and the shipped sample's first frames with
pseudo-ground-truth (staf-track at a lower height on the same frames, so that the two disagree
somewhat).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import poseval_fixtures as fixtures
from conftest import REPO, SHARED_DATA, write_frames
from poseval_fixtures import assert_same_figures
from staf_cli.evaluate import main as staf_eval
from staf_cli.track import main as staf_track
from staf_deploy.evaluation import evaluate, report_as_json

POSETRACK = SHARED_DATA / "labelled" / "posetrack18"
LABELLED = "012834_mpii_test"  # PoseTrack's, human labels
WALKERS = "000001_mpii_walkers"  # the sample's frames, pseudo-ground-truth
WALKER_FRAMES = 6
SHOWINGS = 2  # of the labelled sequence's one frame

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not POSETRACK.is_dir(), reason=f"{POSETRACK} not present"),
    pytest.mark.skipif(not fixtures.poseval_available(),
                       reason=f"the reference poseval is not at {fixtures.POSEVAL_ROOT}"),
]


def shown_again(document, first):
    """A PoseTrack 2018 annotation file of one frame, numbered 0: its frame SHOWINGS times,
    numbered from `first`."""
    (image,) = document["images"]
    folder, name = os.path.split(image["file_name"])
    stem, extension = os.path.splitext(name)
    images, annotations = [], []
    for number in range(first, first + SHOWINGS):
        frame_id = image["frame_id"] + number
        images.append(image | {"file_name": f"{folder}/{number:0{len(stem)}d}{extension}",
                               "id": frame_id, "frame_id": frame_id, "nframes": SHOWINGS})
        annotations += [annotation | {"image_id": frame_id, "id": f"{frame_id}-{index}"}
                        for index, annotation in enumerate(document["annotations"])]
    return document | {"images": images, "annotations": annotations}


def build_split(root, sample_frames, first):
    """root/images/val/ and root/annotations/val/, frames numbered from `first`; the images are
    links to the sample's frames and to the shared sequence's."""
    images, annotations = root / "images" / "val", root / "annotations" / "val"
    annotations.mkdir(parents=True)
    (labelled_frame,) = (POSETRACK / "images" / "val" / LABELLED).iterdir()
    for sequence, sources in ((LABELLED, [labelled_frame] * SHOWINGS),
                              (WALKERS, sorted(sample_frames.iterdir()))):
        (images / sequence).mkdir(parents=True)
        for number, source in enumerate(sources, first):
            (images / sequence / f"{number:06d}{source.suffix}").symlink_to(source)
    labelled = json.loads((POSETRACK / "annotations" / "val" / f"{LABELLED}.json").read_text())
    (annotations / f"{LABELLED}.json").write_text(json.dumps(shown_again(labelled, first)))
    result = CliRunner().invoke(staf_track, [
        str(images / WALKERS), "-o", str(annotations / f"{WALKERS}.json"), "--format",
        "posetrack18", "--height", "256", "--provider", "cpu", "--quiet"])
    assert result.exit_code == 0, result.output
    return images, annotations


def staf_batch(*args):
    return subprocess.run([sys.executable, "-m", "staf_cli.batch", *map(str, args), "--quiet"],
                          capture_output=True, text=True, timeout=600, cwd=REPO)


def total(output, label):
    row = next(line for line in output.splitlines() if line.startswith(label + " "))
    return float(row.rstrip("\\").split("&")[-1])


def poseval_alone(annotations, predictions, sequence, folder):
    """poseval's figures for one sequence of the split, scored alone."""
    for part, source in (("gt", annotations), ("pred", predictions)):
        (folder / part).mkdir(parents=True)
        (folder / part / f"{sequence}.json").write_text((source / f"{sequence}.json").read_text())
    return fixtures.run_poseval(folder / "gt", folder / "pred", folder / "poseval")


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    """{first frame's number: (images, annotations, predictions, staf-eval's run, its report)}
    for the split numbered from 0 and from 1, each tracked by one staf-batch command."""
    pytest.importorskip("ray")
    root = tmp_path_factory.mktemp("split")
    sample_frames = write_frames(root / "sample", WALKER_FRAMES)
    found = {}
    for first in (0, 1):
        images, annotations = build_split(root / f"from{first}", sample_frames, first)
        predictions = root / f"from{first}" / "pred"
        batch = staf_batch(images, "-o", predictions, "--format", "posetrack18", "--provider",
                           "cpu", "--workers", 2, "--cpus-per-task", 1)
        assert batch.returncode == 0, batch.stderr
        scored = CliRunner().invoke(staf_eval, ["--gt", str(annotations), "--pred", str(predictions)])
        assert scored.exit_code == 0, scored.output
        found[first] = images, annotations, predictions, scored, evaluate(annotations, predictions)
    return found


@pytest.mark.parametrize("first", [0, 1])
def test_staf_batch_writes_a_prediction_per_sequence_with_the_frames_own_names(splits, first):
    images, _, predictions, _, _ = splits[first]
    assert sorted(os.listdir(predictions)) == [f"{WALKERS}.json", f"{LABELLED}.json", "summary.json"]
    for sequence in (LABELLED, WALKERS):
        document = json.loads((predictions / f"{sequence}.json").read_text())
        names = sorted(os.listdir(images / sequence))
        assert names[0] == f"{first:06d}.jpg"
        assert [image["file_name"] for image in document["images"]] == \
            [f"images/val/{sequence}/{name}" for name in names]
        # poseval's ids: the number in each frame's name, as in the annotation files
        assert [image["frame_id"] % 10**4 for image in document["images"]] == \
            [int(name.split(".")[0]) for name in names]


@pytest.mark.parametrize("first", [0, 1])
def test_staf_eval_scores_the_split_as_poseval_does(splits, first, tmp_path):
    _, annotations, predictions, scored, report = splits[first]
    assert scored.stderr.splitlines()[0] == (
        f"note: {predictions}: 1 file(s) named as no ground-truth sequence left out, as poseval "
        "leaves them: summary.json")
    assert not [line for line in scored.stderr.splitlines() if "paired by position" in line]
    reference = fixtures.run_poseval(annotations, predictions, tmp_path / "poseval")
    assert_same_figures(fixtures.staf_figures(report), reference, f"split from {first}")
    assert total(scored.stdout, "AP") == pytest.approx(report["ap"]["groups"]["Total"], abs=0.05)
    assert total(scored.stdout, "MOTA") == pytest.approx(report["mota"]["groups"]["Total"], abs=0.05)
    assert total(scored.stdout, "AP") > 20  # frames paired with the wrong truth score about 0
    # A row per sequence, each as poseval scores that sequence alone, then the split's.
    for sequence in (LABELLED, WALKERS):
        alone = poseval_alone(annotations, predictions, sequence, tmp_path / sequence)
        figures = report["per_sequence"][sequence]
        for metric in ("ap", "mota"):
            got, expected = figures[metric]["groups"]["Total"], alone["joints"][metric][-1]
            assert np.isnan(got) == np.isnan(expected) and (np.isnan(got) or
                                                            abs(got - expected) <= 0.05), \
                (sequence, metric, got, expected)
        row = next(line for line in scored.stdout.splitlines() if line.startswith(sequence))
        assert row.split("&")[1].strip() == str(figures["labelled_frames"])
    *sequence_rows, total_row = [line.split("&")[0].strip()
                                 for line in scored.stdout.splitlines()[-3:]]
    assert sorted(sequence_rows) == [WALKERS, LABELLED] and total_row == "Total"


def test_numbering_from_0_or_from_1_gives_the_same_figures(splits):
    from_0, from_1 = splits[0][-1], splits[1][-1]
    for part in ("ap", "mota", "motp", "precision", "recall", "per_sequence"):
        # as JSON, where the figures without a value (NaN) are null, and so equal
        assert report_as_json(from_1[part]) == report_as_json(from_0[part]), part


def test_a_sequence_without_prediction_is_named_in_one_line(splits, tmp_path):
    _, annotations, predictions, _, _ = splits[1]
    partial = tmp_path / "pred"
    partial.mkdir()
    (partial / f"{WALKERS}.json").write_text((predictions / f"{WALKERS}.json").read_text())
    scored = CliRunner().invoke(staf_eval, ["--gt", str(annotations), "--pred", str(partial)])
    assert scored.exit_code == 2
    assert scored.stderr.strip().splitlines() == [
        f"Error: no prediction file for ground-truth sequence(s): {LABELLED} (poseval scores no "
        "split with a prediction missing, and neither does staf-eval)"]
