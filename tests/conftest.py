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

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
REFERENCE = REPO.parent / "shared" / "reference"
PAF_WEIGHTS = SHARED_DATA / "tfpose_mobilenet_thin_graph_opt.pb"


@pytest.fixture(scope="session")
def paf_weights():
    if not PAF_WEIGHTS.is_file():
        pytest.skip(f"{PAF_WEIGHTS} not present (see shared/data/MANIFEST.md to fetch it)")
    return PAF_WEIGHTS
