"""What pip installs: the wheel holds every module of the source packages, and its console
scripts run from a fresh virtual environment with that wheel installed, the README's staf-eval
paths (--gt, --coco) and a staf-track run included."""

import json
import os
import runpy
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from fnmatch import fnmatch
from pathlib import Path

import pytest

from conftest import REPO, write_frames

tomllib = pytest.importorskip("tomllib")  # Python 3.11 on

SETUP = runpy.run_path(str(REPO / "setup.py"))
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
# What the build reads: setup.py, pyproject.toml and the files it names, the package folders.
BUILD_FILES = ["setup.py", "pyproject.toml", PROJECT["readme"], *PROJECT["license-files"]]


def source_files():
    """{path in the wheel: path in the repository} of every module and package-data file of
    the source packages."""
    found = {}
    for package, folder in SETUP["PACKAGE_DIRS"].items():
        patterns = ["*.py", *SETUP["PACKAGE_DATA"].get(package, [])]
        for path in sorted((REPO / folder).rglob("*")):
            relative = path.relative_to(REPO / folder)
            if "__pycache__" not in relative.parts and any(fnmatch(path.name, p) for p in patterns):
                found[f"{package}/{relative.as_posix()}"] = path
    return found


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The wheel, built as `pip install .` builds it, from a copy of what the build reads (so
    that no build output lands in the working tree)."""
    scratch = tmp_path_factory.mktemp("wheel")
    source = scratch / "source"
    for name in BUILD_FILES:
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, source / name)
    for folder in SETUP["PACKAGE_DIRS"].values():
        shutil.copytree(REPO / folder, source / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
         "--wheel-dir", str(scratch), str(source)], capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr
    (path,) = scratch.glob("staf-*.whl")
    return path


def test_the_wheel_holds_every_module_of_the_source_packages(wheel):
    expected = source_files()
    assert "staf_deploy/evaluation/__init__.py" in expected  # a subpackage
    assert "staf_models/staf-I-B-coco18.onnx" in expected  # package data
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        missing = sorted(set(expected) - names)
        assert missing == []
        changed = [name for name, path in expected.items()
                   if archive.read(name) != path.read_bytes()]
    assert changed == []


@pytest.fixture(scope="module")
def wheel_venv(wheel, tmp_path_factory):
    """A fresh virtual environment with the wheel installed and without its dependencies,
    which it finds in this environment's site-packages (a .pth line adds them after its own,
    and the .pth files there, an editable install's among them, are not run); its bin folder
    and the environment variables to run its console scripts with."""
    folder = tmp_path_factory.mktemp("venv")
    venv.create(folder, with_pip=False)
    python = folder / "bin" / "python"
    purelib = subprocess.check_output(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], text=True)
    here = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    Path(purelib.strip(), "dependencies.pth").write_text("\n".join(sorted(here)) + "\n")
    installed = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
         "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True, timeout=600)
    assert installed.returncode == 0, installed.stderr
    env = {name: value for name, value in os.environ.items() if name != "PYTHONPATH"}
    return folder / "bin", env


def run_installed(wheel_venv, cwd, command, *arguments):
    """A console script of the wheel's venv, run from `cwd` (not the working tree)."""
    bin_folder, env = wheel_venv
    return subprocess.run([bin_folder / command, *map(str, arguments)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_installed_packages_come_from_the_wheel(wheel_venv, tmp_path):
    bin_folder, env = wheel_venv
    packages = subprocess.run(
        [bin_folder / "python", "-c",
         "import json, staf_cli, staf_deploy, staf_deploy.evaluation, staf_export, staf_models\n"
         "print(json.dumps([m.__file__ for m in (staf_cli, staf_deploy, staf_deploy.evaluation,"
         " staf_export, staf_models)]))"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert packages.returncode == 0, packages.stderr
    site_packages = bin_folder.parent.resolve()
    for path in json.loads(packages.stdout):
        assert Path(path).resolve().is_relative_to(site_packages), path


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(PROJECT["scripts"]))
def test_every_console_script_runs_from_the_wheel(wheel_venv, tmp_path, script):
    result = run_installed(wheel_venv, tmp_path, script, "--help")
    assert result.returncode == 0, result.stderr
    assert "Usage:" in result.stdout


@pytest.mark.slow
def test_staf_eval_gt_scores_what_the_installed_staf_track_writes(wheel_venv, tmp_path):
    """The README's PoseTrack pair: a folder of frames tracked, then scored with --gt."""
    frames = write_frames(tmp_path / "000001_mpii_walkers", 3)
    pred = tmp_path / "pred.json"
    tracked = run_installed(wheel_venv, tmp_path, "staf-track", frames, "-o", pred,
                            "--format", "posetrack18", "--provider", "cpu", "--quiet")
    assert tracked.returncode == 0, tracked.stderr
    assert "3 frames" in tracked.stderr
    scored = run_installed(wheel_venv, tmp_path, "staf-eval", "--gt", pred, "--pred", pred)
    assert scored.returncode == 0, scored.stderr
    total_ap = [line for line in scored.stdout.splitlines() if "AP" in line]
    assert total_ap and "100.0" in total_ap[-1]


@pytest.mark.slow
def test_staf_eval_coco_runs_from_the_wheel(wheel_venv, tmp_path):
    from test_coco_evaluation import _person17

    from staf_deploy.coco import KEYPOINTS

    keypoints = _person17().ravel().tolist()
    gt, results = tmp_path / "gt.json", tmp_path / "results.json"
    gt.write_text(json.dumps({
        "images": [{"id": 7, "file_name": "a.jpg", "width": 400, "height": 400}],
        "annotations": [{"id": 1, "image_id": 7, "category_id": 1, "iscrowd": 0, "area": 2e4,
                         "keypoints": keypoints, "bbox": [100.0, 100.0, 100.0, 200.0]}],
        "categories": [{"id": 1, "name": "person", "keypoints": KEYPOINTS}]}))
    results.write_text(json.dumps([{"file_name": "a.jpg", "category_id": 1, "score": 0.9,
                                    "keypoints": keypoints}]))
    scored = run_installed(wheel_venv, tmp_path, "staf-eval", "--coco", gt, "--pred", results)
    assert scored.returncode == 0, scored.stderr
    assert [line.split()[-1] for line in scored.stdout.splitlines() if line.startswith("AP ")] \
        == ["100.0"]
