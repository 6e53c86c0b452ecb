"""Step latency of STAF step graphs side by side, with their parameters and GFLOPs.

Each model runs the same frames of the sample clip, resized to the network input, on the CPU
provider in fp32, its recurrent state fed back, after warm-up steps, the models taking turns
of ten steps; a step is NetworkStep's
call, the runtime's own path (bench/common.py's step_times). Figures: milliseconds per step
(median, 90th percentile, and mean: a per-frame cost that counts a model's keyframes).

    python -m bench latency [--models M.onnx ...] [--height 368 --width 656] [--record]
"""

import statistics
from pathlib import Path

import numpy as np

from .common import MODELS, add_max_frames, add_models, add_record, machine, network_frames, \
    record, step_times, table

TITLE = "Network step latency"
TURN = 10  # steps a model runs before the next one's turn


def add_arguments(parser):
    add_models(parser, MODELS)
    parser.add_argument("--height", type=int, default=368)
    parser.add_argument("--width", type=int, default=656)
    add_max_frames(parser, 40, "timed steps per model")
    parser.add_argument("--warmup", type=int, default=5, help="untimed steps first")
    parser.add_argument("--threads", type=int, default=0, help="0: onnxruntime's default")
    add_record(parser, "step_latency_cpu")


def conv_flops(model_path, height, width):
    """(GFLOPs: 2 x multiply-accumulates of every Conv at a fixed input size, parameters)."""
    import onnx
    from onnx import numpy_helper, shape_inference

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


def run(args):
    from staf_deploy.step import NetworkStep

    frames = network_frames(args.height, args.width, args.warmup + args.max_frames)
    print(f"step latency at {args.height} x {args.width} on the CPU provider, {args.max_frames} "
          f"steps after {args.warmup} warm-up")
    print(f"{'model':<26}{'params (M)':>11}{'GFLOPs':>9}{'median ms':>11}{'p90 ms':>9}"
          f"{'mean ms':>9}")
    networks = [NetworkStep(path, provider="cpu", precision="fp32", height=args.height,
                            threads=args.threads) for path in args.models]
    rows = []
    for path, network, times in zip(args.models, networks,
                                    step_times(networks, frames, args.warmup, TURN)):
        gflops, parameters = conv_flops(path, args.height, args.width)
        row = {"model": Path(path).name, "model_type": network.card.model_type,
               "parameters": parameters, "gflops": round(gflops, 2),
               "median_ms": round(statistics.median(times), 1),
               "p90_ms": round(float(np.percentile(times, 90)), 1),
               "mean_ms": round(statistics.mean(times), 1),
               "keyframe_every": network.card.keyframe_every,
               "input": [args.height, args.width]}
        rows.append(row)
        print(f"{row['model']:<26}{parameters / 1e6:>11.2f}{gflops:>9.2f}"
              f"{row['median_ms']:>11.1f}{row['p90_ms']:>9.1f}{row['mean_ms']:>9.1f}", flush=True)
        if args.record:
            record(Path(path), "step_latency_cpu", {**row, "timed_on": machine()})
    return {"steps": args.max_frames, "warmup": args.warmup, "rows": rows}


def section(figures, out):
    rows = figures["rows"]
    return [
        f"The network step alone on the CPU provider in fp32, at {rows[0]['input'][0]} x "
        f"{rows[0]['input'][1]}: NetworkStep's call (the runtime's IO-binding path), recurrent "
        f"state fed back, frames of the sample clip, the models taking turns of {TURN} steps; "
        f"{figures['steps']} steps after {figures['warmup']} warm-up. GFLOPs are a later "
        "frame's: a first frame's path "
        "(Models II and III) is inside an If and not counted. The mean counts a model's "
        "keyframes (every K-th step, where its card sets keyframe_every K), which the median "
        "leaves out.",
        "",
        table(["model", "type", "keyframe every", "parameters (M)", "GFLOPs", "median ms",
               "p90 ms", "mean ms"],
              [[r["model"], r["model_type"],
                r.get("keyframe_every") or ("-" if r["model_type"] == "I" else "never"),
                f"{r['parameters'] / 1e6:.2f}", f"{r['gflops']:.2f}", f"{r['median_ms']:.1f}",
                f"{r['p90_ms']:.1f}", f"{r['mean_ms']:.1f}" if "mean_ms" in r else "-"]
               for r in rows]),
    ]
