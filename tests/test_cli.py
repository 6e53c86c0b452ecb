"""staf-track end to end: real footage in, tracks out; bad input gets one line and an exit code."""

import json
import os
import re
import subprocess
import sys

import cv2
import numpy as np
import onnx
import pytest
from click.testing import CliRunner
from onnx import TensorProto, helper

from staf_cli.track import main as staf_track
from conftest import SAMPLE, SHARED_DATA, run


@pytest.fixture(scope="module")
def sample_tracks(tmp_path_factory):
    out = tmp_path_factory.mktemp("tracks") / "tracks.json"
    result, lines = run(SAMPLE, "-o", out, "--max-frames", 12)
    assert result.exit_code == 0, result.output
    return json.loads(out.read_text()), lines


def test_tracks_the_sample(sample_tracks):
    tracks, lines = sample_tracks
    assert tracks["video"]["width"] == 768 and tracks["video"]["height"] == 576
    assert tracks["model"]["type"] == "I" and tracks["model"]["topology"] == "B"
    assert len(tracks["keypoints"]) == 18
    assert [f["index"] for f in tracks["frames"]] == list(range(12))
    counts = [len(f["people"]) for f in tracks["frames"]]
    assert min(counts) >= 1 and max(counts) >= 2  # three walkers are big enough at height 368
    ids_per_frame = [{p["id"] for p in f["people"]} for f in tracks["frames"]]
    assert set.intersection(*ids_per_frame)  # someone keeps one id through all 12 frames
    for frame in tracks["frames"]:
        ids = [p["id"] for p in frame["people"]]
        assert len(ids) == len(set(ids))
        for person in frame["people"]:
            points = np.array(person["keypoints"])
            found = points[points[:, 2] > 0]
            assert len(found) >= 3
            assert (found[:, 0] >= -1).all() and (found[:, 0] <= 769).all()
            assert (found[:, 1] >= -1).all() and (found[:, 1] <= 577).all()
    assert "12 frames" in lines[-1] and "tracks" in lines[-1]


def test_missing_video(tmp_path):
    result, lines = run(tmp_path / "nope.mp4", "-o", tmp_path / "t.json")
    assert result.exit_code != 0
    assert len(lines) == 1 and "no such file" in lines[0].lower()
    assert not (tmp_path / "t.json").exists()


def test_not_a_video(tmp_path):
    fake = tmp_path / "notes.mp4"
    fake.write_text("not a video")
    result, lines = run(fake, "-o", tmp_path / "t.json")
    assert result.exit_code != 0 and len(lines) == 1 and "video" in lines[0]
    assert not (tmp_path / "t.json").exists()


def test_zero_frames(tmp_path):
    empty = tmp_path / "empty.avi"
    cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48)).release()
    result, lines = run(empty, "-o", tmp_path / "t.json")
    assert result.exit_code != 0 and len(lines) == 1
    assert not (tmp_path / "t.json").exists()


def test_unwritable_output(tmp_path):
    result, lines = run(SAMPLE, "-o", tmp_path / "missing-dir" / "t.json")
    assert result.exit_code != 0 and len(lines) == 1


def test_model_that_is_not_a_staf_step_graph(tmp_path):
    graph = helper.make_graph(
        [helper.make_node("Identity", ["image"], ["heatmaps"])], "plain",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3])],
        [helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, [1, 3])])
    plain = tmp_path / "plain.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)]), plain)
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"\x00" * 100)
    for model in (plain, garbage):
        result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--model", model)
        assert result.exit_code != 0 and len(lines) == 1, result.output
        assert str(model) in lines[0]
    assert not (tmp_path / "t.json").exists()


def test_corrupt_frame_mid_stream_is_skipped_with_a_warning(tmp_path):
    video = tmp_path / "walkers.avi"
    capture = cv2.VideoCapture(str(SAMPLE))
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (384, 288))
    for _ in range(6):
        ok, frame = capture.read()
        writer.write(cv2.resize(frame, (384, 288)))
    writer.release()
    data = bytearray(video.read_bytes())
    jpeg_starts = [i for i in range(len(data) - 2) if data[i:i + 3] == b"\xff\xd8\xff"]
    data[jpeg_starts[3]:jpeg_starts[4]] = bytes(jpeg_starts[4] - jpeg_starts[3])
    video.write_bytes(bytes(data))
    out = tmp_path / "t.json"
    result, lines = run(video, "-o", out, "--height", 184)
    assert result.exit_code == 0, result.output
    assert any(line.startswith("warning:") and "3" in line for line in lines)
    indices = [f["index"] for f in json.loads(out.read_text())["frames"]]
    assert indices[:4] == [0, 1, 2, 4]  # OpenCV may also lose the last frame after a bad one


@pytest.mark.parametrize("output_format", ["posetrack18", "openpose"])
def test_other_formats(tmp_path, output_format):
    out = tmp_path / ("frames" if output_format == "openpose" else "t.json")
    result, _ = run(SAMPLE, "-o", out, "--max-frames", 3,
                    "--format", output_format)
    assert result.exit_code == 0, result.output
    if output_format == "openpose":
        files = sorted(out.iterdir())
        assert len(files) == 3
        people = json.loads(files[0].read_text())["people"]
        assert people and all(len(p["pose_keypoints_2d"]) == 18 * 3 for p in people)
    else:
        document = json.loads(out.read_text())
        assert len(document["images"]) == 3 and document["annotations"]


def test_render_writes_an_overlay_video(tmp_path):
    result, _ = run(SAMPLE, "-o", tmp_path / "t.json", "--max-frames", 4, "--height", 184,
                    "--render", tmp_path / "overlay.mp4")
    assert result.exit_code == 0, result.output
    capture = cv2.VideoCapture(str(tmp_path / "overlay.mp4"))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 4


def test_staf_eval_reads_what_staf_track_writes(tmp_path):
    from staf_cli.evaluate import main as staf_eval

    out = tmp_path / "vtest-walkers.json"
    result, _ = run(SAMPLE, "-o", out, "--max-frames", 3, "--format", "posetrack18")
    assert result.exit_code == 0, result.output
    evaluation = CliRunner().invoke(staf_eval, ["--gt", str(out), "--pred", str(out)])
    assert evaluation.exit_code == 0, evaluation.output
    assert "Total" in evaluation.output and "derived" in evaluation.output.lower()
    total_ap = [line for line in evaluation.output.splitlines() if "AP" in line]
    assert total_ap and "100.0" in total_ap[-1]


def test_the_first_run_times_compiling_the_kernels_apart_from_the_fps(tmp_path):
    """A first run (no Numba cache) compiles the decoder's kernels for seconds: its summary
    says so, and its fps leaves it out, so that it is about the second run's."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    summaries = []
    for _ in range(2):
        tracked = subprocess.run(
            [sys.executable, "-m", "staf_cli.track", str(SAMPLE), "-o", str(tmp_path / "t.json"),
             "--provider", "cpu", "--max-frames", "4", "--quiet"],
            env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert tracked.returncode == 0, tracked.stderr
        summaries.append(tracked.stderr.strip().splitlines()[-1])
    first, second = summaries
    assert re.search(r"; Numba compiled the decoder's kernels first, in \d+\.\d s \(cached for "
                     r"the next runs\)", first), first
    assert "Numba compiled" not in second
    fps = [float(re.search(r"([\d.]+) fps \(model loading and Numba compiling left out\) on "
                           r"cpu fp32", summary)[1]) for summary in summaries]
    assert fps[0] > fps[1] / 2.5, summaries  # with the compiling in, a fifth or less
