"""Nothing lost, nothing clobbered: outputs that would destroy an input, special files, full
disks, signals, malformed model cards, models that break their card, unbounded inputs.

A full disk is a real 64 KiB tmpfs where this runs as root and mounting is allowed, and an
injected ENOSPC from the writers' file writes everywhere.
"""

import errno
import json
import os
import signal
import stat
import subprocess
import sys
import time

import cv2
import numpy as np
import onnx
import pytest
from click.testing import CliRunner

from conftest import REPO, SAMPLE, run
from staf_cli.track import main as staf_track
from staf_deploy import formats, render
from staf_deploy.card import CARD_KEY
from staf_deploy.step import network_input_size
from tiny_step import zero_step_graph

DEFAULT_MODEL = REPO / "models" / "staf-II-B-coco18.onnx"


def assert_one_line_failure(result, lines, *words):
    assert result.exit_code == 1, result.output
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in lines[0], lines[0]


def everything_under(directory):
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*"))


@pytest.fixture
def video(tmp_path):
    copy = tmp_path / "v.mp4"
    copy.write_bytes(SAMPLE.read_bytes())
    return copy


# 1. An output that is an input --------------------------------------------------------------

@pytest.mark.parametrize("option", ["-o", "--render"])
def test_the_input_video_is_never_an_output(tmp_path, video, option):
    before = video.read_bytes()
    extra = ["-o", tmp_path / "t.json"] if option == "--render" else []
    result, lines = run(video, *extra, option, video, "--max-frames", 2)
    assert_one_line_failure(result, lines, "input video")
    assert video.read_bytes() == before
    assert everything_under(tmp_path) == ["v.mp4"]


def test_a_hard_link_to_the_input_is_the_input(tmp_path, video):
    os.link(video, tmp_path / "same.mp4")
    result, lines = run(video, "-o", tmp_path / "same.mp4", "--max-frames", 2)
    assert_one_line_failure(result, lines, "input video")
    assert (tmp_path / "same.mp4").read_bytes() == SAMPLE.read_bytes()


def test_the_model_is_never_an_output(tmp_path):
    model = tmp_path / "m.onnx"
    model.write_bytes(DEFAULT_MODEL.read_bytes())
    result, lines = run(SAMPLE, "--model", model, "-o", model, "--max-frames", 2)
    assert_one_line_failure(result, lines, "the model")
    assert model.read_bytes() == DEFAULT_MODEL.read_bytes()


def test_the_default_model_is_never_an_output(tmp_path, monkeypatch):
    import staf_models

    default = tmp_path / "default.onnx"  # a copy stands in, so a regression cannot harm the real one
    default.write_bytes(DEFAULT_MODEL.read_bytes())
    monkeypatch.setattr(staf_models, "DEFAULT_MODEL", default)
    result, lines = run(SAMPLE, "-o", default, "--max-frames", 2)
    assert_one_line_failure(result, lines, "the model")
    assert default.read_bytes() == DEFAULT_MODEL.read_bytes()


# 2. Two outputs, one file ---------------------------------------------------------------------

def test_tracks_and_render_cannot_be_the_same_file(tmp_path):
    target = tmp_path / "X"
    result, lines = run(SAMPLE, "-o", target, "--render", target, "--max-frames", 2)
    assert_one_line_failure(result, lines, "-o", "--render")
    assert everything_under(tmp_path) == []


# 3. Special files -----------------------------------------------------------------------------

def special_files(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    made = [fifo]
    try:  # a character device as /dev/null is, where this may make one (root)
        os.mknod(tmp_path / "null", stat.S_IFCHR | 0o666, os.makedev(1, 3))
        made.append(tmp_path / "null")
    except (PermissionError, OSError):
        pass
    return made


@pytest.mark.parametrize("option", ["-o", "--render"])
def test_special_files_are_refused_not_replaced(tmp_path, option):
    for special in special_files(tmp_path):
        kind = stat.S_IFMT(special.stat().st_mode)
        extra = ["-o", tmp_path / "t.json"] if option == "--render" else []
        result, lines = run(SAMPLE, *extra, option, special, "--max-frames", 2)
        assert_one_line_failure(result, lines, "not a regular file")
        assert stat.S_IFMT(special.lstat().st_mode) == kind  # still the node it was
    assert not (tmp_path / "t.json").exists()


def test_json_lines_are_written_into_a_fifo_directly(tmp_path):
    import threading

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(open(fifo).read().splitlines()))
    reader.start()
    result, _ = run(SAMPLE, "-o", fifo, "--format", "jsonl", "--max-frames", 1, "--height", 184)
    reader.join(timeout=60)
    assert result.exit_code == 0, result.output
    assert len(lines) == 2 and json.loads(lines[1])["index"] == 0
    assert stat.S_ISFIFO(fifo.lstat().st_mode)


