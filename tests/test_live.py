"""Live input and JSON Lines: the sample served over HTTP by ffmpeg, tracked as it plays."""

import json
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import REPO, SAMPLE
from staf_deploy.live import is_live

needs_ffmpeg = pytest.mark.skipif(shutil.which("ffmpeg") is None,
                                  reason="ffmpeg not installed (.ci/run installs it)")


def free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Served:
    """ffmpeg playing the sample in real time (-re) to the first client of an HTTP URL."""

    def __init__(self, loops=0):
        self.url = f"http://127.0.0.1:{free_port()}"
        self.process = subprocess.Popen(
            ["ffmpeg", "-hide_banner", "-loglevel", "error", "-re", "-stream_loop", str(loops),
             "-i", str(SAMPLE), "-f", "mpegts", "-listen", "1", self.url],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def kill(self):
        self.process.kill()
        self.process.wait()


@pytest.fixture
def served():
    server = Served(loops=3)  # 24 s of video: longer than any test below runs
    yield server
    server.kill()


class Tracking:
    """staf-track in a subprocess, its stdout lines collected with their arrival times."""

    def __init__(self, *args):
        self.started = time.monotonic()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "staf_cli.track", *map(str, args), "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
        self.lines = []  # (seconds since start, raw bytes of the line)
        self._reader = threading.Thread(target=self._collect, daemon=True)
        self._reader.start()

    def _collect(self):
        for line in self.process.stdout:
            self.lines.append((time.monotonic() - self.started, line))

    def wait_for_lines(self, count, timeout):
        deadline = time.monotonic() + timeout
        while len(self.lines) < count and time.monotonic() < deadline and self.process.poll() is None:
            time.sleep(0.05)
        return len(self.lines) >= count

    def finish(self, timeout=60):
        stderr = self.process.stderr.read().decode()
        self.process.wait(timeout)
        self._reader.join(5)
        return self.process.returncode, stderr.strip().splitlines()

    def parsed(self):
        assert all(line.endswith(b"\n") for _, line in self.lines), "a line was cut short"
        return [json.loads(line) for _, line in self.lines]


def check_frame_lines(frames):
    indices = [frame["index"] for frame in frames]
    assert indices == sorted(set(indices))  # increasing; gaps are the dropped frames
    for frame in frames:
        assert frame["wall_time"] > 1e9 and frame["time"] >= 0
        for person in frame["people"]:
            assert len(person["keypoints"]) == 18 and len(person["bbox"]) == 4


def test_what_is_live():
    assert is_live("0") and is_live("rtsp://cam/stream") and is_live("HTTPS://host/x.m3u8")
    assert not is_live("video.mp4") and not is_live("/data/0.mp4") and not is_live("a/http://b")


@pytest.mark.slow
@needs_ffmpeg
def test_served_stream_gives_lines_while_it_runs(served):
    run = Tracking(served.url, "--format", "jsonl", "-o", "-", "--duration", 4)
    assert run.wait_for_lines(2, timeout=30)
    first_frame_at = run.lines[1][0]
    status, stderr = run.finish()
    assert status == 0, stderr
    header, *frames = run.parsed()
    assert header["video"]["live"] is True and header["video"]["path"] == served.url
    assert (header["video"]["width"], header["video"]["height"]) == (768, 576)
    assert len(header["keypoints"]) == 18 and header["skeleton"]
    assert len(frames) >= 3
    check_frame_lines(frames)
    assert first_frame_at < 15, f"first frame line after {first_frame_at:.1f} s"
    # Lines came out while the stream ran, not all at the end.
    assert run.lines[-1][0] - run.lines[1][0] > 1.5
    assert len(stderr) == 1 and "frames tracked" in stderr[0] and "dropped" in stderr[0]


@pytest.mark.slow
@needs_ffmpeg
def test_killed_stream_ends_with_status_1_and_whole_lines(served, tmp_path):
    out = tmp_path / "live.jsonl"
    run = Tracking(served.url, "--format", "jsonl", "-o", out, "--retry-for", 1)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 3):
        time.sleep(0.05)
    served.kill()
    status, stderr = run.finish(timeout=30)
    assert status == 1
    assert len(stderr) == 1 and "stream lost" in stderr[0] and "frames tracked" in stderr[0], stderr
    text = out.read_text()
    assert text.endswith("\n")
    header, *frames = [json.loads(line) for line in text.splitlines()]
    assert header["video"]["live"] and len(frames) >= 2
    check_frame_lines(frames)


@pytest.mark.slow
@needs_ffmpeg
def test_interrupted_run_keeps_whole_lines(served):
    run = Tracking(served.url, "--format", "jsonl", "-o", "-")
    assert run.wait_for_lines(3, timeout=30)
    run.process.send_signal(signal.SIGINT)
    status, stderr = run.finish()
    assert status == 0, stderr
    assert "stopped" in stderr[-1]
    header, *frames = run.parsed()
    check_frame_lines(frames)


def test_unreachable_stream_is_one_line(tmp_path):
    run = Tracking(f"http://127.0.0.1:{free_port()}", "--format", "jsonl", "-o", "-",
                   "--retry-for", 0.5)
    status, stderr = run.finish()
    assert status == 1 and len(stderr) == 1 and "cannot open" in stderr[0], stderr
    assert run.lines == []


def test_jsonl_from_a_file_to_stdout():
    run = Tracking(SAMPLE, "--format", "jsonl", "-o", "-", "--max-frames", 4)
    status, stderr = run.finish()
    assert status == 0, stderr
    header, *frames = run.parsed()
    assert "live" not in header["video"] and header["video"]["frame_count"] == 60
    assert [frame["index"] for frame in frames] == [0, 1, 2, 3]
    assert all("wall_time" not in frame for frame in frames)


def test_jsonl_piped_into_a_reader_that_stops_early():
    track = subprocess.Popen([sys.executable, "-m", "staf_cli.track", str(SAMPLE), "--format",
                              "jsonl", "-o", "-", "--quiet"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    first = track.stdout.readline()
    track.stdout.close()  # as `| head -n 1` does
    stderr = track.stderr.read().decode().strip().splitlines()
    assert track.wait(60) == 0
    assert json.loads(first)["video"]["width"] == 768
    assert stderr == ["stopped: the output was closed by its reader"]


@pytest.mark.parametrize("args, message", [
    ([SAMPLE, "-o", "-"], "needs --format jsonl"),
    ([SAMPLE, "-o", "x.jsonl", "--format", "jsonl", "--duration", 3], "live sources only"),
    (["rtsp://127.0.0.1:9/x", "-o", "x.jsonl", "--format", "jsonl", "--start", 3], "--start"),
])
def test_option_mistakes(args, message):
    run = Tracking(*args)
    status, stderr = run.finish()
    assert status == 2 and message in stderr[-1], stderr
