"""Frame sequences are videos: a folder of images, a printf pattern or a glob is tracked as one
video, ids carried from frame to frame; --stills makes them photos of their own."""

import json
import shutil

import cv2
import numpy as np
import pytest

from conftest import SAMPLE, SHARED_DATA, run, write_frames
from staf_deploy.video import (
    ImageSource, VideoError, natural_order, open_source, sequence_images, source_name)

POSETRACK = SHARED_DATA / "labelled" / "posetrack18"
FRAMES = 30


def write_image(path, shape=(48, 64)):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((*shape, 3), 100, np.uint8))
    return path


def names_of(paths):
    return [path.rsplit("/", 1)[-1] for path in paths]


def test_a_folder_is_in_natural_order_and_only_its_images(tmp_path):
    for name in ("frame10.jpg", "frame2.jpg", "frame1.png"):
        write_image(tmp_path / name)
    (tmp_path / "notes.txt").write_text("not a frame")
    (tmp_path / "more.jpg").mkdir()
    assert names_of(sequence_images(str(tmp_path))) == ["frame1.png", "frame2.jpg", "frame10.jpg"]


def test_a_pattern_takes_the_numbers_printf_writes(tmp_path):
    folder = tmp_path / "seq"
    for name in ("007.png", "7.png", "0007.png", "010.png", "x010.png", "008.jpg"):
        write_image(folder / name)
    assert names_of(sequence_images(str(folder / "%03d.png"))) == ["007.png", "010.png"]
    assert names_of(sequence_images(str(folder / "%d.png"))) == ["7.png"]
    assert names_of(sequence_images(str(folder / "*.png"))) == \
        ["0007.png", "007.png", "7.png", "010.png", "x010.png"]
    with pytest.raises(VideoError, match="matches no image file"):
        sequence_images(str(folder / "%05d.png"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(VideoError, match="a folder without images"):
        sequence_images(str(tmp_path / "empty"))


def test_files_and_urls_are_no_sequence(tmp_path):
    literal = write_image(tmp_path / "shot[1].png")  # a name with glob characters, on disk
    assert sequence_images(str(literal)) is None
    assert open_source(literal).stills  # one image is a photo
    assert sequence_images("http://host/%05d.jpg") is None
    assert sequence_images(str(SAMPLE)) is None


def test_source_names():
    assert source_name("/data/walk.mp4") == "walk"
    assert source_name(str(SAMPLE.parent) + "/") == SAMPLE.parent.name
    assert source_name("/data/000342_mpii_test/%06d.jpg") == "000342_mpii_test"
    assert source_name("/data/000342_mpii_test/*.jpg") == "000342_mpii_test"
    assert source_name("rtsp://camera/live/") == "live"


def test_a_sequence_is_timed_at_its_fps_and_stills_are_not(tmp_path):
    for number in range(3):
        write_image(tmp_path / f"{number}.png")
    sequence = open_source(tmp_path, fps=10.0)
    assert not sequence.stills and sequence.info()["fps"] == 10.0
    assert [time for _, time, _ in sequence.frames()] == [0.0, 0.1, 0.2]
    assert open_source(tmp_path).fps == 25.0
    stills = open_source(tmp_path, stills=True)
    assert stills.stills and [time for _, time, _ in stills.frames()] == [0.0] * 3


@pytest.mark.parametrize("damage, message", [
    (lambda path: path.write_bytes(b"\x89PNG truncated"), "frame 1 of .* cannot be read"),
    (lambda path: write_image(path, shape=(40, 64)), "frame 1 of .* is 64x40, not 64x48"),
])
def test_a_bad_frame_of_a_sequence_is_an_error(tmp_path, damage, message):
    for number in range(3):
        write_image(tmp_path / f"{number}.png")
    damage(tmp_path / "1.png")
    frames = ImageSource(str(tmp_path), sequence_images(str(tmp_path))).frames()
    assert next(frames)[0] == 0
    with pytest.raises(VideoError, match=message):
        next(frames)


@pytest.fixture(scope="module")
def sample_frames(tmp_path_factory):
    """The sample's first FRAMES frames as lossless PNGs frame0.png ... frame29.png (natural
    order is not name order), and the sample tracked over them."""
    folder = write_frames(tmp_path_factory.mktemp("walkers"), FRAMES, "frame{}.png")
    video = folder.parent / "video.json"
    result, _ = run(SAMPLE, "-o", video, "--provider", "cpu", "--max-frames", FRAMES)
    assert result.exit_code == 0, result.output
    return folder, json.loads(video.read_text())


def tracked(source, out, *options):
    result, lines = run(source, "-o", out, "--provider", "cpu", *options)
    assert result.exit_code == 0, result.output
    return json.loads(out.read_text()), lines


def test_a_folder_of_frames_is_tracked_as_the_video(sample_frames, tmp_path):
    folder, video = sample_frames
    tracks, lines = tracked(folder, tmp_path / "tracks.json", "--fps", 10)
    assert tracks["video"] | {"path": None} == video["video"] | {"path": None, "frame_count": FRAMES}
    # The same frames at the same times: the video's tracks, ids carried over as in it; each
    # frame named as its file is.
    assert [frame.pop("file_name") for frame in tracks["frames"]] == \
        [f"frame{number}.png" for number in range(FRAMES)]
    assert tracks["frames"] == video["frames"]
    ids = [person["id"] for frame in tracks["frames"] for person in frame["people"]]
    assert len(set(ids)) <= 4 and max(map(ids.count, ids)) >= FRAMES - 5
    assert f"{FRAMES} frames" in lines[-1] and f"{len(set(ids))} tracks" in lines[-1]


@pytest.mark.parametrize("pattern", ["frame%d.png", "frame*.png"])
def test_a_pattern_or_a_glob_is_tracked_as_the_video(sample_frames, tmp_path, pattern):
    folder, video = sample_frames
    tracks, _ = tracked(f"{folder}/{pattern}", tmp_path / "tracks.json", "--max-frames", 8,
                        "--fps", 10)
    assert tracks["video"]["frame_count"] == FRAMES
    assert [frame | {"file_name": None} for frame in tracks["frames"]] == \
        [frame | {"file_name": None} for frame in video["frames"][:8]]


def test_stills_are_photos_of_their_own(sample_frames, tmp_path):
    folder, _ = sample_frames
    _, lines = tracked(folder, tmp_path / "stills.json", "--stills", "--max-frames", 3)
    assert lines[-1].startswith("3 images")


def test_a_corrupt_frame_in_a_sequence_is_one_line_and_no_output(sample_frames, tmp_path):
    folder = tmp_path / "frames"
    shutil.copytree(sample_frames[0], folder)
    (folder / "frame2.png").write_bytes(b"\x89PNG truncated")
    out = tmp_path / "tracks.json"
    result, lines = run(folder, "-o", out, "--provider", "cpu", "--max-frames", 4)
    assert result.exit_code == 1
    assert lines == [f"Error: {folder / 'frame2.png'}: frame 2 of {folder} cannot be read as "
                     "an image"]
    assert not out.exists()


@pytest.mark.parametrize("output_format, names_of_frames", [
    ("json", lambda document: [frame["file_name"] for frame in document["frames"]]),
    ("jsonl", lambda lines: [frame["file_name"] for frame in lines[1:]]),
    ("posetrack18", lambda document: [image["file_name"] for image in document["images"]]),
    ("coco", lambda results: sorted({result["file_name"] for result in results},
                                    key=natural_order)),
])
def test_every_format_names_the_frames_as_their_files_also_from_start(
        sample_frames, tmp_path, output_format, names_of_frames):
    folder, _ = sample_frames
    out = tmp_path / f"tracks.{output_format}"
    result, _ = run(folder, "-o", out, "--provider", "cpu", "--start", 7, "--max-frames", 3,
                    "--format", output_format)
    assert result.exit_code == 0, result.output
    text = out.read_text()
    document = [json.loads(line) for line in text.splitlines()] if output_format == "jsonl" \
        else json.loads(text)
    names = [f"frame{number}.png" for number in (7, 8, 9)]
    if output_format == "posetrack18":
        names = [f"images/000000_mpii_{folder.name}/{name}" for name in names]
        # not numbers: poseval's ids count the frames of the folder
        assert [image["frame_id"] % 10**4 for image in document["images"]] == [7, 8, 9]
    assert names_of_frames(document) == names


@pytest.mark.parametrize("arguments, message", [
    ([SAMPLE, "--stills"], "--stills takes images"),
    ([SHARED_DATA / "messi5.jpg", "--fps", 10], "--fps applies to a video or a frame sequence"),
    (["0", "--fps", 10], "--stills and --fps apply to files only"),
])
def test_misused_stills_and_fps(tmp_path, arguments, message):
    result, lines = run(*arguments, "-o", tmp_path / "out.json")
    assert result.exit_code == 2 and message in lines[-1]
    assert not (tmp_path / "out.json").exists()


@pytest.mark.skipif(not POSETRACK.is_dir(), reason=f"{POSETRACK} not present")
def test_the_readme_posetrack_pair(tmp_path):
    """A PoseTrack sequence folder tracked, then scored against its ground truth."""
    from click.testing import CliRunner

    from staf_cli.evaluate import main as staf_eval

    sequence = "012834_mpii_test"
    pred = tmp_path / f"{sequence}.json"
    tracked(POSETRACK / "images" / "val" / sequence, pred, "--format", "posetrack18")
    assert json.loads(pred.read_text())["images"][0]["file_name"] == \
        f"images/val/{sequence}/000000.jpg"  # as the annotation file names it
    scored = CliRunner().invoke(staf_eval, ["--gt", str(POSETRACK / "annotations" / "val" /
                                                        f"{sequence}.json"), "--pred", str(pred)])
    assert scored.exit_code == 0, scored.output
    total_ap = float([line for line in scored.output.splitlines()
                      if line.startswith("AP ")][0].split("&")[-1].strip(" \\"))
    assert total_ap > 30  # 46.6 when this was written; frames mismatched with the truth score 0