def test_a_symbolic_link_is_followed_and_kept(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("earlier")
    (tmp_path / "link.json").symlink_to(target)
    result, _ = run(SAMPLE, "-o", tmp_path / "link.json", "--max-frames", 2)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "link.json").is_symlink()
    assert len(json.loads(target.read_text())["frames"]) == 2


# 4 and 7. Full disks -------------------------------------------------------------------------

@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs mounted in tmp_path; skipped where mounting is not allowed."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.name != "posix" or os.geteuid() != 0 or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
            capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


def fill(disk):
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError as error:
        assert error.errno == errno.ENOSPC
    finally:
        os.close(fd)


class DiskFullAfter:
    """A text file on a disk with `space["left"]` characters free: writes past it fail (ENOSPC)."""

    def __init__(self, file, space):
        self._file, self._space = file, space

    def write(self, text):
        self._space["left"] -= len(text)
        if self._space["left"] < 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._file.write(text)

    def __getattr__(self, name):
        return getattr(self._file, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._file.close()


def inject_full_disk(monkeypatch, space):
    """Every file the writers open shares `space` characters."""
    real_open, left = open, {"left": space}
    monkeypatch.setattr(formats, "open", lambda *a, **k: DiskFullAfter(real_open(*a, **k), left),
                        raising=False)


@pytest.mark.parametrize("disk", ["tmpfs", "injected"])
@pytest.mark.parametrize("output_format", ["json", "posetrack18", "openpose"])
def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, request, monkeypatch, disk,
                                                    output_format):
    if disk == "tmpfs":
        where = request.getfixturevalue("tiny_disk")
        fill(where)
    else:
        where = tmp_path / "out"
        where.mkdir()
        inject_full_disk(monkeypatch, space=2000)  # the header and a frame or two
    before = everything_under(where)
    result, lines = run(SAMPLE, "-o", where / "tracks", "--format", output_format,
                        "--max-frames", 3)
    assert_one_line_failure(result, lines, "No space left on device")
    assert everything_under(where) == before


def test_a_late_full_disk_leaves_no_render_behind(tmp_path, monkeypatch):
    # The tracks' last write fails after the overlay is complete: neither may stay.
    real_finish = formats.JsonWriter._finish

    def finish_on_a_full_disk(self):
        real_finish(self)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(formats.JsonWriter, "_finish", finish_on_a_full_disk)
    result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--render", tmp_path / "r.mp4",
                        "--max-frames", 2, "--height", 184)
    assert_one_line_failure(result, lines, "No space left on device")
    assert everything_under(tmp_path) == []


