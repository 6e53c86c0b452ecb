"""Every benchmark in one invocation, on this machine, written up in docs/BENCHMARKS.md.

Runs, one after the other: bench/step_latency.py (network step alone), bench/end_to_end.py
(staf-track's pipeline and its split), bench/decoder_scaling.py's measure over 1 to 40 people,
bench/framerate.py (accuracy against frame rate, STAF against two baselines) and
bench/memory.py (peak RSS of a 1,000-frame run). Each prints its figures as it goes; at the end
docs/BENCHMARKS.md (tables), docs/*.png (plots) and docs/benchmarks.json (every figure) are
written. Every number in them comes from this run.

    python bench/run_all.py            # the full run, about 15 minutes on 2 cores
    python bench/run_all.py --quick    # a few frames of each, into /tmp/staf-benchmarks-quick
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(REPO))
import end_to_end  # noqa: E402
import framerate  # noqa: E402
import memory  # noqa: E402
from decoder_scaling import measure as measure_decoder  # noqa: E402
from staf_models import DEFAULT_MODEL  # noqa: E402

MODELS = [REPO / "models" / f"staf-{m}-B-coco18.onnx" for m in ("I", "II", "III")]
VIDEO = REPO.parent / "shared" / "data" / "vtest.avi"
PEOPLE = (1, 2, 5, 10, 15, 20, 25, 30, 35, 40)
FULL = {"step_steps": 40, "step_warmup": 5, "e2e_frames": 150, "e2e_warmup": 5,
        "decoder_frames": 60, "decoder_warmup": 10, "memory_frames": 1000, "memory_every": 100}
QUICK = {"step_steps": 5, "step_warmup": 2, "e2e_frames": 20, "e2e_warmup": 3,
         "decoder_frames": 10, "decoder_warmup": 3, "memory_frames": 300, "memory_every": 100}
PART_LABELS = {"decode": "video decode", "network": "network step",
               "decoder_tracker": "decoder + tracker", "other": "other"}


def machine():
    with open("/proc/cpuinfo") as cpuinfo:
        cpu = next((line.split(":", 1)[1].strip() for line in cpuinfo
                    if line.startswith("model name")), platform.processor())
    with open("/proc/meminfo") as meminfo:
        memory_kib = next(int(line.split()[1]) for line in meminfo if line.startswith("MemTotal"))
    import cv2
    import numba
    import onnxruntime

    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": round(memory_kib / 2**20, 1),
            "os": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "onnxruntime": onnxruntime.__version__,
            "opencv": cv2.__version__, "numba": numba.__version__}


def step_latency(models, settings):
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "step_latency.json"
        subprocess.run([sys.executable, str(BENCH / "step_latency.py"), *map(str, models),
                        "--steps", str(settings["step_steps"]),
                        "--warmup", str(settings["step_warmup"]), "--json", str(out)],
                       check=True)
        return json.loads(out.read_text())


def decoder_scaling(settings):
    rows = [measure_decoder(n, settings["decoder_frames"], settings["decoder_warmup"], "B")
            for n in PEOPLE]
    print(f"decoder + tracker on oracle fields (46 x 82 grid, topology B), "
          f"{settings['decoder_frames']} timed frames after {settings['decoder_warmup']}")
    print(f"{'people':>6}{'decoded':>9}{'tracked':>9}{'median ms':>11}{'p90 ms':>9}")
    for row in rows:
        print(f"{row['people']:>6}{row['decoded_people_mean']:>9.1f}"
              f"{row['tracked_people_mean']:>9.1f}{row['ms_median']:>11.2f}{row['ms_p90']:>9.2f}")
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=MODELS,
                        help="models for step latency and end to end (default: the shipped three)")
    parser.add_argument("--framerate-models", nargs="+", type=Path,
                        default=[framerate.GT_MODEL, DEFAULT_MODEL],
                        help="models tested against frame rate (default: Model I, the default)")
    parser.add_argument("--gt-model", type=Path, default=framerate.GT_MODEL,
                        help="model whose tracks are the pseudo-ground-truth")
    parser.add_argument("--memory-model", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--height", type=int, default=368, help="network input height")
    parser.add_argument("--quick", action="store_true", help="a smoke run: a few frames each")
    parser.add_argument("--out", type=Path, default=None,
                        help="where the report goes (default: docs/, or "
                             "/tmp/staf-benchmarks-quick with --quick)")
    args = parser.parse_args()
    out = args.out or (Path("/tmp/staf-benchmarks-quick") if args.quick else REPO / "docs")
    out.mkdir(parents=True, exist_ok=True)
    settings = dict(QUICK if args.quick else FULL, quick=args.quick, height=args.height)

    figures = {"machine": machine(), "settings": settings, "sections": {}}
    print("machine: " + ", ".join(f"{key} {value}" for key, value in figures["machine"].items()))
    sections = [
        ("step_latency", lambda: step_latency(args.models, settings)),
        ("end_to_end", lambda: end_to_end.run(args.models, VIDEO, settings["e2e_frames"],
                                              settings["e2e_warmup"], args.height)),
        ("decoder_scaling", lambda: decoder_scaling(settings)),
        ("framerate", lambda: framerate.run(args.framerate_models, args.gt_model, args.height,
                                            framerate.clips_for(args.quick))),
        ("memory", lambda: memory.run(args.memory_model, VIDEO, settings["memory_frames"],
                                      settings["memory_every"])),
    ]
    started = time.perf_counter()
    for name, section in sections:
        print(f"\n== {name}", flush=True)
        load_before, start = os.getloadavg()[0], time.perf_counter()
        figures[name] = section()
        figures["sections"][name] = {"seconds": time.perf_counter() - start,
                                     "load_before": load_before,
                                     "load_after": os.getloadavg()[0]}
    figures["total_seconds"] = time.perf_counter() - started

    import report

    report.write(figures, out)
    print(f"\nwrote {out / 'BENCHMARKS.md'}, its plots and benchmarks.json in "
          f"{figures['total_seconds'] / 60:.1f} minutes")


if __name__ == "__main__":
    main()
