"""staf-batch: inputs and output names, and a real run on a local Ray with 2 CPUs."""

import json
import os
import subprocess
import sys

import cv2
import pytest

from conftest import REPO, SAMPLE, write_frames
from staf_deploy.batch import BatchInputError, collect_inputs, output_names


def make_clips(folder, count=3, frames=3):
    """Short clips cut from the sample, at half size, as MJPG .avi files."""
    capture = cv2.VideoCapture(str(SAMPLE))
    images = [cv2.resize(capture.read()[1], (384, 288)) for _ in range(count * frames)]
    capture.release()
    paths = []
    for number in range(count):
        path = folder / f"clip{number}.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (384, 288))
        for image in images[number * frames:(number + 1) * frames]:
            writer.write(image)
        writer.release()
        paths.append(path)
    return paths


def test_inputs_from_folders_globs_and_lists(tmp_path):
    (tmp_path / "a" / "deep").mkdir(parents=True)
    for name in ("a/one.mp4", "a/deep/two.MOV", "a/notes.txt", "b.avi", "c.avi"):
        (tmp_path / name).write_bytes(b"x")
    listing = tmp_path / "list.txt"
    listing.write_text("# clips\nb.avi\n\nhttps://example.org/clips/d.mp4\n")
    found = collect_inputs([tmp_path / "a", str(tmp_path / "*.avi"), listing, tmp_path / "b.avi"])
    assert found == [str(tmp_path / "a" / "deep" / "two.MOV"), str(tmp_path / "a" / "one.mp4"),
                     str(tmp_path / "b.avi"), str(tmp_path / "c.avi"),
                     "https://example.org/clips/d.mp4"]
    with pytest.raises(BatchInputError, match="matches no file"):
        collect_inputs([str(tmp_path / "*.mkv")])
    with pytest.raises(BatchInputError, match="no video files"):
        collect_inputs([_empty_folder(tmp_path)])


def test_folders_of_frames_are_videos(tmp_path):
    for name in ("in/clip.mp4", "in/seq_a/000000.jpg", "in/seq_a/000001.jpg",
                 "in/deep/seq_b/frame1.png", "frames/0.jpg", "frames/1.jpg"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / "in" / "seq_c").mkdir()  # a sequence whose frames are missing
    (tmp_path / "in" / "deep" / "notes").mkdir()
    (tmp_path / "in" / "deep" / "notes" / "read.me").write_bytes(b"x")
    frames_glob, pattern = str(tmp_path / "frames" / "*.jpg"), str(tmp_path / "frames" / "%d.jpg")
    found = collect_inputs([tmp_path / "in", tmp_path / "frames", frames_glob, pattern,
                            str(tmp_path / "in" / "seq_a*")])
    assert found == [str(tmp_path / "in" / "clip.mp4"), str(tmp_path / "in" / "deep" / "seq_b"),
                     str(tmp_path / "in" / "seq_a"),
                     str(tmp_path / "in" / "seq_c"), str(tmp_path / "frames"), frames_glob,
                     pattern]
    names = output_names([str(tmp_path / "in" / "seq_a"), pattern], "posetrack18")
    assert names == {str(tmp_path / "in" / "seq_a"): "seq_a.json",
                     pattern: "frames.json"}


def test_a_folder_of_frames_is_tracked_as_one_video(tmp_path):
    from staf_deploy.batch import track_one
    from staf_deploy.pipeline import TrackOptions

    folder = write_frames(tmp_path / "walkers", 4)
    out = tmp_path / "walkers.json"
    record = track_one(str(folder), str(out), "json", TrackOptions(provider="cpu", height=128),
                       fps=5.0)
    assert record["status"] == "done" and record["frames"] == 4, record
    tracks = json.loads(out.read_text())
    assert tracks["video"]["fps"] == 5.0 and [f["time"] for f in tracks["frames"]] == \
        [0.0, 0.2, 0.4, 0.6]
    assert [f["file_name"] for f in tracks["frames"]] == [f"{n:06d}.jpg" for n in range(4)]
    # The fps leaves out the model's loading and the compiling, timed apart.
    assert record["load_seconds"] > 0 and record["compile_seconds"] >= 0
    assert record["fps"] > record["frames"] / (record["seconds"] - record["load_seconds"]
                                               - record["compile_seconds"]) * 0.99