class TruncatingVideoWriter:
    """cv2.VideoWriter on a disk that filled up: release() leaves half the file, no index."""

    def __init__(self, path, *args):
        self._path = path
        self._writer = REAL_VIDEO_WRITER(path, *args)

    def isOpened(self):
        return self._writer.isOpened()

    def write(self, frame):
        self._writer.write(frame)

    def release(self):
        self._writer.release()
        with open(self._path, "r+b") as file:
            file.truncate(os.path.getsize(self._path) // 2)


REAL_VIDEO_WRITER = cv2.VideoWriter


@pytest.mark.parametrize("disk", ["tmpfs", "injected"])
def test_a_broken_render_fails_and_leaves_nothing(tmp_path, request, monkeypatch, disk):
    if disk == "tmpfs":
        where = request.getfixturevalue("tiny_disk")  # 2 frames of overlay need more than 64 KiB
    else:
        where = tmp_path / "out"
        where.mkdir()
        monkeypatch.setattr(render.cv2, "VideoWriter", TruncatingVideoWriter)
    tracks = tmp_path / "t.json"
    result, lines = run(SAMPLE, "-o", tracks, "--render", where / "r.mp4", "--max-frames", 2)
    assert_one_line_failure(result, lines, "r.mp4", "unreadable")
    assert everything_under(where) == []
    assert not tracks.exists()


def test_render_check_tells_complete_from_cut_short(tmp_path):
    from staf_deploy.render import _complete_mp4

    path = tmp_path / "r.mp4"
    result, _ = run(SAMPLE, "-o", tmp_path / "t.json", "--render", path, "--max-frames", 2,
                    "--height", 184)
    assert result.exit_code == 0 and _complete_mp4(path)
    data = path.read_bytes()
    for cut in (len(data) - 1, len(data) // 2, 7):
        path.write_bytes(data[:cut])
        assert not _complete_mp4(path), cut


# 5. Signals -----------------------------------------------------------------------------------

def partial_files(directory):
    return [p for p in directory.iterdir() if ".partial" in p.name]


@pytest.mark.parametrize("signum, output_format", [
    (signal.SIGTERM, "openpose"), (getattr(signal, "SIGHUP", signal.SIGTERM), "json"),
    (signal.SIGINT, "posetrack18")])
def test_a_stop_signal_cleans_up_and_keeps_the_old_output(tmp_path, signum, output_format):
    out = tmp_path / ("frames" if output_format == "openpose" else "t.json")
    earlier = tmp_path / "r.mp4"
    earlier.write_bytes(b"an earlier overlay")
    process = subprocess.Popen(
        [sys.executable, "-m", "staf_cli.track", str(SAMPLE), "-o", str(out), "--format",
         output_format, "--render", str(earlier), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 120
        # Wait for both temporary outputs, and for openpose the first frame's file in its folder.
        while not (len(partial_files(tmp_path)) == 2 and
                   (output_format != "openpose" or any(
                       p.is_dir() and any(p.iterdir()) for p in partial_files(tmp_path)))):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(0.3)
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 128 + signum, stderr
    assert stderr.strip().splitlines() == [
        f"Error: stopped by {signal.Signals(signum).name}; no output written"]
    assert everything_under(tmp_path) == ["r.mp4"]
    assert earlier.read_bytes() == b"an earlier overlay"


class SignalsWhenCollected:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)  # the handler runs in here, where Python cannot raise what it raises


def test_a_stop_signal_landing_in_a_finaliser_still_stops_the_run(tmp_path, monkeypatch):
    # The sweep once met a signal landing in a __del__: Python printed the exception and the
    # run went on to write everything and exit 0.
    from staf_deploy.pipeline import Tracker

    real_track = Tracker._track  # what the frame loop runs on each processed frame

    def track(self, frame, index, time_s, starts_shot):
        if index == 1:
            SignalsWhenCollected()
        return real_track(self, frame, index, time_s, starts_shot)

    monkeypatch.setattr(Tracker, "_track", track)
    printed = []  # what Python would print as "Exception ignored in ..."
    monkeypatch.setattr(sys, "unraisablehook", printed.append)
    result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--max-frames", 4, "--height", 184)
    assert result.exit_code == 128 + signal.SIGINT, result.output
    assert lines == ["Error: stopped by SIGINT; no output written"] and printed == []
    assert everything_under(tmp_path) == []


@pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="no SIGHUP here")
def test_an_ignored_sighup_stays_ignored(tmp_path):
    # nohup's promise: a hang-up does not stop the run.
    out = tmp_path / "t.json"
    process = subprocess.Popen(
        [sys.executable, "-m", "staf_cli.track", str(SAMPLE), "-o", str(out), "--max-frames",
         "8", "--quiet"], stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 120
        while not partial_files(tmp_path) and process.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGHUP)
        _, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 0, stderr
    assert len(json.loads(out.read_text())["frames"]) == 8


# 6. A bad --render name -----------------------------------------------------------------------

def test_a_bad_render_name_leaves_no_tracks_temp_file(tmp_path):
    result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--render", tmp_path / "r.txt",
                        "--max-frames", 2)
    assert_one_line_failure(result, lines, "r.txt")
    assert everything_under(tmp_path) == []


# 7 and 10. Model cards, and models that break theirs ------------------------------------------

def shipped_card():
    model = onnx.load(str(DEFAULT_MODEL), load_external_data=False)
    return json.loads(next(p.value for p in model.metadata_props if p.key == CARD_KEY))


def edited_card(edit):
    card = shipped_card()
    edit(card)
    return json.dumps(card)


BAD_CARDS = {
    "not JSON": ("{'format': 'staf-step/1'", "not JSON"),
    "a JSON list": ("[1, 2, 3]", "JSON list"),
    "nested too deep": ("[" * 100_000 + "]" * 100_000, "not JSON"),
    "no stride": (edited_card(lambda c: c.pop("stride")), "stride"),
    "stride a string": (edited_card(lambda c: c.update(stride="8")), "stride"),
    "no state": (edited_card(lambda c: c.pop("state")), "state"),
    "empty state": (edited_card(lambda c: c.update(state=[])), "state"),
    "state without shape": (edited_card(lambda c: c["state"][0].pop("shape")), "shape"),
    "no skeleton": (edited_card(lambda c: c.pop("skeleton")), "skeleton"),
    "limb past the keypoints": (edited_card(lambda c: c["skeleton"]["limbs"].append([1, 99])),
                                "limbs"),
    "TAF channels not 2 per link": (edited_card(lambda c: c["taf_links"].pop()), "TAF"),
    "keyframes every step": (edited_card(lambda c: c.update(keyframe_every=1)),
                             "keyframe_every"),
    "keyframes on Model I": (edited_card(lambda c: c.update(keyframe_every=4, model_type="I")),
                             "Model I"),
    "engine rows not objects": (edited_card(lambda c: c.setdefault("measured", {}).update(
        engines={"rows": [1]})),
                                "measured.engines.rows"),
}


@pytest.mark.parametrize("case", BAD_CARDS)
def test_a_bad_model_card_is_one_line(tmp_path, case):
    text, word = BAD_CARDS[case]
    model = zero_step_graph(tmp_path / "bad.onnx", shipped_card(), text)
    result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--model", model, "--max-frames", 2)
    assert_one_line_failure(result, lines, str(model), word)
    assert everything_under(tmp_path) == ["bad.onnx"]


def test_the_tiny_model_with_its_card_runs(tmp_path):
    model = zero_step_graph(tmp_path / "tiny.onnx", shipped_card())
    result, _ = run(SAMPLE, "-o", tmp_path / "t.json", "--model", model, "--max-frames", 2)
    assert result.exit_code == 0, result.output
    assert [f["people"] for f in json.loads((tmp_path / "t.json").read_text())["frames"]] == [[], []]


@pytest.mark.parametrize("broken, word", [({"heatmap_channels": 5}, "heatmaps"),
                                          ({"state_channels": 7}, "next_state_taf_memory")])
def test_outputs_that_break_the_card_stop_at_the_first_frame(tmp_path, broken, word):
    model = zero_step_graph(tmp_path / "liar.onnx", shipped_card(), **broken)
    result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--model", model, "--max-frames", 3)
    assert_one_line_failure(result, lines, str(model), word, "model card says")
    assert everything_under(tmp_path) == ["liar.onnx"]


def test_onnxruntime_out_of_memory_is_one_line(tmp_path, monkeypatch):
    import onnxruntime
    from onnxruntime.capi.onnxruntime_pybind11_state import RuntimeException

    def out_of_memory(self, binding):
        raise RuntimeException("[ONNXRuntimeError] : 6 : RUNTIME_EXCEPTION : Non-zero status "
                               "code returned while running Conv node. Name:'conv' Status "
                               "Message: Failed to allocate memory for requested buffer of "
                               "size 3700000000\nmore detail")

    monkeypatch.setattr(onnxruntime.InferenceSession, "run_with_iobinding", out_of_memory)
    result, lines = run(SAMPLE, "-o", tmp_path / "t.json", "--max-frames", 2)
    assert_one_line_failure(result, lines, "out of memory", "3,700,000,000 bytes", "368x496")
    assert everything_under(tmp_path) == []


# 8. Bounded cost ------------------------------------------------------------------------------

def test_the_network_input_is_bounded_for_a_thin_strip():
    _, size, padded = network_input_size(40, 2000, 368, 8)
    assert size[0] * size[1] <= 3 * 368 * 368 and size[1] / size[0] == pytest.approx(50, 0.02)
    assert padded[0] % 8 == 0 and padded[1] % 8 == 0
    # Ordinary frames keep the requested height, portrait and cinemascope included.
    for frame in ((576, 768), (1080, 1920), (1920, 1080), (800, 1920)):
        assert network_input_size(*frame, 368, 8)[1][0] == 368


def test_a_thin_strip_video_is_tracked_at_a_bounded_size_with_a_warning(tmp_path):
    strip = tmp_path / "strip.avi"
    writer = cv2.VideoWriter(str(strip), cv2.VideoWriter_fourcc(*"MJPG"), 10, (2000, 40))
    for _ in range(2):
        writer.write(np.full((40, 2000, 3), 128, np.uint8))
    writer.release()
    started = time.perf_counter()
    result, lines = run(strip, "-o", tmp_path / "t.json", "--max-frames", 1)
    assert result.exit_code == 0, result.output
    warnings = [line for line in lines if line.startswith("warning:")]
    assert len(warnings) == 1 and "90x4507" in warnings[0] and "368" in warnings[0]
    assert time.perf_counter() - started < 60  # unbounded, 368 x 18400 took 25 s a frame


def test_multi_scale_cannot_double_the_height_past_its_cap(tmp_path, monkeypatch):
    import staf_cli.track

    monkeypatch.setattr(staf_cli.track, "run", lambda *args: pytest.fail("ran at 4096 high"))
    result = CliRunner().invoke(staf_track, [str(SAMPLE), "-o", str(tmp_path / "t.json"),
                                             "--multi-scale", "--height", "2048"])
    assert result.exit_code == 2 and "1024" in result.output
    assert everything_under(tmp_path) == []


# 11. Small ones -------------------------------------------------------------------------------

def test_a_video_named_with_a_percent_sign_is_a_file_not_a_pattern(tmp_path):
    video = tmp_path / "x_100%.mp4"
    video.write_bytes(SAMPLE.read_bytes())
    out = tmp_path / "p.json"
    result, _ = run(video, "-o", out, "--format", "posetrack18", "--max-frames", 1,
                    "--height", 184)
    assert result.exit_code == 0, result.output
    # The sequence is named after the file (PoseTrack-style), not after its folder.
    assert json.loads(out.read_text())["images"][0]["file_name"] == \
        "images/000000_mpii_x_100%/000000.jpg"


def test_an_output_name_ending_in_a_slash_is_not_a_file(tmp_path):
    result, lines = run(SAMPLE, "-o", f"{tmp_path}/x/", "--max-frames", 2)
    assert_one_line_failure(result, lines, "x/")
    assert everything_under(tmp_path) == []


@pytest.mark.parametrize("output_format", ["json", "openpose"])
def test_a_replaced_output_keeps_its_mode(tmp_path, output_format):
    out = tmp_path / "out"
    if output_format == "openpose":
        out.mkdir(mode=0o700)
        out.chmod(0o700)
    else:
        out.write_text("earlier")
        out.chmod(0o600)
    mode = stat.S_IMODE(out.stat().st_mode)
    result, _ = run(SAMPLE, "-o", out, "--format", output_format, "--max-frames", 1,
                    "--height", 184)
    assert result.exit_code == 0, result.output
    assert stat.S_IMODE(out.stat().st_mode) == mode
    assert out.is_dir() or json.loads(out.read_text())["frames"]


@pytest.mark.slow
def test_staf_export_refuses_a_missing_folder_as_staf_track_does(tmp_path, paf_weights):
    pytest.importorskip("torch")
    from staf_cli.export import main as staf_export

    for command, args in ((staf_export, ["--weights", str(paf_weights)]), (staf_track, [str(SAMPLE)])):
        result = CliRunner().invoke(command, args + ["-o", str(tmp_path / "missing" / "m.onnx")])
        assert result.exit_code == 1, result.output
        assert "not an existing directory" in result.output
    assert everything_under(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize("flag", ["--weights", "--from-model"])
def test_staf_export_never_writes_over_what_it_reads(tmp_path, flag, request):
    pytest.importorskip("torch")
    from staf_cli.export import main as staf_export

    source = request.getfixturevalue("paf_weights") if flag == "--weights" else DEFAULT_MODEL
    read = tmp_path / source.name
    read.write_bytes(source.read_bytes())
    result = CliRunner().invoke(staf_export, [flag, str(read), "-o", str(read)])
    assert result.exit_code == 1 and flag in result.output, result.output
    assert read.read_bytes() == source.read_bytes()


@pytest.mark.slow
def test_staf_export_from_a_file_that_is_not_a_step_graph_is_one_line(tmp_path):
    pytest.importorskip("torch")
    from staf_cli.export import main as staf_export

    model = tmp_path / "notes.onnx"
    model.write_text("not a model")
    result = CliRunner().invoke(staf_export, ["--from-model", str(model), "-o",
                                              str(tmp_path / "out.onnx")])
    assert result.exit_code == 1 and "not a STAF step graph" in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.onnx"]
