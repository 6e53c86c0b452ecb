"""Check the Dockerfile without Docker, as far as that can go.

For each stage (or the ones named with --stage):
1. every COPY source exists in the repository;
2. every package pinned in the requirement files its RUN lines install exists on the registry
   at that version, as a wheel for the image's Python on x86-64 Linux (pip download --no-deps);
3. its install steps, run for real: the COPY'd files are laid out in a scratch folder standing
   in for WORKDIR, and each RUN line is run there by bash, with the stage's ENV and ARG
   defaults, in a fresh venv of --python (the image's Python version) in place of /opt/venv;
4. its ENTRYPOINT, with --help and on two frames of the sample; every console script of
   pyproject.toml with --help (each imports its command's modules: a package missing from
   the install fails there).
Not checked, and cannot be here: the base images, the apt-get lines (skipped and listed), and
the CUDA provider itself (the GPU stage's `--provider auto` falls back to the CPU here).

    python docker/verify.py [--python python3.12] [--stage cpu] [--stage gpu] [--with-batch]
"""

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCKERFILE = REPO / "Dockerfile"
PLATFORMS = ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
             "manylinux2014_x86_64")


def parse(path):
    """[(stage name, [(instruction, argument text)])], continuation lines joined."""
    stages, logical = [], ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not logical and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            logical += line[:-1] + " "
            continue
        logical += line
        instruction, _, argument = logical.partition(" ")
        logical = ""
        instruction = instruction.upper()
        if instruction == "FROM":
            words = argument.split()
            stages.append((words[-1] if "AS" in map(str.upper, words) else words[0], []))
        else:
            stages[-1][1].append((instruction, argument.strip()))
    return stages


def copies(instructions):
    """[(sources, destination)] of the stage's COPY lines (from the build context)."""
    found = []
    for instruction, argument in instructions:
        if instruction == "COPY":
            words = [w for w in shlex.split(argument) if not w.startswith("--")]
            found.append((words[:-1], words[-1]))
    return found


def requirement_files(instructions):
    return [word for instruction, argument in instructions if instruction == "RUN"
            for word in re.findall(r"-r\s+([^\s;&|]+)", argument)]


def check(results, name, ok, detail=""):
    results.append((name, ok))
    print(f"{'ok  ' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}", flush=True)


def check_copies(stage, instructions, results):
    for sources, _ in copies(instructions):
        for source in sources:
            check(results, f"[{stage}] COPY source {source} exists", (REPO / source).exists())


def check_pins(stage, instructions, python_version, results):
    for requirements in requirement_files(instructions):
        with tempfile.TemporaryDirectory() as scratch:
            command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                       "--only-binary=:all:", "--python-version", python_version, "-d", scratch,
                       "-r", str(REPO / requirements)]
            for platform in PLATFORMS:
                command += ["--platform", platform]
            run = subprocess.run(command, capture_output=True, text=True)
            errors = [line for line in run.stderr.splitlines() if line.startswith("ERROR")]
            wheels = sorted(os.listdir(scratch))
        pins = [line.split("#")[0].strip() for line in (REPO / requirements).read_text().splitlines()]
        pins = [pin for pin in pins if pin]
        check(results, f"[{stage}] {requirements}: {len(pins)} pins on the registry as "
              f"cp{python_version.replace('.', '')} x86-64 wheels",
              run.returncode == 0 and len(wheels) == len(pins),
              "; ".join(errors) or ", ".join(wheels))


def run_stage(stage, instructions, python, with_batch, results, scratch):
    workdir, venv = scratch / "workdir", scratch / "venv"
    shims = scratch / "bin"
    shims.mkdir(parents=True)
    interpreter = subprocess.check_output([python, "-c", "import sys; print(sys.executable)"],
                                          text=True).strip()  # through pyenv's shims, if any
    for name in ("python", "python3"):
        (shims / name).symlink_to(interpreter)
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    remapped = {"VIRTUAL_ENV": str(venv), "NUMBA_CACHE_DIR": str(workdir / "numba-cache"),
                "PATH": f"{venv / 'bin'}:{shims}:{os.environ['PATH']}"}
    entrypoint = None
    workdir.mkdir()
    for instruction, argument in instructions:
        if instruction == "ENV":
            name, _, value = argument.partition("=")
            env[name] = remapped.get(name, value)
        elif instruction == "ARG":
            name, _, default = argument.partition("=")
            env[name] = "1" if name == "WITH_BATCH" and with_batch else default
        elif instruction == "COPY":
            words = [w for w in shlex.split(argument) if not w.startswith("--")]
            destination = words[-1]
            for source in words[:-1]:
                target = workdir / destination / Path(source).name if destination.endswith("/") \
                    else workdir / destination
                target.parent.mkdir(parents=True, exist_ok=True)
                if (REPO / source).is_dir():
                    shutil.copytree(REPO / source, target, dirs_exist_ok=True,
                                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
                else:
                    shutil.copy2(REPO / source, target)
        elif instruction == "RUN":
            if argument.startswith("apt-get"):
                print(f"skip [{stage}] RUN {argument[:70]}... (system packages: not checked here)")
                continue
            run = subprocess.run(["bash", "-euo", "pipefail", "-c", argument], cwd=workdir,
                                 env=env, capture_output=True, text=True)
            tail = (run.stderr.strip().splitlines() or [""])[-1]
            check(results, f"[{stage}] RUN {argument[:70]}", run.returncode == 0,
                  "" if run.returncode == 0 else tail)
            if run.returncode != 0:
                return
        elif instruction == "ENTRYPOINT":
            entrypoint = json.loads(argument)
    for extra in (["--help"], ["samples/vtest-walkers.mp4", "-o", str(scratch / "out.json"),
                               "--max-frames", "2", "--quiet"]):
        run = subprocess.run(entrypoint + extra, cwd=workdir, env=env, capture_output=True, text=True)
        check(results, f"[{stage}] ENTRYPOINT {' '.join(entrypoint + extra[:1])} ...",
              run.returncode == 0, (run.stderr.strip().splitlines() or [""])[-1])
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    for script in scripts:
        run = subprocess.run([script, "--help"], cwd=workdir, env=env, capture_output=True,
                             text=True)
        check(results, f"[{stage}] {script} --help", run.returncode == 0,
              (run.stderr.strip().splitlines() or [""])[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", default="python3.12",
                        help="the images' Python, for the venv (default: python3.12)")
    parser.add_argument("--stage", action="append", help="only these stages (default: all)")
    parser.add_argument("--with-batch", action="store_true", help="as --build-arg WITH_BATCH=1")
    args = parser.parse_args()
    try:
        python_version = subprocess.check_output(
            [args.python, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"], text=True,
            stderr=subprocess.DEVNULL).strip()
    except (OSError, subprocess.CalledProcessError):
        raise SystemExit(f"{args.python}: cannot run it; give --python a Python 3.12, the "
                         "images' version") from None
    results = []
    for stage, instructions in parse(DOCKERFILE):
        if args.stage and stage not in args.stage:
            continue
        check_copies(stage, instructions, results)
        check_pins(stage, instructions, python_version, results)
        with tempfile.TemporaryDirectory(prefix=f"staf-docker-{stage}-") as scratch:
            run_stage(stage, instructions, args.python, args.with_batch, results, Path(scratch))
    failed = [name for name, ok in results if not ok]
    print(f"{len(results) - len(failed)} passed, {len(failed)} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
