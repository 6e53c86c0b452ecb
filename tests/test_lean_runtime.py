"""The runtime works without staf-eval's extra (motmetrics, pandas), and staf-eval says what is missing.

Each test runs a fresh Python whose imports of motmetrics and pandas fail, as in an install
without the `eval` extra, whatever this environment has installed.
"""

import json
import subprocess
import sys

from conftest import REPO, SAMPLE
from test_evaluation import posetrack18, predictions_for, two_people_three_frames


BLOCK_EVAL_EXTRA = """
import importlib.abc, sys

class BlockEvalExtra(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in ("motmetrics", "pandas"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, BlockEvalExtra())
"""


def run_without_eval_extra(code, *args):
    return subprocess.run([sys.executable, "-c", BLOCK_EVAL_EXTRA + code, *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=REPO)


def test_the_block_works():
    result = run_without_eval_extra("import pandas")
    assert result.returncode != 0 and "No module named 'pandas'" in result.stderr


def test_staf_deploy_and_staf_track_need_neither_motmetrics_nor_pandas(tmp_path):
    out = tmp_path / "tracks.json"
    result = run_without_eval_extra(
        "import staf_deploy; from staf_deploy import Tracker\n"
        "from staf_cli.track import main\n"
        "main(sys.argv[1:])", SAMPLE, "-o", out, "--max-frames", 3, "--quiet")
    assert result.returncode == 0, result.stderr
    assert [frame["index"] for frame in json.loads(out.read_text())["frames"]] == [0, 1, 2]


def test_a_staf_track_run_imports_nothing_of_the_evaluator(tmp_path):
    result = subprocess.run(
        [sys.executable, "-c",
         "import sys\n"
         "from staf_cli.track import main\n"
         "main(sys.argv[1:], standalone_mode=False)\n"
         "print(sorted(name for name in sys.modules if name.partition('.')[0] in "
         "('motmetrics', 'pandas') or name.startswith('staf_deploy.evaluation')))",
         *map(str, (SAMPLE, "-o", tmp_path / "tracks.json", "--max-frames", 2, "--quiet"))],
        capture_output=True, text=True, timeout=300, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1] == "[]"


def test_staf_eval_says_how_to_install_the_extra(tmp_path):
    gt, pred = tmp_path / "gt.json", tmp_path / "pred.json"
    scene = two_people_three_frames()
    gt.write_text(json.dumps(posetrack18(scene["seq"])))
    pred.write_text(json.dumps(posetrack18(predictions_for(scene)["seq"])))
    staf_eval = "from staf_cli.evaluate import main\nmain(sys.argv[1:])"

    result = run_without_eval_extra(staf_eval, "--gt", gt, "--pred", pred)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'staf[eval]'" in lines[0], result.stderr

    result = run_without_eval_extra(staf_eval, "--gt", gt, "--pred", pred, "--no-tracking")
    assert result.returncode == 0, result.stderr
    assert "Total" in result.stdout
