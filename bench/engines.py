"""Speed and memory of each model x engine x precision, side by side in one run.

For every model and every engine (provider, precision) available here:
- step ms at 368 x 496 and 368 x 656: NetworkStep's call (the runtime's own path, bench/common.py's
  step_times), recurrent state fed back, frames of the sample clip; the engines take turns
  step by step, so that a change in the machine's load falls on all of them alike;
- end to end: `staf-track VIDEO -o t.json --model M --provider P --precision Q` as a whole
  process, start-up included, on vtest.avi (768 x 576, default height): fps = frames / wall
  seconds, and the process's peak RSS;
- the accuracy figures of `python -m bench precision`, read from the model card.

    python -m bench engines [--models M.onnx ...] [--max-frames N] [--record]

--record stores step_ms (the 368 x 496 median, which `--precision auto` compares), the step
times at both sizes, the end-to-end fps and peak RSS in each card's measured.engines rows,
with the machine that timed them (timed_on: its CPU and the instruction sets that decide
OpenVINO's precisions): step times from different CPUs do not compare.
"""

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .common import MODELS, VTEST, add_max_frames, add_models, add_record, machine, \
    network_frames, read_card, record_engine_rows, step_times, table
from .precision import engines

TITLE = "Engines and precisions"
SIZES = ((368, 496), (368, 656))
STAF_TRACK = Path(sys.executable).with_name("staf-track")
TIME = "/usr/bin/time"  # GNU time (Debian package "time")


def add_arguments(parser):
    add_models(parser, MODELS)
    add_max_frames(parser, None, "timed steps per engine and size (default: 40) and frames of "
                                 "vtest.avi tracked end to end (default: all)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed steps first")
    add_record(parser, "engines")


def engine_step_times(model, steps, warmup):
    """{engine: {"368x496": median ms, ...}} with the engines taking turns step by step."""
    from staf_deploy.step import NetworkStep

    figures = {engine: {} for engine in engines()}
    for height, width in SIZES:
        networks = [NetworkStep(model, *engine, height=height) for engine in figures]
        times = step_times(networks, network_frames(height, width, warmup + steps), warmup)
        for engine, spent in zip(figures, times):
            figures[engine][f"{height}x{width}"] = round(statistics.median(spent), 1)
    return figures


