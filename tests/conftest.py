import functools
import os
import signal
from pathlib import Path

import pytest

# A test run started in the background of a non-interactive shell, or under nohup, inherits
# SIGINT or SIGHUP ignored, and staf-track rightly leaves an ignored signal ignored; the
# signal tests need them live, here and in the processes they start.
for _number, _handler in ((signal.SIGINT, signal.default_int_handler),
                          (signal.SIGTERM, signal.SIG_DFL),
                          (getattr(signal, "SIGHUP", None), signal.SIG_DFL)):
    if _number is not None and signal.getsignal(_number) is signal.SIG_IGN:
        signal.signal(_number, _handler)

# PyTorch's OpenMP threads spin while they wait for work; on a busy two-core machine that
# spinning starves the thread they wait for, and the torch tests took 5 to 10 times as long
# (and as much CPU). Set before any test module imports torch.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
REFERENCE = REPO.parent / "shared" / "reference"
PAF_WEIGHTS = SHARED_DATA / "tfpose_mobilenet_thin_graph_opt.pb"
SAMPLE = REPO / "samples" / "vtest-walkers.mp4"
FRAME_HW = (364, 650)  # padded to 368 x 656 at height 364: the oracle's 46 x 82 grid
# The step graph exported once per session for each model type, each topology once among them
# (every model type and topology is checked without an export in test_network.py).
EXPORTED_TOPOLOGY = {"I": "A", "II": "B", "III": "C"}


@pytest.fixture(autouse=True)
def no_staf_variables(monkeypatch):
    """Tests, and the processes they start, see none of the user's STAF_* settings; a test
    that needs one sets it."""
    for name in [name for name in os.environ if name.startswith("STAF_")]:
        monkeypatch.delenv(name)


def frames_from(path, count):
    """The first `count` frames of a clip at FRAME_HW."""
    import cv2
    import synthetic_footage as synthetic

    return [cv2.resize(frame, FRAME_HW[::-1], interpolation=cv2.INTER_AREA)
            for frame in synthetic.read_frames(path, count)]


def write_frames(folder, count, name="{:06d}.jpg"):
    """The sample's first `count` frames as images in `folder` (made), each named
    name.format(its number); the folder."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    capture = cv2.VideoCapture(str(SAMPLE))
    for number in range(count):
        cv2.imwrite(str(folder / name.format(number)), capture.read()[1])
    capture.release()
    return folder


def run(*args):
    """staf-track in this process, quiet: its result and its output's lines."""
    from click.testing import CliRunner
    from staf_cli.track import main as staf_track

    result = CliRunner().invoke(staf_track, [str(a) for a in args] + ["--quiet"])
    return result, result.output.strip().splitlines()


@pytest.fixture(scope="session")
def paf_weights():
    if not PAF_WEIGHTS.is_file():
        pytest.skip(f"{PAF_WEIGHTS} not present (see shared/data/MANIFEST.md to fetch it)")
    return PAF_WEIGHTS


@pytest.fixture(scope="session")
def model_one(paf_weights):
    """Model I-B with the pretrained weights: the original network, and the teacher."""
    from staf_export.export import build_step

    return build_step("I", "B", graph_path=paf_weights)


def randomised(module, seed=0):
    """`module` with every parameter random (a step's TAF residual switched on among them)."""
    import torch

    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in module.parameters():
            parameter.copy_(0.1 * torch.randn(parameter.shape, generator=generator))
    return module


@pytest.fixture(scope="session")
def exported_step(tmp_path_factory, paf_weights):
    """exported_step(model type) -> (step, graph path), exported on the first call of the
    session for the export, load-back, averaging and Image Mode tests. Each step is the
    pretrained network with its TAF block random, so that the TAF residual and the state's
    feature memory take part, and with two biases the exporter treats specially: the warm
    start's all zero (it drops it), the residual's last equal to values of a stage's (it shares
    equal values). Cards say "run 0" and carry measured figures (which averaging drops)."""
    torch = pytest.importorskip("torch")
    from staf_export.export import build_step, export_step, model_card

    folder = tmp_path_factory.mktemp("exported")

    @functools.cache
    def exported(model_type):
        topology = EXPORTED_TOPOLOGY[model_type]
        step = build_step(model_type, topology, graph_path=paf_weights)
        randomised(step.taf, seed=list(EXPORTED_TOPOLOGY).index(model_type))
        with torch.no_grad():
            step.taf.warm_start.bias.zero_()
            step.taf.residual.layers[4].pointwise.bias.copy_(
                step.stages[1].paf.layers[4].pointwise.bias[:1].expand(step.taf_channels))
        card = dict(model_card(step, training={"status": "run 0"}),
                    measured={"engines": {"rows": [{"provider": "cpu", "precision": "fp32"}]}})
        return step, export_step(step, folder / f"{model_type}-{topology}.onnx", card)

    return exported
