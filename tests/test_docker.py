"""The Dockerfile stays in step with the package: what it copies exists, and what it pins covers
the runtime's dependencies and extras. (docker/verify.py goes further, with the registry.)"""

import importlib.util
import re

import pytest
from packaging.requirements import Requirement

from conftest import REPO
from test_packaging import BUILD_FILES, SETUP

tomllib = pytest.importorskip("tomllib")  # Python 3.11 on

spec = importlib.util.spec_from_file_location("docker_verify", REPO / "docker" / "verify.py")
verify = importlib.util.module_from_spec(spec)
spec.loader.exec_module(verify)

STAGES = dict(verify.parse(REPO / "Dockerfile"))
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]


def pins(path):
    """{normalised name: version} of a requirements file of name==version lines."""
    found = {}
    for line in (REPO / path).read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            found[_normal(name)] = version
    return found


def _normal(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def test_both_stages_exist():
    assert set(STAGES) == {"cpu", "gpu"}


@pytest.mark.parametrize("stage", ["cpu", "gpu"])
def test_every_copy_source_exists(stage):
    sources = [source for sources, _ in verify.copies(STAGES[stage]) for source in sources]
    assert sources
    assert [source for source in sources if not (REPO / source).exists()] == []
    # `pip install .` in the image reads these files and folders (tests/test_packaging.py
    # builds the wheel from the same ones).
    needed = BUILD_FILES + list(SETUP["PACKAGE_DIRS"].values())
    assert [path for path in needed if not any(path == source or path.startswith(source + "/")
                                               for source in sources)] == []


@pytest.mark.parametrize("stage, swap", [("cpu", {}), ("gpu", {"onnxruntime": "onnxruntime-gpu"})])
def test_pins_cover_the_runtime_dependencies(stage, swap):
    files = verify.requirement_files(STAGES[stage])
    assert files == [f"docker/runtime-{stage}.txt", "docker/batch.txt"]
    pinned = pins(files[0])
    wanted = [Requirement(text) for text in PROJECT["dependencies"]]
    if stage == "gpu":
        wanted += [Requirement(text) for text in PROJECT["optional-dependencies"]["gpu"]]
    for requirement in wanted:
        name = _normal(swap.get(requirement.name, requirement.name))
        assert name in pinned, f"{name} is a runtime dependency but not pinned in {files[0]}"
        assert requirement.specifier.contains(pinned[name]), f"{name}=={pinned[name]} vs {requirement}"


def test_the_two_stages_pin_the_same_versions():
    cpu, gpu = pins("docker/runtime-cpu.txt"), pins("docker/runtime-gpu.txt")
    assert gpu.pop("onnxruntime-gpu") == cpu.pop("onnxruntime")
    assert gpu == cpu


def test_batch_pins_cover_the_batch_extra():
    pinned = pins("docker/batch.txt")
    for text in PROJECT["optional-dependencies"]["batch"]:
        requirement = Requirement(text)
        assert requirement.specifier.contains(pinned[_normal(requirement.name)])


@pytest.mark.parametrize("stage", ["cpu", "gpu"])
def test_entrypoint_is_a_console_script(stage):
    (entrypoint,) = [argument for instruction, argument in STAGES[stage] if instruction == "ENTRYPOINT"]
    command = entrypoint.strip("[]").split(",")[0].strip().strip('"')
    assert command in PROJECT["scripts"]
