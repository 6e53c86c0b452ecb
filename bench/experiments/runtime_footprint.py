"""Start-up cost of the runtime: wall time and peak RSS of `staf-track --help` and of a 10-frame run.

Each command runs `repeats` times as a fresh process of the given Python (a venv's), timed from
spawn to exit; its peak RSS is the child's own ru_maxrss (os.wait4). Also lists which of the
evaluation-only packages (motmetrics, pandas, scipy) that Python can import at all, and the size
of its site-packages, so an install with and without the `eval` extra can be compared.

    python -m bench.experiments.runtime_footprint --python /path/to/venv/bin/python

Found (docs/footprint.json): with motmetrics and pandas moved to the `eval` extra, a runtime-only
install has 567 MB of site-packages instead of 782, and `staf-track` peaks about 13 MB lower
(414 against 427 MB over 10 frames; 17 against 21 MB for --help) in the same start-up time
(4.8-5.1 s for 10 frames).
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

from bench.common import SAMPLE

EVAL_ONLY = ("motmetrics", "pandas", "scipy")


def measure(command, repeats):
    walls, peaks = [], []
    for _ in range(repeats):
        started = time.perf_counter()
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(process.pid, 0)
        walls.append(time.perf_counter() - started)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"{' '.join(map(str, command))} failed")
        peaks.append(usage.ru_maxrss / 1024)
    return {"wall_s": round(statistics.median(walls), 3), "peak_rss_mb": round(max(peaks), 1)}


def site_packages_mb(python):
    path = subprocess.check_output(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True).strip()
    total = sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file() and not f.is_symlink())
    return round(total / 2**20, 1)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", default=sys.executable)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    track = [str(Path(args.python).parent / "staf-track")]
    importable = subprocess.check_output([args.python, "-c", (
        "import importlib.util as u; "
        f"print(' '.join(n for n in {EVAL_ONLY!r} if u.find_spec(n)))")], text=True).split()
    with tempfile.TemporaryDirectory() as scratch:
        report = {
            "python": args.python,
            "eval_only_packages_installed": importable,
            "site_packages_mb": site_packages_mb(args.python),
            "help": measure(track + ["--help"], args.repeats),
            "ten_frames": measure(track + [str(SAMPLE), "-o", os.path.join(scratch, "t.json"),
                                           "--max-frames", "10", "--quiet"], args.repeats),
        }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
