"""staf-track on images (--stills) and --format coco, scored by staf-eval --coco against human
labels."""

import json
import shutil

import pytest
from click.testing import CliRunner

from conftest import SAMPLE, SHARED_DATA
from staf_cli.evaluate import main as staf_eval
from staf_cli.track import main as staf_track

COCO_LABELS = SHARED_DATA / "labelled" / "coco"


def _track(*arguments):
    return CliRunner().invoke(staf_track, [*map(str, arguments), "--provider", "cpu", "--quiet"])


@pytest.fixture(scope="module")
def coco_images(tmp_path_factory):
    if not COCO_LABELS.is_dir():
        pytest.skip(f"{COCO_LABELS} not present")
    folder = tmp_path_factory.mktemp("images")
    for image in COCO_LABELS.glob("*.jpg"):
        shutil.copy(image, folder)
    return folder


def test_a_folder_of_images_scored_against_its_human_labels(coco_images, tmp_path):
    results = tmp_path / "results.json"
    tracked = _track(coco_images, "--stills", "-o", results, "--format", "coco")
    assert tracked.exit_code == 0, tracked.output
    assert "4 images" in tracked.output
    written = json.loads(results.read_text())
    assert {r["file_name"] for r in written} <= {p.name for p in coco_images.iterdir()}
    # COCO's file names are their ids: 000000000785.jpg is image 785.
    assert all(r["image_id"] == int(r["file_name"].split(".")[0]) for r in written)
    assert all(len(r["keypoints"]) == 51 and r["category_id"] == 1 for r in written)
    report = tmp_path / "report.json"
    scored = CliRunner().invoke(staf_eval, ["--coco", str(COCO_LABELS / "test_coco.json"),
                                            "--pred", str(results), "--json", str(report)])
    assert scored.exit_code == 0, scored.output
    figures = json.loads(report.read_text())["figures"]
    # Model I-B finds and places most of these 12 people: AP 60 when this was written; a
    # mapping or coordinate mistake scores near 0.
    assert figures["AP50"] > 80 and figures["AP"] > 45
    assert f"AP{figures['AP']:14.1f}" in scored.output


def test_each_image_is_a_first_frame(coco_images, tmp_path):
    """An image's poses do not depend on the image tracked before it."""
    alone, together = tmp_path / "alone.json", tmp_path / "together.json"
    image = sorted(coco_images.iterdir())[-1]
    assert _track(image, "-o", alone, "--format", "coco").exit_code == 0
    assert _track(coco_images, "--stills", "-o", together, "--format", "coco").exit_code == 0
    of_image = [r for r in json.loads(together.read_text()) if r["file_name"] == image.name]
    assert of_image == json.loads(alone.read_text())


def test_a_video_writes_every_decoded_person_per_frame(tmp_path):
    from staf_deploy.pipeline import Tracker, TrackOptions
    from staf_deploy.video import open_video

    coco = tmp_path / "coco.json"
    assert _track(SAMPLE, "-o", coco, "--format", "coco", "--max-frames", "4").exit_code == 0
    written = json.loads(coco.read_text())
    assert "file_name" not in written[0]
    tracker = Tracker(TrackOptions(provider="cpu"))
    decoded = {result.index: result.detections.scores.tolist()
               for result in tracker.track(open_video(SAMPLE).frames(max_frames=4))}
    assert len(decoded) == 4 and sum(map(len, decoded.values())) > 4
    for index, scores in decoded.items():
        assert [r["score"] for r in written if r["image_id"] == index] == \
            pytest.approx(scores, abs=1e-4)  # written to 4 decimals


def test_bad_image_input_is_one_line(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    result = _track(empty, "-o", tmp_path / "out.json")
    assert result.exit_code == 1 and "a folder without images" in result.output
    broken = tmp_path / "broken.jpg"
    broken.write_text("not an image")
    result = _track(broken, "-o", tmp_path / "out.json")
    assert result.exit_code == 1 and "not an image" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "out.json").exists()


def test_a_corrupt_image_among_good_ones_is_skipped_with_a_warning(coco_images, tmp_path):
    folder = tmp_path / "images"
    shutil.copytree(coco_images, folder)
    (folder / "000000100000.jpg").write_bytes(b"\xff\xd8 truncated")  # the third of five
    result = _track(folder, "--stills", "-o", tmp_path / "out.json", "--format", "coco")
    assert result.exit_code == 0, result.output
    assert "000000100000.jpg: cannot be read as an image; skipped" in result.output
    assert "4 images" in result.output


def test_render_needs_a_video(coco_images, tmp_path):
    result = _track(coco_images, "--stills", "-o", tmp_path / "out.json", "--render",
                    tmp_path / "o.mp4")
    assert result.exit_code == 2 and "needs a video" in result.output


def test_staf_eval_coco_errors_are_one_line(coco_images, tmp_path):
    gt = str(COCO_LABELS / "test_coco.json")
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps([{"file_name": "nowhere.jpg", "score": 1.0,
                                    "keypoints": [0.0] * 51}]))
    result = CliRunner().invoke(staf_eval, ["--coco", gt, "--pred", str(unknown)])
    assert result.exit_code == 2 and "names image nowhere.jpg" in result.output
    not_results = tmp_path / "tracks.json"
    not_results.write_text("{}")
    result = CliRunner().invoke(staf_eval, ["--coco", gt, "--pred", str(not_results)])
    assert result.exit_code == 2 and "not COCO keypoint results" in result.output
    result = CliRunner().invoke(staf_eval, ["--coco", gt, "--gt", gt, "--pred", str(unknown)])
    assert result.exit_code == 2 and "give one of --gt" in result.output
