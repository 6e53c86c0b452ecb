"""What the benchmarks share: paths, the shipped models, the clips, the machine they ran on,
step timing through the runtime's own path, pseudo-ground-truth and its scoring."""

import functools
import json
import os
import platform
import subprocess
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
FOOTAGE = REPO / "build" / "footage"  # bench/fetch_footage.py's
SAMPLE = REPO / "samples" / "vtest-walkers.mp4"
VTEST = DATA / "vtest.avi"
MODELS = [REPO / "models" / f"staf-{name}-B-coco18.onnx" for name in ("I", "II", "III")]
# The pseudo-ground-truth's model: no human labels exist for these clips.
GT_MODEL = MODELS[0]


@dataclass(frozen=True)
class Clip:
    path: Path
    frames: int  # frames first .. first + frames - 1 are used
    gt_height: int  # input height of the pseudo-ground-truth run
    first: int = 0

    @property
    def name(self):
        return self.path.name


# vtest.avi's frames 0-299 and cam01.mp4 are training footage of the shipped Models II and
# III; cam02.mp4 and singleperson_cam01.mp4 are held out.
CLIPS = {clip.name: clip for clip in (
    Clip(VTEST, 300, 576), Clip(DATA / "cam01.mp4", 100, 736),
    Clip(DATA / "cam02.mp4", 100, 736), Clip(FOOTAGE / "singleperson_cam01.mp4", 100, 736))}


def clip(name, frames=None, max_frames=None):
    """The named clip, `frames` long where given, at most `max_frames` long; fetches the
    footage that shared/data lacks."""
    chosen = CLIPS[name]
    if chosen.path.parent == FOOTAGE and not chosen.path.is_file():
        from .fetch_footage import fetch
        fetch(FOOTAGE)
    length = frames or chosen.frames
    return replace(chosen, frames=min(length, max_frames) if max_frames else length)


def default_model():
    from staf_models import DEFAULT_MODEL
    return DEFAULT_MODEL


def add_models(parser, default, what="the models measured"):
    parser.add_argument("--models", nargs="+", type=Path, default=default,
                        help=f"{what} (default: {', '.join(Path(m).name for m in default)})")


def add_max_frames(parser, default, what="frames per clip"):
    parser.add_argument("--max-frames", type=int, default=default,
                        help=f"{what} (default: {default or 'all'})")


def add_record(parser, where):
    parser.add_argument("--record", action="store_true",
                        help=f"store the figures in each model's card (ONNX metadata) under "
                             f"measured.{where}")


@functools.cache
def machine():
    """The CPU (lscpu, read once), its instruction sets that decide the engines' precisions,
    the memory and the versions that the figures depend on."""
    import numba
    import onnxruntime

    fields = {}
    for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    flags = set(fields.get("Flags", "").split())
    with open("/proc/meminfo") as meminfo:
        memory_kib = next(int(line.split()[1]) for line in meminfo if line.startswith("MemTotal"))
    return {"cpu": fields.get("Model name") or platform.processor(),
            "isa": sorted(flags & {"avx2", "avx512f", "avx512_vnni", "avx512_bf16",
                                   "avx512_fp16", "amx_bf16", "amx_int8"}),
            "cores": os.cpu_count(), "memory_gib": round(memory_kib / 2**20, 1),
            "os": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "onnxruntime": onnxruntime.__version__,
            "opencv": cv2.__version__, "numba": numba.__version__}


def machine_line(host):
    return (f"{host['cpu']} ({', '.join(host['isa']) or 'no AVX2'}), {host['cores']} cores, "
            f"{host['memory_gib']} GiB")


# ---------------------------------------------------------------------------------------------
# Step timing


def network_frames(height, width, count):
    """`count` frames of the sample clip (looped) resized to a height x width network input."""
    capture = cv2.VideoCapture(str(SAMPLE))
    frames = []
    while len(frames) < count:
        ok, frame = capture.read()
        if not ok:
            if not frames:
                raise RuntimeError(f"{SAMPLE}: no frame could be read")
            capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            continue
        frames.append(cv2.resize(frame, (width, height)))
    return frames


def step_times(networks, frames, warmup, turn=1):
    """Milliseconds per step of each NetworkStep, the networks taking turns `turn` frames at a
    time (so that a change in the machine's load falls on all of them alike; a longer turn
    keeps a model's weights in the caches as one model alone would), warm-up steps left out.

    A step is the runtime's own call, as staf-track makes it: the frame into the `image` input,
    the IO-binding run with the recurrent state kept as the session's own values, the fields
    copied out. Frames already at the network input size make its resize a copy."""
    times = [[] for _ in networks]
    for first in range(0, len(frames), turn):
        for network, spent in zip(networks, times):
            for frame in frames[first:first + turn]:
                start = time.perf_counter()
                network(frame)
                spent.append(1000 * (time.perf_counter() - start))
    return [spent[warmup:] for spent in times]


