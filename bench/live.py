"""Live mode: latency from frame capture to line written, and the dropped-frame rate, at 25 fps.

ffmpeg serves the sample over HTTP in real time (-re), its 10 fps re-timed to 25 and looped, and
staf-track tracks it with `--format jsonl -o -`. Each frame line carries `wall_time`, the
moment staf-track's reader thread had decoded that frame; this script stamps each line as it
arrives on the pipe. Latency = arrival - wall_time: waiting for the tracker, the network step,
decoding the poses and writing the line (not the server's encoding or the network). The
dropped-frame rate is staf-track's own count (frames decoded that the tracker never took).

    python -m bench live [--seconds 30] [--heights 368 192]
"""

import json
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2

from .common import REPO, SAMPLE, table

TITLE = "Live mode"
INPUT_FPS = 25


def add_arguments(parser):
    parser.add_argument("--seconds", type=float, default=30.0, help="how long each run tracks")
    parser.add_argument("--heights", type=int, nargs="+", default=[None],
                        help="network input heights to try (default: the card's)")


def unavailable():
    return None if shutil.which("ffmpeg") else "ffmpeg (which serves the stream) is not installed"


def retimed_sample(folder):
    """The sample's frames, every one kept, played at INPUT_FPS instead of its own rate."""
    capture = cv2.VideoCapture(str(SAMPLE))
    sample_fps = capture.get(cv2.CAP_PROP_FPS)
    capture.release()
    path = Path(folder) / f"sample-{INPUT_FPS}fps.mp4"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(SAMPLE),
                    "-vf", f"setpts=PTS*{sample_fps:g}/{INPUT_FPS}", "-r", str(INPUT_FPS),
                    "-c:v", "mpeg4", "-q:v", "2", str(path)], check=True)
    return path


def serve(video, port):
    return subprocess.Popen(
        ["ffmpeg", "-hide_banner", "-loglevel", "error", "-re", "-stream_loop", "-1",
         "-i", str(video), "-q:v", "3", "-f", "mpegts", "-listen", "1",
         f"http://127.0.0.1:{port}"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def measure(video, seconds, height):
    load = os.getloadavg()[0]
    port = free_port()
    server = serve(video, port)
    command = [sys.executable, "-m", "staf_cli.track", f"http://127.0.0.1:{port}", "--format",
               "jsonl", "-o", "-", "--duration", str(seconds), "--quiet"]
    if height:
        command += ["--height", str(height)]
    try:
        track = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
        arrivals = []
        reader = threading.Thread(target=lambda: arrivals.extend(
            (time.time(), line) for line in track.stdout), daemon=True)
        reader.start()
        stderr = track.stderr.read().decode()
        track.wait()
        reader.join()
    finally:
        server.kill()
        server.wait()
    if track.returncode != 0:
        raise SystemExit(f"staf-track failed: {stderr.strip()}")
    frames = [(arrived, json.loads(line)) for arrived, line in arrivals[1:]]
    latencies = sorted(1000 * (arrived - frame["wall_time"]) for arrived, frame in frames)
    counts = re.search(r"(\d+) frames read, (\d+) dropped", stderr)
    read, dropped = int(counts.group(1)), int(counts.group(2))
    span = frames[-1][1]["time"] - frames[0][1]["time"]
    return {
        "height": height or 368, "seconds": seconds, "input_fps": INPUT_FPS, "load": load,
        "frames_read": read, "frames_tracked": len(frames), "frames_dropped": dropped,
        "dropped_share": round(dropped / read, 3),
        "decoded_fps": round(read / seconds, 1),
        "tracked_fps": round((len(frames) - 1) / span, 2) if span > 0 else None,
        "latency_ms": {"median": round(statistics.median(latencies), 1),
                       "p90": round(latencies[int(0.9 * (len(latencies) - 1))], 1),
                       "max": round(latencies[-1], 1)},
        "summary": stderr.strip().splitlines()[-1],
    }


def offline_fps(video, height):
    """staf-track's fps on the same frames read from the file, for comparison under the same load."""
    command = [sys.executable, "-m", "staf_cli.track", str(video), "--format", "jsonl", "-o",
               str(Path(video).with_suffix(".jsonl")), "--quiet"] + (["--height", str(height)] if height else [])
    stderr = subprocess.run(command, capture_output=True, text=True, cwd=REPO, check=True).stderr
    return float(re.search(r"([\d.]+) fps", stderr).group(1))


def run(args):
    """The figures at each height (None: the card's) on the re-timed, served sample."""
    with tempfile.TemporaryDirectory() as scratch:
        video = retimed_sample(scratch)
        results = []
        for height in args.heights:
            result = measure(video, args.seconds, height)
            result["offline_fps_same_frames"] = offline_fps(video, height)
            results.append(result)
            print(json.dumps(result), flush=True)
    return results


def section(results, out):
    rows = [[str(r["height"]), f"{r['load']:.1f}", f"{r['decoded_fps']:.1f}",
             f"{r['tracked_fps']:.1f}", f"{r['offline_fps_same_frames']:.1f}",
             f"{100 * r['dropped_share']:.0f} %", f"{r['latency_ms']['median']:.0f}",
             f"{r['latency_ms']['p90']:.0f}", f"{r['latency_ms']['max']:.0f}"] for r in results]
    return [
        f"ffmpeg serves the sample over HTTP in real time at {INPUT_FPS} fps "
        "(its 60 frames re-timed from 10 fps, looped; MPEG-TS), and `staf-track URL --format "
        f"jsonl -o - --duration {results[0]['seconds']:g}` tracks it with the default model. "
        "Latency runs from the moment staf-track's reader thread has decoded a frame (the "
        "line's `wall_time`) to the moment its line arrives on the pipe. Dropped: frames "
        "decoded that the tracker never took, because a newer one had arrived (staf-track's "
        "own count). The file column is staf-track on the same re-timed clip from disk, run "
        "just after: the pace of the tracker itself, for comparison. Load: the one-minute load "
        f"average as the run started ({os.cpu_count()} cores here); above what the run itself "
        "uses, other work shared the cores and every figure is inflated.",
        "",
        table(["height", "load", "decoded fps", "tracked fps", "same frames from the file, fps",
               "dropped", "latency median (ms)", "p90", "max"], rows),
        "",
        "Each frame the tracker takes is the newest one, so latency is about one network step "
        "plus the wait for the next decoded frame and cannot build up over a run; what the "
        "tracker has no time for is dropped, not queued.",
    ]
