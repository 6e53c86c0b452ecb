"""Two exports of one step graph side by side: the same fields? which is faster, on each engine?

For every engine (provider, precision) available here, the two graphs take turns step by step
on the same frames of the sample clip at 368 x 496, each on its own recurrent state: step ms
(median of `session.run`), the ratio, and the largest difference between their fields (on the
CPU provider in fp32 that difference says whether the exports compute the same function).

    git show REV:models/staf-I-B-coco18.onnx > /tmp/before.onnx
    python -m bench.experiments.graph_comparison /tmp/before.onnx models/staf-I-B-coco18.onnx

Found (docs/graph_comparison_I-B.json, docs/graph_comparison_II-B.json): the state-memory
graphs, whose state is the previous frame's share of each block's first layer (64 channels)
instead of its 864 backbone channels, compute the same fields as the graphs before them, with
steps 1.05-1.17x faster in fp32, 20-60 MB less peak RSS and, on a CPU with AMX, OpenVINO bf16
steps 1.5-2.5x faster. They are the shipped graphs.
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from bench.common import network_frames
from bench.experiments.session_step import run_step
from bench.precision import engines
from staf_deploy.step import NetworkStep, zero_state

SIZE = (368, 496)


def compare(graphs, engine, frames, warmup):
    runs = []
    for path in graphs:
        network = NetworkStep(path, *engine)
        state = zero_state(network.card, (SIZE[0] // 8, SIZE[1] // 8))
        # As NetworkStep does, OpenVINO's first run at a new size is thrown away.
        run_step(network.session, network.card, frames[0], state)
        runs.append([network, state, []])
    difference = 0.0
    for frame in frames:
        fields = []
        for run in runs:
            network, state, times = run
            start = time.perf_counter()
            got, run[1] = run_step(network.session, network.card, frame, state)
            times.append(1000 * (time.perf_counter() - start))
            fields.append(got)
        difference = max(difference, *(float(np.abs(a - b).max()) for a, b in zip(*fields)))
    medians = [round(statistics.median(times[warmup:]), 1) for _, _, times in runs]
    return {"provider": engine[0], "precision": engine[1], "step_ms": medians,
            "speedup": round(medians[0] / medians[1], 2), "max_field_difference": difference}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    frames = network_frames(*SIZE, args.steps + args.warmup)
    print(f"{SIZE[0]} x {SIZE[1]}, {args.steps} steps after {args.warmup} warm-up; "
          f"before = {args.before}, after = {args.after}")
    print(f"{'engine':<16}{'before ms':>10}{'after ms':>10}{'speed-up':>10}{'max field diff':>16}")
    rows = []
    for engine in engines():
        row = compare([args.before, args.after], engine, frames, args.warmup)
        rows.append(row)
        print(f"{engine[0] + ' ' + engine[1]:<16}{row['step_ms'][0]:>10.1f}"
              f"{row['step_ms'][1]:>10.1f}{row['speedup']:>10.2f}"
              f"{row['max_field_difference']:>16.2g}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"before": str(args.before), "after": str(args.after),
                                         "size": list(SIZE), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