# ---------------------------------------------------------------------------------------------
# Model cards


def read_card(path):
    """The card stored in the ONNX file at `path`, as its JSON dictionary."""
    from staf_deploy.step import read_model_card

    return read_model_card(path).raw


def record(path, key, figures):
    """Store `figures` in the model card of the ONNX file at `path`, under measured[key]."""
    import onnx
    from staf_deploy.atomic import AtomicOutput
    from staf_deploy.card import CARD_KEY

    model = onnx.load(str(path))
    entry = next(p for p in model.metadata_props if p.key == CARD_KEY)
    card = json.loads(entry.value)
    card.setdefault("measured", {})[key] = figures
    entry.value = json.dumps(card)
    with AtomicOutput(path) as temporary:
        onnx.save(model, temporary)


def record_engine_rows(path, rows, details=None):
    """Merge rows into the card's measured.engines, keyed by (provider, precision): what another
    benchmark recorded in a row (engines' step times, precision's check) is kept."""
    engines = (read_card(path).get("measured") or {}).get("engines", {})
    merged = {(r["provider"], r["precision"]): r for r in engines.get("rows", [])}
    for row in rows:
        key = (row["provider"], row["precision"])
        merged[key] = {**merged.get(key, {}), **row}
    record(path, "engines", {**engines, **(details or {}), "rows": list(merged.values())})


# ---------------------------------------------------------------------------------------------
# Pseudo-ground-truth and scoring


def kept_frames(chosen, step=1):
    """(index, time, frame) of every `step`-th of the clip's frames, from its first."""
    from staf_deploy.video import open_video

    for index, time_, frame in open_video(chosen.path).frames(chosen.first, chosen.frames):
        if (index - chosen.first) % step == 0:
            yield index, time_, frame


@functools.cache
def pseudo_ground_truth(chosen, model=GT_MODEL):
    """([FrameResult], card): `model` tracked by STAF on the CPU provider in fp32 at the full
    frame rate and the clip's larger input height; computed once per run of bench (sections
    only read it)."""
    from staf_deploy.pipeline import Tracker, TrackOptions

    tracker = Tracker(TrackOptions(model=model, provider="cpu", precision="fp32",
                                   height=chosen.gt_height))
    return list(tracker.track(kept_frames(chosen))), tracker.card


def track_and_score(options, chosen, step=1):
    """([FrameResult], figures): a Tracker with TrackOptions `options` on every `step`-th
    frame of the clip, and `score` of its results against the clip's pseudo-ground-truth."""
    from staf_deploy.pipeline import Tracker
    from staf_deploy.video import open_video

    gt_results, card = pseudo_ground_truth(chosen)
    results = list(Tracker(options).track(kept_frames(chosen, step)))
    return results, score(gt_results, results, open_video(chosen.path).info(), card)


def ground_truth_row(chosen, results, model=GT_MODEL):
    return {"clip": chosen.name, "frames": len(results), "model": Path(model).name,
            "height": chosen.gt_height,
            "people_per_frame": float(np.mean([len(r.people) for r in results])),
            "tracks": len({p.id for r in results for p in r.people})}


def write_posetrack(results, path, video_info, card):
    from staf_deploy.formats import make_writer

    with make_writer("posetrack18", path, video_info, card.model_info,
                     card.raw["skeleton"]) as writer:
        for result in results:
            writer.write(result)


def score(gt_results, results, video_info, card):
    """MOTA, AP, precision, recall (PoseTrack totals, %), id switches summed over the 15
    joints and the number of distinct ids, of `results` against the pseudo-ground-truth
    restricted to the same frames."""
    from staf_deploy.evaluation import Rules, evaluate
    from staf_deploy.posetrack import JOINTS

    kept = {result.index for result in results}
    with tempfile.TemporaryDirectory() as folder:
        gt_path, pred_path = Path(folder) / "gt.json", Path(folder) / "pred.json"
        write_posetrack([r for r in gt_results if r.index in kept], gt_path, video_info, card)
        write_posetrack(results, pred_path, video_info, card)
        # Corrected rules: poseval's would score COCO-18's absent head_top as AP 0 in Total.
        report = evaluate(gt_path, pred_path, rules=Rules.CORRECTED)
    counts = report["tracking_counts"]
    return {"mota": report["mota"]["groups"]["Total"], "ap": report["ap"]["groups"]["Total"],
            "precision": report["precision"]["groups"]["Total"],
            "recall": report["recall"]["groups"]["Total"],
            "id_switches": sum(counts[joint]["num_switches"] for joint in JOINTS),
            "tracks": len({p.id for r in results for p in r.people})}


# ---------------------------------------------------------------------------------------------
# Reports


def table(header, rows):
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)
