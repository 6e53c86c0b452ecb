"""onnxruntime's memory pattern on the CPU provider, on and off: step time and peak RSS.

The runtime turns the pattern off (staf_deploy/engines.py). Step ms: two CPU-provider
sessions of each model, one with the pattern and one without, take turns step by step on the
same frames of the sample clip at 368 x 496, state fed back (median after warm-up). Peak RSS:
a fresh process per model and setting creates the session and runs the same steps, then
reports its VmHWM (the session and the steps only: no decoder, no video writer).

    python -m bench.experiments.memory_pattern [MODEL.onnx ...] [--steps 40] [--json F]

Found (docs/memory_pattern.json): the same step time with the pattern on and off, and 8-39 MB
less peak RSS without it, so the runtime's CPU provider runs without it.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench.common import MODELS, REPO, network_frames
from bench.experiments.session_step import run_step
from bench.memory import rss_mb
from staf_deploy.step import open_session, zero_state

SIZE = (368, 496)
WARMUP = 5


def session(model, pattern):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.enable_mem_pattern = pattern
    return open_session(model, ["CPUExecutionProvider"], options)


def step_times(model, frames):
    """Median step ms with the pattern on and off, the two sessions taking turns."""
    runs = []
    for pattern in (True, False):
        network, card = session(model, pattern)
        runs.append([network, card, zero_state(card, (SIZE[0] // 8, SIZE[1] // 8)), []])
    for frame in frames:
        for run in runs:
            start = time.perf_counter()
            _, run[2] = run_step(run[0], run[1], frame, run[2])
            run[3].append(1000 * (time.perf_counter() - start))
    return [round(statistics.median(times[WARMUP:]), 1) for *_, times in runs]


def worker(model, pattern, steps):
    network, card = session(model, pattern)
    state = zero_state(card, (SIZE[0] // 8, SIZE[1] // 8))
    for frame in network_frames(*SIZE, steps):
        _, state = run_step(network, card, frame, state)
    print(round(rss_mb("VmHWM")))


def peak_rss(model, pattern, steps):
    finished = subprocess.run([sys.executable, "-m", "bench.experiments.memory_pattern",
                               str(model), "--worker", "--pattern", str(int(pattern)),
                               "--steps", str(steps)],
                              capture_output=True, text=True, check=True, cwd=REPO)
    return int(finished.stdout.split()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=MODELS)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--json", type=Path, help="also save the figures here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--pattern", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args.models[0], bool(args.pattern), args.steps)
    frames = network_frames(*SIZE, args.steps + WARMUP)
    print(f"CPU provider, {SIZE[0]} x {SIZE[1]}, {args.steps} steps after {WARMUP} warm-up")
    print(f"{'model':<26}{'ms pattern on':>14}{'off':>8}{'peak RSS MB on':>16}{'off':>8}")
    rows = []
    for model in args.models:
        on_ms, off_ms = step_times(model, frames)
        on_mb, off_mb = (peak_rss(model, pattern, args.steps) for pattern in (True, False))
        rows.append({"model": model.name, "step_ms": {"on": on_ms, "off": off_ms},
                     "peak_rss_mb": {"on": on_mb, "off": off_mb}})
        print(f"{model.name:<26}{on_ms:>14.1f}{off_ms:>8.1f}{on_mb:>16}{off_mb:>8}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"size": list(SIZE), "steps": args.steps, "rows": rows},
                                        indent=2))


if __name__ == "__main__":
    main()
