"""Which pretrained stage to reuse as Models II and III's recurrent stage (needs PyTorch).

Each candidate stage 2..6 is fed its own previous output frame after frame on real footage;
the printed figure is the mean absolute difference (x1000) of its heatmaps and PAFs from
Model I's six-stage output on the same frames. The stage that drifts least wins.

    python -m bench.experiments.recurrent_stage --weights graph_opt.pb [--frames 30]

Found: pretrained stage 3 drifts least; it is the recurrent stage of Models II and III
(docs/training/README.md, "Which pretrained stage is the recurrent stage").
"""

import argparse
from pathlib import Path

import cv2
import torch

from bench.common import DATA
from staf_deploy.skeletons import SKELETONS
from staf_export.network import StafStep
from staf_export.weights import load_pretrained


def frames_of(path, count, size):
    capture = cv2.VideoCapture(str(path))
    frames = []
    while len(frames) < count:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(cv2.resize(frame, size, interpolation=cv2.INTER_CUBIC))
    return frames


def run(step, frames):
    state = step.zero_state(frames[0].shape[0] // 8, frames[0].shape[1] // 8)
    outputs = []
    for frame in frames:
        out = step(torch.from_numpy(frame[None]), *state)
        outputs.append((out[0][:, :-1], out[1]))  # keypoint heatmaps (no background), PAFs
        state = list(out[3:])
    return outputs


@torch.no_grad()
def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args()
    skeleton = SKELETONS["COCO-18"]
    clips = {"vtest.avi": frames_of(DATA / "vtest.avi", args.frames, (496, 368)),
             "cam01.mp4": frames_of(DATA / "cam01.mp4", args.frames, (208, 368))}
    reference = load_pretrained(StafStep("I", "B", skeleton).eval(), args.weights)
    print("mean |heatmap| / |PAF| difference to Model I x1000, at frames 1, 5, 9, ...")
    for name, frames in clips.items():
        truth = run(reference, frames)
        for stage in range(2, 7):
            step = load_pretrained(StafStep("II", "B", skeleton, recurrent_stage=stage).eval(),
                                   args.weights)
            errors = [(1000 * float((o[0] - t[0]).abs().mean()),
                       1000 * float((o[1] - t[1]).abs().mean()))
                      for o, t in zip(run(step, frames), truth)]
            print(f"{name:<10} stage {stage}: " +
                  " ".join(f"{k:.1f}/{l:.1f}" for k, l in errors[::4]))


if __name__ == "__main__":
    main()
