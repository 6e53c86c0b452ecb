"""Other pose models measured beside ours: YOLO11n-pose and MoveNet MultiPose, with onnxruntime.

Each detector has a `.name` and `.detect(bgr_image) -> (keypoints (N, 17, 3) float32 [x, y,
score] in source pixels, COCO-17 order; person scores (N,))`. `PEERS` maps a name to a factory
that builds one; a factory raises PeerUnavailable, whose message says how to make the missing
file, when its ONNX file is not there. YOLO11n-pose's weights are AGPL-3.0: its ONNX files are
made once by export_yolo.py (see README.md) into PEERS_DIR, outside the repository, and are
only measured here, never shipped or depended on.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import cv2

from .movenet import MoveNetMultiPose
from .yolo import YoloPose

REPO = Path(__file__).resolve().parents[2]
PEERS_DIR = Path(os.environ.get("STAF_PEERS_DIR", Path.home() / ".cache" / "staf-bench" / "peers"))
MOVENET_ONNX = REPO.parent / "shared" / "data" / "peers" / "movenet-multipose.onnx"
VTEST = REPO.parent / "shared" / "data" / "vtest.avi"


class PeerUnavailable(RuntimeError):
    pass


def yolo_onnx_path(size):
    return PEERS_DIR / f"yolo11n-pose-{size}.onnx"


def make_yolo(size):
    path = yolo_onnx_path(size)
    if not path.exists():
        raise PeerUnavailable(
            f"{path} is missing; make it once with bench/peers/export_yolo.py in a separate "
            f"venv that has ultralytics (see bench/peers/README.md)")
    return YoloPose(path, size=size)


def make_movenet(size):
    if not MOVENET_ONNX.exists():
        raise PeerUnavailable(f"{MOVENET_ONNX} is missing (shared/data/peers)")
    return MoveNetMultiPose(MOVENET_ONNX, size=size)


PEERS = {
    "YOLO11n-pose 640": lambda: make_yolo(640),
    "YOLO11n-pose 960": lambda: make_yolo(960),
    "MoveNet MultiPose 480": lambda: make_movenet(480),
}


def load_peers(names=None):
    """The detectors that can be built, in PEERS order; each one that can't is named on stderr
    with the reason."""
    detectors = []
    for name in names or PEERS:
        try:
            detectors.append(PEERS[name]())
        except PeerUnavailable as error:
            print(f"skipping {name}: {error}", file=sys.stderr)
    return detectors


def fps_on_video(detector, video_path=VTEST, max_frames=150, min_score=0.25):
    """Frames per second of reading and detecting the first max_frames frames of a video, as a
    whole process would (decode, detect; the session is already built), the CPU seconds the
    process spent on them (less swayed than fps by other work on a shared machine), and the mean
    number of people per frame scoring at least min_score (0.25, ultralytics' predict default)."""
    capture = cv2.VideoCapture(str(video_path))
    if not capture.isOpened():
        raise FileNotFoundError(f"cannot read video {video_path}")
    frames = people = 0
    start, start_cpu = time.perf_counter(), time.process_time()
    while frames < max_frames:
        ok, frame = capture.read()
        if not ok:
            break
        _, scores = detector.detect(frame)
        people += int((scores >= min_score).sum())
        frames += 1
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - start_cpu
    capture.release()
    if not frames:
        raise ValueError(f"{video_path} has no frames")
    return {"name": detector.name, "frames": frames, "seconds": seconds, "fps": frames / seconds,
            "cpu_seconds": cpu_seconds, "people_per_frame": people / frames}
