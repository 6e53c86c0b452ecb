"""Where OpenVINO bf16 error comes from in a recurrent model: one step's rounding, its build-up
through the state, or the engine's first inference.

First, OpenVINO's first inference at a new input size against its second on the same input
(fp32 and bf16): for graphs with an If node (Models II, III) the first is wrong, which is why
NetworkStep throws it away. Then, after such a discarded run, each model runs FRAMES frames of
the sample clip three ways: onnxruntime's CPU provider in fp32 (the reference); OpenVINO bf16
on its own state (what a user gets); and OpenVINO bf16 fed the reference's fp32 state at every
step (so only that one step's error is left). Printed per frame: max abs heatmap and PAF error
of each bf16 run against fp32. Last, the sign of the error: over BIAS_FRAMES frames of vtest,
the mean of bf16 minus fp32 where fp32's keypoint heatmaps exceed 0.1, and the same for PAF
magnitudes (a negative figure: bf16 shrinks the fields, so weak people fall under the
decoder's threshold).

Found: OpenVINO's first inference at a new input size is wrong for the graphs with an If node
(Models II and III: heatmap error about 0.8 against the CPU provider, exact from the second run
on), so NetworkStep throws that run away. What is left of bf16's error is signed: bf16 shrinks
the heatmaps and PAFs, which is how the cards' failed bf16 rows lose people (the weak ones fall
under the decoder's threshold).

    python -m bench.experiments.bf16_drift [MODEL.onnx ...] [--frames 12]
"""

import argparse
from pathlib import Path

import numpy as np

from bench.common import MODELS, VTEST, network_frames
from bench.experiments.session_step import run_step
from staf_deploy.step import NetworkStep, zero_state
from staf_deploy.video import open_video

BIAS_FRAMES = 40


def max_errors(fields, reference):
    return [round(float(np.abs(got - expected).max()), 3)
            for got, expected in zip(fields, reference)]


def first_inference(model, frame):
    """Max field errors against the CPU provider of OpenVINO's first and second inference."""
    reference = NetworkStep(model, provider="cpu", precision="fp32")
    state = zero_state(reference.card, (frame.shape[0] // 8, frame.shape[1] // 8))
    expected, _ = run_step(reference.session, reference.card, frame, state)
    figures = {}
    for precision in ("fp32", "bf16"):
        network = NetworkStep(model, provider="openvino", precision=precision)
        runs = [run_step(network.session, network.card, frame, state)[0] for _ in range(2)]
        figures[precision] = [max_errors(fields, expected) for fields in runs]
    return figures


def drift(model, frames):
    reference = NetworkStep(model, provider="cpu", precision="fp32")
    bf16 = NetworkStep(model, provider="openvino", precision="bf16")
    card = reference.card
    grid = (frames[0].shape[0] // 8, frames[0].shape[1] // 8)
    state_fp32 = state_own = zero_state(card, grid)
    run_step(bf16.session, card, frames[0], state_own)  # the first inference, thrown away
    rows = []
    for frame in frames:
        fields_fp32, next_fp32 = run_step(reference.session, card, frame, state_fp32)
        fields_own, state_own = run_step(bf16.session, card, frame, state_own)
        fields_fed, _ = run_step(bf16.session, card, frame, state_fp32)
        state_fp32 = next_fp32
        rows.append([float(np.abs(got[i] - fields_fp32[i]).max())
                     for got in (fields_own, fields_fed) for i in (0, 1)])
    return rows


def bias(model):
    """Mean signed bf16 - fp32 error where fp32's keypoint heatmaps / PAF magnitudes > 0.1."""
    reference = NetworkStep(model, provider="cpu", precision="fp32")
    bf16 = NetworkStep(model, provider="openvino", precision="bf16")
    keypoints = len(reference.card.skeleton.keypoints)
    heatmaps, pafs = [], []
    for _, _, frame in open_video(VTEST).frames(max_frames=BIAS_FRAMES):
        expected, got = reference(frame), bf16(frame)
        fp32, low = expected.heatmaps[:keypoints], got.heatmaps[:keypoints]
        heatmaps.append(float((low - fp32)[fp32 > 0.1].mean()))
        strong = np.abs(expected.pafs) > 0.1
        pafs.append(float((np.abs(got.pafs) - np.abs(expected.pafs))[strong].mean()))
    return float(np.mean(heatmaps)), float(np.mean(pafs))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path, default=MODELS)
    parser.add_argument("--frames", type=int, default=12)
    args = parser.parse_args()
    frames = network_frames(368, 496, args.frames)
    for model in args.models:
        for precision, (first, second) in first_inference(model, frames[0]).items():
            print(f"{model.name}: OpenVINO {precision}, max abs error of heatmaps, PAFs, TAFs "
                  f"against the CPU provider: first inference {first}, second {second}")
        print(f"{model.name}: max abs error against fp32; own state: heatmaps, PAFs | "
              "fed fp32 state: heatmaps, PAFs")
        for index, row in enumerate(drift(model, frames)):
            print(f"  frame {index:>2}  {row[0]:.3f} {row[1]:.3f} | {row[2]:.3f} {row[3]:.3f}")
        heatmap_bias, paf_bias = bias(model)
        print(f"{model.name}: bf16 - fp32 over {BIAS_FRAMES} vtest frames where fp32 > 0.1: "
              f"heatmaps {heatmap_bias:+.4f}, PAF magnitudes {paf_bias:+.4f}")


if __name__ == "__main__":
    main()