def test_a_sequence_folder_without_images_fails_in_one_line(tmp_path):
    from staf_deploy.batch import track_one
    from staf_deploy.pipeline import TrackOptions

    folder = tmp_path / "000002_mpii_test"
    folder.mkdir()
    record = track_one(str(folder), str(tmp_path / "out.json"), "posetrack18",
                       TrackOptions(provider="cpu", height=128))
    assert record["status"] == "failed" and record["error"] == (
        f"{folder}: a folder without images (.jpg, .jpeg, .png, .bmp, .tif, .tiff, .webp)")
    assert not (tmp_path / "out.json").exists()


def _empty_folder(tmp_path):
    folder = tmp_path / "empty"
    folder.mkdir()
    return folder


def test_output_names_are_unique():
    names = output_names(["/x/walk.mp4", "/y/walk.avi", "/x/run.mp4", "rtsp://cam/live/"], "jsonl")
    assert names["/x/run.mp4"] == "run.jsonl" and names["rtsp://cam/live/"] == "live.jsonl"
    assert names["/x/walk.mp4"] != names["/y/walk.avi"]
    assert all(names[n].startswith("walk-") and names[n].endswith(".jsonl")
               for n in ("/x/walk.mp4", "/y/walk.avi"))
    assert output_names(["/x/walk.mp4"], "openpose") == {"/x/walk.mp4": "walk"}


def staf_batch(*args):
    return subprocess.run([sys.executable, "-m", "staf_cli.batch", *map(str, args), "--quiet"],
                          capture_output=True, text=True, timeout=300, cwd=REPO)


@pytest.mark.slow
def test_three_clips_and_a_corrupt_file_on_a_local_ray(tmp_path):
    pytest.importorskip("ray")
    inputs = tmp_path / "in"
    inputs.mkdir()
    make_clips(inputs)
    (inputs / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(4000))
    out = tmp_path / "out"
    args = (inputs, "-o", out, "--workers", 2, "--cpus-per-task", 1, "--height", 128)

    result = staf_batch(*args)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("3 done, 0 skipped (already done), 1 failed, 9 frames")
    assert [line for line in lines if line.startswith("failed:")] == [
        f"failed: {inputs / 'corrupt.mp4'}: not a video, or in a format that cannot be read"]
    assert sorted(os.listdir(out)) == ["clip0.json", "clip1.json", "clip2.json", "summary.json"]
    for number in range(3):
        tracks = json.loads((out / f"clip{number}.json").read_text())
        assert [frame["index"] for frame in tracks["frames"]] == [0, 1, 2]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"] == {"done": 3, "skipped": 0, "failed": 1, "frames": 9}
    by_name = {os.path.basename(r["input"]): r for r in summary["videos"]}
    assert by_name["corrupt.mp4"]["status"] == "failed" and by_name["corrupt.mp4"]["error"]
    assert all(by_name[f"clip{n}.avi"]["fps"] > 0 for n in range(3))
    written = {name: os.stat(out / name).st_mtime_ns for name in os.listdir(out) if name != "summary.json"}

    # Nothing is left to do, so the re-run starts no Ray: an address where no cluster runs
    # would fail it ("cannot start Ray at ...").
    result = staf_batch(*args, "--address", "127.0.0.1:9")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1].startswith(
        "0 done, 3 skipped (already done), 1 failed (1 in an earlier run")
    assert {name: os.stat(out / name).st_mtime_ns for name in written} == written
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"] == {"done": 0, "skipped": 3, "failed": 1, "frames": 9}


def test_no_input_is_one_line(tmp_path):
    result = staf_batch(str(tmp_path / "*.mp4"), "-o", tmp_path / "out")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [f"Error: {tmp_path / '*.mp4'}: matches no file"]
