"""Every benchmark section in one run, written up whole in docs/BENCHMARKS.md.

    python -m bench all                       # every section, into docs/
    python -m bench all --sections latency e2e   # rerun these, keep the others' figures
    python -m bench all --max-frames 10 --models models/staf-I-B-coco18.onnx --out /tmp/b
                                              # a smoke run of every section
    python -m bench all --record              # also store the figures in the model cards

Each section runs with the defaults of `python -m bench NAME` (with --max-frames, --models and
--record passed to the sections that take them); its figures, the date, the machine and the
command go into benchmarks.json, its plots next to BENCHMARKS.md. Each section of the report is headed
with when, on what CPU and by which command it ran. A section that cannot run here (live
without ffmpeg) keeps its previous figures, if any, under its own date.
"""

import argparse
import json
import os
import shlex
import time
from pathlib import Path

from staf_deploy.atomic import write_atomically

from .common import REPO, machine, machine_line
from .sections import SECTIONS, section_module, section_parser

FORMAT = "bench/2"


def main(argv):
    parser = argparse.ArgumentParser(prog="python -m bench all", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sections", nargs="+", choices=list(SECTIONS), metavar="NAME",
                        help=f"run only these ({', '.join(SECTIONS)}) and keep the others' "
                             "figures from the report's benchmarks.json")
    parser.add_argument("--out", type=Path, default=REPO / "docs",
                        help="folder of BENCHMARKS.md, benchmarks.json and the plots "
                             "(default: docs/)")
    parser.add_argument("--max-frames", type=int,
                        help="passed to every section that takes it (a smoke run)")
    parser.add_argument("--models", nargs="+", type=Path,
                        help="passed to every section that takes it")
    parser.add_argument("--record", action="store_true",
                        help="passed to every section that takes it: store the figures in each "
                             "model's card (models/*.onnx), where `--precision auto` reads them")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    previous = earlier_report(args.out / "benchmarks.json")
    report = {"format": FORMAT, "sections": {}}
    host = machine()
    print(f"machine: {machine_line(host)}")
    for name in SECTIONS:
        if args.sections and name not in args.sections:
            if name in previous:
                report["sections"][name] = previous[name]
            continue
        entry = run_section(name, args, host)
        if entry is None and name in previous:
            entry = previous[name]
        if entry is not None:
            report["sections"][name] = entry
        # Saved as each section ends: after a failure, --sections reruns only what is left.
        write_atomically(args.out / "benchmarks.json", json.dumps(report, indent=2) + "\n")
    # And once more at the end, with the sections kept from before that follow the last run.
    write_atomically(args.out / "benchmarks.json", json.dumps(report, indent=2) + "\n")
    write_atomically(args.out / "BENCHMARKS.md", markdown(report, args.out))
    print(f"\nwrote {args.out / 'BENCHMARKS.md'}, its plots and benchmarks.json")


def earlier_report(path):
    """The sections of the report already at `path`, where it is this tool's."""
    if not path.is_file():
        return {}
    report = json.loads(path.read_text())
    return report["sections"] if report.get("format") == FORMAT else {}


def run_section(name, args, host):
    """Run one section as `python -m bench NAME` with the shared options it takes; its entry
    for benchmarks.json, or None where it cannot run here."""
    try:
        module = section_module(name)
    except (ImportError, SystemExit) as why:
        print(f"\n== {name}: not run: {why}")
        return None
    why = getattr(module, "unavailable", lambda: None)()
    if why:
        print(f"\n== {name}: not run here: {why}")
        return None
    parser = section_parser(name, module)
    argv = []
    if args.max_frames and "--max-frames" in parser._option_string_actions:
        argv += ["--max-frames", str(args.max_frames)]
    if args.models and "--models" in parser._option_string_actions:
        argv += ["--models", *map(str, args.models)]
    if args.record and "--record" in parser._option_string_actions:
        argv += ["--record"]
    command = shlex.join(["python", "-m", "bench", name, *argv])
    print(f"\n== {command}", flush=True)
    load_before, start = os.getloadavg()[0], time.perf_counter()
    figures = module.run(parser.parse_args(argv))
    return {"title": module.TITLE, "command": command, "date": time.strftime("%Y-%m-%d"),
            "machine": host, "minutes": round((time.perf_counter() - start) / 60, 1),
            "load_before": round(load_before, 1), "smoke_run": args.max_frames is not None,
            "figures": figures}


def markdown(report, out):
    parts = [
        "# Benchmarks",
        "",
        "Written whole by `python -m bench all`. Each section says when it ran, on which CPU "
        "(and the instruction sets that decide the engines' precisions), by which command, "
        "how long it took and the one-minute load average as it started: a load above what "
        "the benchmark itself uses means other work shared the cores, and times are inflated. "
        "`python -m bench all --sections NAME` reruns some sections and keeps the others; "
        "every figure is also in `benchmarks.json`.",
    ]
    for name, entry in report["sections"].items():
        host = entry["machine"]
        module = section_module(name)
        parts += [
            "", f"## {entry['title']}", "",
            f"*{entry['date']}, {machine_line(host)}; Python {host['python']}, onnxruntime "
            f"{host['onnxruntime']}, numpy {host['numpy']}, OpenCV {host['opencv']}, Numba "
            f"{host['numba']}. `{entry['command']}`: {entry['minutes']:g} min, load "
            f"{entry['load_before']:g} at the start.*",
            "",
        ]
        if entry["smoke_run"]:
            parts += ["**A smoke run: too few frames or models for these figures to mean "
                      "much.**", ""]
        parts += module.section(entry["figures"], out)
    return "\n".join(parts) + "\n"
