from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
REFERENCE = REPO.parent / "shared" / "reference"
PAF_WEIGHTS = SHARED_DATA / "tfpose_mobilenet_thin_graph_opt.pb"


@pytest.fixture(scope="session")
def paf_weights():
    if not PAF_WEIGHTS.is_file():
        pytest.skip(f"{PAF_WEIGHTS} not present (see shared/data/MANIFEST.md to fetch it)")
    return PAF_WEIGHTS
