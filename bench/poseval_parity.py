"""staf-eval against the official evaluator: Total AP, MOTA, MOTP, precision, recall per case.

    python -m bench.poseval_parity [--seeds 0 1 2] [--tracked] [--json F]

For each generated fixture case (tests/poseval_fixtures.py) and seed: poseval (the unmodified
copy in ../shared/reference/poseval), staf-eval with its default rules, and staf-eval
--corrected, with the largest difference between poseval and staf-eval over every per-joint
and group figure. With --tracked, also staf-track's posetrack18 output on the sample clip
(Model II-B, the default) scored against itself and against Model I's output on the same clip.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from staf_deploy.evaluation import Rules, evaluate
from tests import poseval_fixtures as fixtures

from .common import REPO, SAMPLE

METRICS = ("ap", "mota", "motp", "precision", "recall")
LABELS = {"ap": "AP", "mota": "MOTA", "motp": "MOTP", "precision": "Prec", "recall": "Rec"}


def compare(label, gt, pred, work):
    reference = fixtures.run_poseval(gt, pred, work / "poseval")
    default = fixtures.staf_figures(evaluate(gt, pred))
    corrected = fixtures.staf_figures(evaluate(gt, pred, rules=Rules.CORRECTED))
    worst = 0.0
    for part in ("joints", "groups"):
        for metric in METRICS:
            expected, got = reference[part][metric], default[part][metric]
            if not np.array_equal(np.isnan(expected), np.isnan(got)):
                worst = float("inf")
            known = ~np.isnan(expected)
            worst = max(worst, float(np.abs(expected[known] - got[known]).max(initial=0)))
    return {"case": label,
            **{f"{metric}_{source}": float(figures["joints"][metric][-1])
               for metric in METRICS
               for source, figures in (("poseval", reference), ("default", default),
                                       ("corrected", corrected))},
            "largest_difference": worst}


def tracked_cases(work):
    from click.testing import CliRunner
    from staf_cli.track import main as staf_track

    outputs = {}
    for model in ("staf-II-B-coco18", "staf-I-B-coco18"):
        folder = work / model
        folder.mkdir()
        result = CliRunner().invoke(staf_track, [
            str(SAMPLE), "-o", str(folder / "vtest-walkers.json"), "--format", "posetrack18",
            "--model", str(REPO / "models" / f"{model}.onnx"), "--quiet"])
        if result.exit_code != 0:
            raise SystemExit(result.output)
        outputs[model] = folder
    yield "staf-track II-B vs itself", outputs["staf-II-B-coco18"], outputs["staf-II-B-coco18"]
    yield "staf-track II-B vs I-B", outputs["staf-I-B-coco18"], outputs["staf-II-B-coco18"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tracked", action="store_true",
                        help="also staf-track's output on the sample clip (a minute or two)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if not fixtures.poseval_available():
        raise SystemExit(f"the reference poseval is not at {fixtures.POSEVAL_ROOT}")
    rows = []
    with tempfile.TemporaryDirectory() as temporary:
        work = Path(temporary)
        for case in fixtures.CASES:
            for seed in args.seeds:
                folder = work / f"{case}-{seed}"
                gt, pred = fixtures.write_case(folder, case, seed)
                rows.append(compare(f"{case} seed {seed}", gt, pred, folder))
        if args.tracked:
            for index, (label, gt, pred) in enumerate(tracked_cases(work)):
                rows.append(compare(label, gt, pred, work / f"tracked-{index}"))
    print("Each cell: poseval / staf-eval / staf-eval --corrected (Total, %); "
          "max diff: largest |poseval - staf-eval| over every per-joint and group figure.")
    print("| case | " + " | ".join(LABELS[metric] for metric in METRICS) + " | max diff |")
    print("|---" * (len(METRICS) + 2) + "|")
    for row in rows:
        cells = [" / ".join(f"{row[f'{metric}_{source}']:.1f}"
                            for source in ("poseval", "default", "corrected")) for metric in METRICS]
        print(f"| {row['case']} | " + " | ".join(cells) + f" | {row['largest_difference']:.2g} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
