"""Step latency of STAF step graphs in onnxruntime, side by side, plus parameters and GFLOPs.

    python bench/step_latency.py                        # the shipped models, 368 x 656, CPU
    python bench/step_latency.py --record               # also store the figures in each card

Each model runs the same frames of a real clip with its state fed back, after warm-up steps;
the figures are milliseconds of `session.run` per step (median and 90th percentile).
"""

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper, shape_inference

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from staf_deploy.step import CARD_KEY, FIELD_NAMES, NetworkStep, zero_state  # noqa: E402

DEFAULT_MODELS = ["staf-I-B-coco18.onnx", "staf-II-B-coco18.onnx", "staf-III-B-coco18.onnx"]
CLIP = REPO / "samples" / "vtest-walkers.mp4"


def conv_flops(model_path, height, width):
    """2 x multiply-accumulates of every Conv in the graph at a fixed input size."""
    model = onnx.load(str(model_path))
    grid = (height // 8, width // 8)
    for value in model.graph.input:
        dims = value.type.tensor_type.shape.dim
        if value.name == "image":
            sizes = [1, height, width, 3]
        elif len(dims) == 4:
            sizes = [1, dims[1].dim_value, *grid]
        else:
            sizes = [dim.dim_value for dim in dims]
        for dim, size in zip(dims, sizes):
            dim.ClearField("dim_param")
            dim.dim_value = size
    inferred = shape_inference.infer_shapes(model)
    shapes = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in list(inferred.graph.value_info) + list(inferred.graph.output)}
    weights = {w.name: numpy_helper.to_array(w).shape for w in model.graph.initializer}
    flops = 0
    for node in inferred.graph.node:
        if node.op_type != "Conv":
            continue
        # A layer's share of a concatenation convolves a Slice of its weight.
        out_channels, in_per_group, kh, kw = weights.get(node.input[1]) or shapes[node.input[1]]
        _, _, oh, ow = shapes[node.output[0]]
        flops += 2 * out_channels * in_per_group * kh * kw * oh * ow
    return flops / 1e9, sum(int(np.prod(s)) for s in weights.values())


def real_frames(height, width, count):
    capture = cv2.VideoCapture(str(CLIP))
    frames = []
    while len(frames) < count:
        ok, frame = capture.read()
        if not ok:
            capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            continue
        frames.append(cv2.resize(frame, (width, height))[None])
    return frames


def run_step(session, card, frame, state):
    """One step of a step graph's session: (fields, next state), state in card["state"] order."""
    outputs = list(FIELD_NAMES) + [spec["output"] for spec in card["state"]]
    result = session.run(outputs, {"image": frame,
                                   **{spec["input"]: s for spec, s in zip(card["state"], state)}})
    return result[:len(FIELD_NAMES)], result[len(FIELD_NAMES):]


def time_steps(model_path, frames, warmup, threads):
    network = NetworkStep(model_path, provider="cpu", threads=threads)
    card = network.card
    state = zero_state(card, (frames[0].shape[1] // 8, frames[0].shape[2] // 8))
    times = []
    for index, frame in enumerate(frames[:warmup] + frames):
        start = time.perf_counter()
        _, state = run_step(network.session, card, frame, state)
        if index >= warmup:
            times.append(1000 * (time.perf_counter() - start))
    return card, times


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path,
                        default=[REPO / "models" / m for m in DEFAULT_MODELS])
    parser.add_argument("--height", type=int, default=368)
    parser.add_argument("--width", type=int, default=656)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="0: onnxruntime's default")
    parser.add_argument("--record", action="store_true",
                        help="write the figures into each model's card (ONNX metadata)")
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()

    frames = real_frames(args.height, args.width, args.steps)
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, " \
              f"onnxruntime {ort.__version__} CPU"
    print(f"step latency at {args.height} x {args.width}, {args.steps} steps after "
          f"{args.warmup} warm-up, {machine}")
    print(f"{'model':<26}{'params (M)':>11}{'GFLOPs':>9}{'median ms':>11}{'p90 ms':>9}")
    rows = []
    for path in args.models:
        card, times = time_steps(path, frames, args.warmup, args.threads)
        gflops, parameters = conv_flops(path, args.height, args.width)
        row = {"model": path.name, "model_type": card["model_type"], "parameters": parameters,
               "gflops": round(gflops, 2), "median_ms": round(statistics.median(times), 1),
               "p90_ms": round(float(np.percentile(times, 90)), 1),
               "input": [args.height, args.width], "machine": machine}
        rows.append(row)
        print(f"{path.name:<26}{parameters / 1e6:>11.2f}{gflops:>9.2f}{row['median_ms']:>11.1f}"
              f"{row['p90_ms']:>9.1f}")
        if args.record:
            record(path, "step_latency_cpu", row)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


def read_card(path):
    model = onnx.load(str(path))
    return json.loads(next(p for p in model.metadata_props if p.key == CARD_KEY).value)


def record(path, key, figures):
    """Store `figures` in the model card of the ONNX file at `path`, under measured[key]."""
    model = onnx.load(str(path))
    entry = next(p for p in model.metadata_props if p.key == CARD_KEY)
    card = json.loads(entry.value)
    card.setdefault("measured", {})[key] = figures
    entry.value = json.dumps(card)
    temporary = path.with_name(path.name + ".partial")
    onnx.save(model, str(temporary))
    temporary.replace(path)


if __name__ == "__main__":
    main()
