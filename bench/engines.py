"""Speed and memory of each model x engine x precision, side by side in one run.

For every model and every engine (provider, precision) available here:
- step ms: `session.run` alone at 368 x 496 and 368 x 656, recurrent state fed back, frames of
  the sample clip; the engines take turns step by step, so that a change in the machine's load
  falls on all of them alike;
- end to end: `staf-track VIDEO -o t.json --model M --provider P --precision Q` as a whole
  process, start-up included, on all frames of vtest.avi (768 x 576, default height): fps =
  frames / wall seconds, and the process's peak RSS;
- the accuracy figures of bench/precision_check.py, read from the model card.

    python bench/engines.py [MODEL.onnx ...] [--e2e-frames N] [--record] [--json F]

--record stores step_ms (the 368 x 496 median, which `--precision auto` compares), the step
times at both sizes, the end-to-end fps and peak RSS in each card's measured.engines rows,
with the machine that timed them (timed_on: cores, CPU and the instruction sets that decide
OpenVINO's precisions): step times from different CPUs do not compare.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from precision_check import MODELS, engines, record_engine_rows  # noqa: E402
from step_latency import real_frames, run_step  # noqa: E402
from staf_deploy.step import NetworkStep, zero_state  # noqa: E402

VIDEO = REPO.parent / "shared" / "data" / "vtest.avi"
SIZES = ((368, 496), (368, 656))
STAF_TRACK = Path(sys.executable).with_name("staf-track")
TIME = "/usr/bin/time"  # GNU time (Debian package "time")

def step_times(model, steps, warmup):
    """{engine: {"368x496": median ms, ...}} with the engines taking turns step by step."""
    figures = {engine: {} for engine in engines()}
    for height, width in SIZES:
        frames = real_frames(height, width, steps + warmup)
        runs = []
        for engine in figures:
            network = NetworkStep(model, *engine)
            state = zero_state(network.card, (height // 8, width // 8))
            runs.append([engine, network, state, []])
        for frame in frames:
            for run in runs:
                engine, network, state, times = run
                start = time.perf_counter()
                _, run[2] = run_step(network.session, network.card, frame, state)
                times.append(1000 * (time.perf_counter() - start))
        for engine, _, _, times in runs:
            figures[engine][f"{height}x{width}"] = round(statistics.median(times[warmup:]), 1)
    return figures


def end_to_end(model, engine, frames):
    """fps of a whole staf-track process on VIDEO (start-up included) and its peak RSS in MB."""
    with tempfile.TemporaryDirectory() as folder:
        command = [str(STAF_TRACK), str(VIDEO), "-o", str(Path(folder) / "t.json"), "--quiet",
                   "--provider", engine[0], "--precision", engine[1]]
        command += ["--model", str(model)] if model is not None else []
        command += ["--max-frames", str(frames)] if frames else []
        # GNU time measures the peak RSS: a child forked straight from this large process
        # would report this process's RSS at the fork as its own peak.
        start = time.perf_counter()
        finished = subprocess.run([TIME, "-f", "peak_rss_kb %M", *command], text=True,
                                  stderr=subprocess.PIPE)
        wall = time.perf_counter() - start
        lines = finished.stderr.strip().splitlines()
        if finished.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed: {lines[-2:]}")
        summary, peak = lines[-2], int(lines[-1].split()[1])
    tracked = int(summary.split()[0])
    return {"fps": round(tracked / wall, 1), "frames": tracked, "wall_s": round(wall, 1),
            "peak_rss_mb": round(peak / 1024), "summary": summary}

def accuracy(card, engine):
    rows = (card.get("measured") or {}).get("engines", {}).get("rows", [])
    return next((r for r in rows if (r["provider"], r["precision"]) == engine), None)

def run(models, steps=40, warmup=5, e2e_frames=None, record=False):
    sizes = [f"{h}x{w}" for h, w in SIZES]
    print(f"{'model':<24}{'engine':<16}" + "".join(f"{'ms ' + s:>12}" for s in sizes)
          + f"{'x cpu':>7}{'e2e fps':>9}{'RSS MB':>8}  accuracy check (cam02 / vtest AP, MOTA)")
    rows = []
    for model in models:
        times = step_times(model, steps, warmup)
        card = NetworkStep(model, provider="cpu").card
        reference = times[("cpu", "fp32")][sizes[0]]
        for engine, by_size in times.items():
            row = {"model": model.name, "provider": engine[0], "precision": engine[1],
                   "step_ms": by_size[sizes[0]], "step_ms_by_size": by_size,
                   "speedup_vs_cpu_fp32": round(reference / by_size[sizes[0]], 2),
                   "end_to_end_vtest": end_to_end(model, engine, e2e_frames)}
            checked = accuracy(card, engine)
            row["accuracy_passed"] = checked["passed"] if checked else None
            row["tracking"] = checked["tracking"] if checked else None
            row["field_error"] = checked["field_error"] if checked else None
            rows.append(row)
            print_row(row, sizes)
        if record:
            timed_on = machine()
            record_engine_rows(model, [
                {"provider": r["provider"], "precision": r["precision"], "step_ms": r["step_ms"],
                 "step_ms_by_size": r["step_ms_by_size"],
                 "end_to_end_vtest_fps": r["end_to_end_vtest"]["fps"],
                 "peak_rss_mb": r["end_to_end_vtest"]["peak_rss_mb"], "timed_on": timed_on}
                for r in rows if r["model"] == model.name])
    default = end_to_end(None, ("auto", "auto"), e2e_frames)
    print(f"default (no --model, --provider auto --precision auto): {default['summary']}; "
          f"{default['fps']} fps, peak RSS {default['peak_rss_mb']} MB")
    return {"machine": machine(), "sizes": sizes, "rows": rows, "default": default}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=MODELS)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--e2e-frames", type=int, default=None,
                        help="track only this many frames of vtest.avi (default: all 795)")
    parser.add_argument("--record", action="store_true",
                        help="store the figures in each model's card (measured.engines rows)")
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    figures = run(args.models, args.steps, args.warmup, args.e2e_frames, args.record)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


def print_row(row, sizes):
    e2e = row["end_to_end_vtest"]
    check = "not checked" if row["tracking"] is None else \
        ("passed " if row["accuracy_passed"] else "FAILED ") + " / ".join(
            f"{t['ap']:.1f}, {t['mota']:.1f}" for t in row["tracking"].values())
    print(f"{row['model']:<24}{row['provider'] + ' ' + row['precision']:<16}"
          + "".join(f"{row['step_ms_by_size'][s]:>12.1f}" for s in sizes)
          + f"{row['speedup_vs_cpu_fp32']:>7.2f}{e2e['fps']:>9.1f}{e2e['peak_rss_mb']:>8}  "
          + check, flush=True)

def machine():
    import onnxruntime

    return {"cores": os.cpu_count(), **cpu(), "onnxruntime": onnxruntime.__version__,
            "load_average": os.getloadavg()[0], "python": sys.version.split()[0]}


def cpu():
    """The CPU's name and the instruction sets that decide OpenVINO's precisions (Linux)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return {}
    fields = dict(line.split(":", 1) for line in lines if ":" in line)
    fields = {key.strip(): value.strip() for key, value in fields.items()}
    flags = set(fields.get("flags", "").split())
    return {"cpu": fields.get("model name"),
            "cpu_features": sorted(flags & {"avx2", "avx512f", "avx512_vnni", "avx512_bf16",
                                            "avx512_fp16", "amx_bf16", "amx_int8"})}

if __name__ == "__main__":
    main()
