"""How deep a first frame Models II and III need, and which pretrained stage can recur after it
(needs PyTorch and pycocotools).

On the human labels (bench.labelled), each still shown 1, 2, 4, 8 and 16 times as a video
standing still, scored at the last showing:
- the pretrained network cut after S = 1..6 stages (Model I at S = 6): what a first frame of
  that depth gives;
- untrained Model II graphs (pretrained stages only), first frame depth D with stage R
  recurrent: the shipped structure (D 1, R 3), D 2 with R 3, D 4 with R 5, D 5 with R 6;
- any trained graphs given with --models, the same way.

    python -m bench.experiments.first_frame_depth --weights graph_opt.pb [--models M.onnx ...]

Found (docs/training/README.md, "Model II: a deep first frame"): the pretrained network
reaches Model I's AP at five stages (32.5, six: 32.4; three: 27.3); a stage-1 first frame with
pretrained stage 3 recurrent scores 23.1 and falls to 9.5 at 16 showings, and no untrained
structure holds its first frame's AP over 16 showings.
"""

import argparse
import tempfile
from pathlib import Path

from bench.labelled import load_labelled, pooled_ap_by_showings
from staf_export.export import build_step, export_step, model_card

SHOWINGS = (1, 2, 4, 8, 16)
UNTRAINED = ((1, 3), (2, 3), (4, 5), (5, 6))  # (first frame depth, recurrent stage)


def pretrained_graphs(weights, folder):
    """name -> graph path of each untrained structure."""
    graphs = {}
    for stages in range(1, 7):
        step = build_step("I", "B", graph_path=weights)
        step.stages = step.stages[:stages]
        graphs[f"pretrained network, {stages} stages"] = export_step(
            step, folder / f"I-{stages}.onnx", model_card(step))
    for depth, stage in UNTRAINED:
        step = build_step("II", "B", graph_path=weights, recurrent_stage=stage,
                          first_frame_depth=depth)
        graphs[f"Model II untrained, first frame stages 1-{depth}, stage {stage} recurrent"] = \
            export_step(step, folder / f"II-{depth}-{stage}.onnx", model_card(step))
    return graphs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--models", nargs="*", default=[], type=Path)
    args = parser.parse_args()
    labelled = load_labelled()
    print("AP on human labels (shared/data/labelled, pooled) at the last of N showings of each "
          "still: " + ", ".join(f"N = {n}" for n in SHOWINGS))
    with tempfile.TemporaryDirectory() as folder:
        graphs = pretrained_graphs(args.weights, Path(folder))
        graphs |= {path.stem: path for path in args.models}
        for name, path in graphs.items():
            figures = pooled_ap_by_showings(labelled, path, SHOWINGS)
            print(f"{name:<72}" + "".join(f"{ap:6.1f}" for ap in figures), flush=True)


if __name__ == "__main__":
    main()
