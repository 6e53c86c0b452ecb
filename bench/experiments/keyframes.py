"""Model II with keyframes: how often its state must start afresh, on human labels and on
held-out video (needs PyTorch and pycocotools).

The graph: Model II-B whose first frame runs the pretrained stages 1-5 and whose recurrent
stage is pretrained stage 6, untrained (so a first frame gives Model I's fields), exported
with a keyframe every K frames for each K given (`staf-export --keyframe-every K`).

- Human labels (bench.labelled): each still shown N = 1..8 times, scored at the last showing,
  without keyframes. With a keyframe every K frames, showing N scores as showing
  ((N - 1) mod K) + 1, so these figures give every K's phases.
- Held-out video: the eleven clips of `python -m bench heldout` (bench/heldout.py) at their
  frame rate and at every 2nd frame, against its pseudo-ground-truth (Model I-B at height
  736), the row over all clips.
- Speed: `python -m bench latency --models ...` on the exported graphs (its mean counts the
  keyframes).

    python -m bench.experiments.keyframes --weights graph_opt.pb [--every 3 4 5 6]
        [--models models/staf-I-B-coco18.onnx models/staf-II-B-coco18.onnx] [--out DIR]
"""

import argparse
import tempfile
from pathlib import Path

from bench.common import MODELS
from bench.heldout import GT_HEIGHT, held_out_clips, model_rows
from bench.labelled import load_labelled, pooled_ap_by_showings
from staf_export.export import build_step, export_step, model_card, with_keyframes

SHOWINGS = range(1, 9)


def keyframe_graphs(weights, every, folder):
    """K (None: never) -> the exported graph."""
    step = build_step("II", "B", graph_path=weights, recurrent_stage=6, first_frame_depth=5)
    return {k: export_step(step, Path(folder) / f"II-B-5-6-{'kf%d' % k if k else 'never'}.onnx",
                           with_keyframes(step, model_card(step), k) if k else model_card(step))
            for k in [None, *every]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--every", type=int, nargs="+", default=[3, 4, 5, 6])
    parser.add_argument("--models", type=Path, nargs="*", default=MODELS[:2])
    parser.add_argument("--out", type=Path, help="keep the exported graphs here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        graphs = keyframe_graphs(args.weights, args.every, folder)

        labelled = load_labelled()
        print("AP on human labels (shared/data/labelled, pooled) at the last of N showings, "
              "N = " + ", ".join(map(str, SHOWINGS)))
        for name, path in [("II-B 5-6, no keyframes", graphs[None]), *(
                (m.stem, m) for m in args.models)]:
            figures = pooled_ap_by_showings(labelled, path, SHOWINGS)
            print(f"{name:<40}" + "".join(f"{ap:6.1f}" for ap in figures), flush=True)

        clips = held_out_clips()
        print(f"\nheld-out video, {len(clips)} clips, pseudo-ground-truth Model I-B at height "
              f"{GT_HEIGHT}; AP and MOTA averaged over the clips by frames")
        print(f"{'model':<40}{'every':>6}{'frames':>7}{'AP':>7}{'MOTA':>7}{'IDsw':>6}")
        for name, path in [*((m.stem, m) for m in args.models),
                           *((f"II-B 5-6, keyframe every {k}" if k else "II-B 5-6, no keyframes",
                              graphs[k]) for k in [*args.every, None])]:
            for step in (1, 2):
                row = model_rows(path, clips, step)[-1]
                print(f"{name:<40}{step:>6}{row['frames']:>7}{row['ap']:7.1f}{row['mota']:7.1f}"
                      f"{row['id_switches']:>6}", flush=True)


if __name__ == "__main__":
    main()
