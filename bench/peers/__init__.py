"""Other pose models beside STAF's on vtest: frames per second and people per frame.

STAF's models run staf-track's pipeline (bench/e2e.py's measure); each peer reads and detects
the same frames, with onnxruntime on 2 threads. The peers' accuracy on human labels is in
`python -m bench labelled`.

    python -m bench peers [--models M.onnx ...] [--peers NAME ...] [--video V] [--max-frames 150]

The peers are YOLO11n-pose, MoveNet MultiPose and training's teacher cascade (RTMDet-nano
boxes, then MoveNet Thunder in each; staf_export.teacher). Each detector has a `.name` and
`.detect(bgr_image) -> (keypoints (N, 17, 3) float32 [x, y, score] in source pixels, COCO-17
order; person scores (N,))`. `PEERS` maps a name to a factory that builds one, or raises
PeerUnavailable, saying how to make it, when its ONNX file is not there. YOLO11n-pose's weights
are AGPL-3.0: its ONNX files are made once by export_yolo.py (see README.md) into PEERS_DIR,
outside the repository, and are only measured here, never shipped or depended on.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import cv2

from ..common import VTEST, add_max_frames, add_models, default_model, table
from .movenet import MoveNetMultiPose
from .yolo import YoloPose

TITLE = "Peers"
WARMUP = 5
PEOPLE_MIN_SCORE = 0.25  # ultralytics' predict default

REPO = Path(__file__).resolve().parents[2]
PEERS_DIR = Path(os.environ.get("STAF_PEERS_DIR", Path.home() / ".cache" / "staf-bench" / "peers"))
MOVENET_ONNX = REPO.parent / "shared" / "data" / "peers" / "movenet-multipose.onnx"
TEACHERS = REPO.parent / "shared" / "data" / "teachers"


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


def make_teacher():
    from staf_export.teacher import Teacher

    if not (TEACHERS / "movenet-thunder.onnx").exists():
        raise PeerUnavailable(f"no teacher models in {TEACHERS} (shared/data/teachers)")
    return Teacher(TEACHERS, threads=2)


PEERS = {
    "YOLO11n-pose 640": lambda: make_yolo(640),
    "YOLO11n-pose 960": lambda: make_yolo(960),
    "MoveNet MultiPose 480": lambda: make_movenet(480),
    "teacher cascade": make_teacher,  # training's teacher (staf_export.teacher), measured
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


def fps_on_video(detector, video_path=VTEST, max_frames=150, min_score=PEOPLE_MIN_SCORE,
                 warmup=WARMUP):
    """Frames per second of reading and detecting max_frames frames of a video, as a whole
    process would (decode, detect; the session is already built), after `warmup` untimed frames
    as bench/e2e.py does; the CPU seconds the process spent on them (less swayed than fps by
    other work on a shared machine); and the mean number of people per frame scoring at least
    min_score."""
    capture = cv2.VideoCapture(str(video_path))
    if not capture.isOpened():
        raise FileNotFoundError(f"cannot read video {video_path}")
    for _ in range(warmup):
        ok, frame = capture.read()
        if ok:
            detector.detect(frame)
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
    if frames < max_frames:
        raise SystemExit(f"{video_path}: fewer than {warmup + max_frames} frames")
    return {"name": detector.name, "frames": frames, "seconds": seconds, "fps": frames / seconds,
            "cpu_seconds": cpu_seconds, "people_per_frame": people / frames}


def unavailable():
    if not MOVENET_ONNX.exists() and not any(yolo_onnx_path(size).exists() for size in (640, 960)):
        return f"no peer model: neither {MOVENET_ONNX} nor YOLO11n-pose's export in {PEERS_DIR}"
    return None


def add_arguments(parser):
    add_models(parser, [default_model()], "STAF's models measured beside the peers")
    parser.add_argument("--peers", nargs="+", choices=list(PEERS), metavar="NAME",
                        help=f"the peers measured (default: all there are: {', '.join(PEERS)})")
    parser.add_argument("--video", type=Path, default=VTEST)
    add_max_frames(parser, 150, "timed frames per model")


def run(args):
    from ..e2e import measure

    print(f"{args.video.name}, {args.max_frames} timed frames after {WARMUP}; people per frame: "
          f"STAF's tracked people, the peers' scoring at least {PEOPLE_MIN_SCORE}")
    rows = []
    for model in args.models:
        measured = measure(model, args.video, args.max_frames, WARMUP, height=368)
        rows.append({"name": f"STAF {measured['model']}", "fps": measured["fps"],
                     "cpu_seconds": None, "people_per_frame": measured["people_mean"]})
        print(f"{rows[-1]['name']:<32}{rows[-1]['fps']:6.1f} fps"
              f"{rows[-1]['people_per_frame']:6.1f} people", flush=True)
    for detector in load_peers(args.peers):
        rows.append(fps_on_video(detector, args.video, args.max_frames))
        print(f"{rows[-1]['name']:<32}{rows[-1]['fps']:6.1f} fps"
              f"{rows[-1]['people_per_frame']:6.1f} people", flush=True)
    return {"video": args.video.name, "frames": args.max_frames, "rows": rows}


def section(figures, out):
    return [
        f"Whole-process frames per second on {figures['video']}, {figures['frames']} timed frames "
        f"after {WARMUP}, in the same run: STAF's models through staf-track's pipeline (`python -m "
        "bench e2e`, height 368, CPU provider), the peers reading and detecting each frame with "
        "onnxruntime on 2 threads. People per frame: STAF's tracked people; a peer's people "
        f"scoring at least {PEOPLE_MIN_SCORE}. MoveNet MultiPose finds at most six. The peers' "
        "accuracy on human labels is in the labelled section.",
        "",
        table(["model", "fps", "CPU s per frame", "people per frame"],
              [[row["name"], f"{row['fps']:.1f}",
                "" if row["cpu_seconds"] is None else f"{row['cpu_seconds'] / row['frames']:.3f}",
                f"{row['people_per_frame']:.1f}"] for row in figures["rows"]]),
    ]