def end_to_end(model, engine, frames):
    """fps of a whole staf-track process on vtest.avi (start-up included) and its peak RSS in MB."""
    with tempfile.TemporaryDirectory() as folder:
        command = [str(STAF_TRACK), str(VTEST), "-o", str(Path(folder) / "t.json"), "--quiet",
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
    """The engine's row of the card's accuracy check, or None."""
    from staf_deploy.engines import engine_record

    return next((r for r in engine_record(card) if (r["provider"], r["precision"]) == engine),
                None)


def run(args):
    sizes = [f"{h}x{w}" for h, w in SIZES]
    print(f"{'model':<24}{'engine':<16}" + "".join(f"{'ms ' + s:>12}" for s in sizes)
          + f"{'x cpu':>7}{'e2e fps':>9}{'RSS MB':>8}  accuracy check (cam02 / vtest AP, MOTA)")
    rows = []
    for model in args.models:
        times = engine_step_times(model, args.max_frames or 40, args.warmup)
        card = read_card(model)
        reference = times[("cpu", "fp32")][sizes[0]]
        for engine, by_size in times.items():
            row = {"model": Path(model).name, "provider": engine[0], "precision": engine[1],
                   "step_ms": by_size[sizes[0]], "step_ms_by_size": by_size,
                   "speedup_vs_cpu_fp32": round(reference / by_size[sizes[0]], 2),
                   "end_to_end_vtest": end_to_end(model, engine, args.max_frames)}
            checked = accuracy(card, engine)
            row["accuracy_passed"] = checked["passed"] if checked else None
            row["tracking"] = checked["tracking"] if checked else None
            row["field_error"] = checked["field_error"] if checked else None
            rows.append(row)
            print_row(row, sizes)
        if args.record:
            record_engine_rows(Path(model), [
                {"provider": r["provider"], "precision": r["precision"], "step_ms": r["step_ms"],
                 "step_ms_by_size": r["step_ms_by_size"],
                 "end_to_end_vtest_fps": r["end_to_end_vtest"]["fps"],
                 "peak_rss_mb": r["end_to_end_vtest"]["peak_rss_mb"], "timed_on": machine()}
                for r in rows if r["model"] == Path(model).name])
    default = end_to_end(None, ("auto", "auto"), args.max_frames)
    print(f"default (no --model, --provider auto --precision auto): {default['summary']}; "
          f"{default['fps']} fps, peak RSS {default['peak_rss_mb']} MB")
    return {"sizes": sizes, "rows": rows, "default": default}


def print_row(row, sizes):
    e2e = row["end_to_end_vtest"]
    check = "not checked" if row["tracking"] is None else \
        ("passed " if row["accuracy_passed"] else "FAILED ") + " / ".join(
            f"{t['ap']:.1f}, {t['mota']:.1f}" for t in row["tracking"].values())
    print(f"{row['model']:<24}{row['provider'] + ' ' + row['precision']:<16}"
          + "".join(f"{row['step_ms_by_size'][s]:>12.1f}" for s in sizes)
          + f"{row['speedup_vs_cpu_fp32']:>7.2f}{e2e['fps']:>9.1f}{e2e['peak_rss_mb']:>8}  "
          + check, flush=True)


def section(figures, out):
    sizes, rows, default = figures["sizes"], figures["rows"], figures["default"]

    def check(row):
        if row["tracking"] is None:
            return "not checked", ""
        tracking = " / ".join(f"{t['ap']:.1f}, {t['mota']:.1f}, {t['id_switches']}"
                              for t in row["tracking"].values())
        error = row["field_error"]
        fields = ", ".join(f"{error['mean_abs'][n]:.4f} / {error['max_abs'][n]:.2f}"
                           for n in ("heatmaps", "pafs", "tafs"))
        return ("passed " if row["accuracy_passed"] else "**failed** ") + tracking, fields

    return [
        "Each model on each engine available here. Step ms: NetworkStep's call (the runtime's "
        "own IO-binding path), median, recurrent state fed back, the engines taking turns step "
        "by step in one process; the 368 x 496 median is what `--precision auto` ranks. End to "
        "end: `staf-track vtest.avi -o t.json --model M --provider P --precision Q` as a whole "
        f"process, start-up included, {default['frames']} frames, default height (368 x 496 "
        "input): fps = frames / wall seconds, and its peak RSS (GNU time). Accuracy: the "
        "Engine accuracy section's check, as recorded in each card; field error = mean / max "
        "abs against the CPU provider in fp32 (heatmaps, PAFs, TAFs); tracking = AP, MOTA, id "
        "switches against **pseudo-ground-truth** on held-out cam02 / vtest. `--precision "
        "auto` picks only rows that passed.",
        "",
        table(["model", "engine", *[f"step ms {s}" for s in sizes], "x CPU fp32",
               "e2e fps vtest", "peak RSS MB", "accuracy check: cam02 / vtest",
               "field error"],
              [[r["model"], f"{r['provider']} {r['precision']}",
                *[f"{r['step_ms_by_size'][s]:.1f}" for s in sizes],
                f"{r['speedup_vs_cpu_fp32']:.2f}", f"{r['end_to_end_vtest']['fps']:.1f}",
                str(r["end_to_end_vtest"]["peak_rss_mb"]), *check(r)] for r in rows]),
        "",
        f"The default, `staf-track vtest.avi -o t.json` (no options): "
        f"{default['summary'].split('; wrote')[0]}; {default['fps']:.1f} fps as a whole "
        f"process ({default['frames']} frames in {default['wall_s']:.1f} s), peak RSS "
        f"{default['peak_rss_mb']} MB.",
    ]
