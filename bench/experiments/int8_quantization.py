"""Post-training int8 of Model I's step graph with NNCF, run on OpenVINO: speed and field error.

Quantizes the fp32 step graph three ways (NNCF's ONNX backend, per-channel symmetric weights,
fast bias correction), each with calibration feeds from clips the checks do not use: cam01.mp4
(100 frames, the fp32 model's own recurrent state fed back) and the shared stills (each from a
zero state, twice):
- all: every convolution int8 (NNCF's PERFORMANCE preset);
- careful: the sensitive layers in fp32 (the first convolution, each stage branch's last
  layer, the whole TAF block and so the recurrent state), the rest int8, MIXED preset
  (asymmetric activations);
- backbone: only the MobileNet backbone int8 (its first convolution excepted), MIXED preset.
Then, over FRAMES frames each of vtest.avi and held-out cam02.mp4, the int8 graphs and the fp32
graph on OpenVINO take turns step by step: step ms (median) and the mean and max absolute
heatmap and PAF error against onnxruntime's CPU provider in fp32, each on its own state.

    pip install nncf   # not a dependency of the project: only this experiment needs it
    python -m bench.experiments.int8_quantization [models/staf-I-B-coco18.onnx] [--json F]

Found (docs/int8_quantization.json, on a CPU without AMX): the variants that gain speed wreck
the fields, and the careful one keeps them but gains little, so no int8 step graph ships and
`--precision int8` is refused with one line saying so.
"""

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import DATA, MODELS
from staf_deploy.card import FIELD_NAMES
from staf_deploy.step import NetworkStep, network_image, zero_state
from staf_deploy.video import open_video

MODEL = MODELS[0]
CALIBRATION_CLIP, CALIBRATION_FRAMES = DATA / "cam01.mp4", 100
CHECK_CLIPS = [DATA / "vtest.avi", DATA / "cam02.mp4"]
FRAMES = 25
WARMUP = 3
VARIANTS = ("all", "careful", "backbone")


def calibration_feeds(model):
    """Network inputs (image and fp32 state) of the calibration frames, as the runtime makes them."""
    step = NetworkStep(model, "cpu", "fp32")
    card = step.card
    sequences = [[frame for _, _, frame in open_video(CALIBRATION_CLIP).frames(
        max_frames=CALIBRATION_FRAMES)]]
    stills = sorted(DATA.glob("*.jpg")) + sorted(DATA.glob("*.png"))
    sequences += [[cv2.imread(str(path))] * 2 for path in stills]
    feeds = []
    for frames in sequences:
        state = None
        for frame in frames:
            image, _, _ = network_image(frame, card.default_height, card.stride)
            if state is None:
                state = zero_state(card, (image.shape[1] // card.stride,
                                          image.shape[2] // card.stride))
            feed = {"image": image, **{spec.input: value
                                       for spec, value in zip(card.state, state)}}
            state = step.session.run(None, feed)[len(FIELD_NAMES):]
            feeds.append(feed)
    return feeds, card


def fold_constant_slices(model):
    """Slices of initializers (the TAF block's shares of one weight) become initializers:
    NNCF finds a convolution's weight only as an initializer."""
    from onnx import numpy_helper

    graph = model.graph
    constants = {tensor.name: tensor for tensor in graph.initializer}
    kept = []
    for node in graph.node:
        if node.op_type != "Slice" or not all(name in constants for name in node.input if name):
            kept.append(node)
            continue
        data, starts, ends = (numpy_helper.to_array(constants[name]) for name in node.input[:3])
        axes = numpy_helper.to_array(constants[node.input[3]]) \
            if len(node.input) > 3 and node.input[3] else range(len(starts))
        index = [slice(None)] * data.ndim
        for axis, start, end in zip(axes, starts, ends):
            index[int(axis)] = slice(int(start), int(end))
        tensor = numpy_helper.from_array(np.ascontiguousarray(data[tuple(index)]), node.output[0])
        graph.initializer.append(tensor)
        constants[tensor.name] = tensor
    del graph.node[:]
    graph.node.extend(kept)
    return model


def kept_in_fp32(model, card, variant):
    """Names of the nodes a variant leaves in fp32."""
    nodes = list(model.graph.node)
    weights = {tensor.name: tensor for tensor in model.graph.initializer}
    convolutions = [node for node in nodes if node.op_type == "Conv"]
    first = convolutions[0].name
    if variant == "all":
        return []
    if variant == "backbone":
        # The backbone ends where its feature maps are concatenated for the first stage.
        end = next(i for i, node in enumerate(nodes) if node.op_type == "Concat")
        return [first] + [node.name for node in nodes[end:]]
    skeleton = card.skeleton
    branch_outputs = {len(skeleton.keypoints) + 1, 2 * len(skeleton.paf_channels)}
    last_layers = [node.name for node in convolutions if node.input[1] in weights
                   and weights[node.input[1]].dims[0] in branch_outputs]
    taf_block = next(i for i, node in enumerate(nodes) if "heatmaps" in node.output) + 1
    return [first] + last_layers + [node.name for node in nodes[taf_block:]]


def quantize(model_path, variant, feeds, card, out):
    import logging

    import nncf
    import onnx

    nncf.set_log_level(logging.ERROR)
    model = onnx.shape_inference.infer_shapes(fold_constant_slices(onnx.load(model_path)))
    preset = nncf.QuantizationPreset.PERFORMANCE if variant == "all" \
        else nncf.QuantizationPreset.MIXED
    start = time.perf_counter()
    quantized = nncf.quantize(model, nncf.Dataset(feeds), subset_size=len(feeds), preset=preset,
                              ignored_scope=nncf.IgnoredScope(
                                  names=kept_in_fp32(model, card, variant), validate=False),
                              fast_bias_correction=True)
    onnx.save(quantized, out)
    return time.perf_counter() - start


def compare(model_path, graphs):
    """Per clip and graph: step ms and field error against the CPU provider in fp32."""
    figures = {}
    for clip in CHECK_CLIPS:
        frames = [frame for _, _, frame in open_video(clip).frames(max_frames=FRAMES)]
        reference = NetworkStep(model_path, "cpu", "fp32")
        steps = {name: NetworkStep(path, "openvino", "fp32") for name, path in graphs.items()}
        times = {name: [] for name in steps}
        errors = {name: {field: [] for field in FIELD_NAMES[:2]} for name in steps}
        for frame in frames:
            expected = reference(frame)
            for name, step in steps.items():
                start = time.perf_counter()
                got = step(frame)
                times[name].append(1000 * (time.perf_counter() - start))
                for field in errors[name]:
                    errors[name][field].append(np.abs(getattr(got, field) - getattr(expected, field)))
        figures[clip.name] = {name: {
            "step_ms": round(statistics.median(times[name][WARMUP:]), 1),
            **{f"{field}_mean_abs": round(float(np.mean([e.mean() for e in errors[name][field]])), 4)
               for field in errors[name]},
            **{f"{field}_max_abs": round(float(max(e.max() for e in errors[name][field])), 3)
               for field in errors[name]}} for name in steps}
    return figures


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", type=Path, default=MODEL)
    parser.add_argument("--json", type=Path, help="also save the figures here")
    args = parser.parse_args()
    try:
        import nncf  # noqa: F401
    except ImportError:
        raise SystemExit("this experiment needs NNCF: pip install nncf")
    feeds, card = calibration_feeds(args.model)
    print(f"{len(feeds)} calibration feeds ({CALIBRATION_CLIP.name}, stills)", flush=True)
    with tempfile.TemporaryDirectory() as folder:
        graphs = {"fp32": args.model}
        seconds = {}
        for variant in VARIANTS:
            graphs[f"int8 {variant}"] = Path(folder) / f"{variant}.onnx"
            seconds[variant] = round(quantize(args.model, variant, feeds, card,
                                              graphs[f"int8 {variant}"]), 1)
            print(f"quantized ({variant}) in {seconds[variant]} s", flush=True)
        figures = compare(args.model, graphs)
    print(f"{'clip':<12}{'graph (openvino)':<20}{'step ms':>9}{'x fp32':>8}"
          f"{'heatmap mean/max':>20}{'PAF mean/max':>18}")
    for clip, rows in figures.items():
        for name, row in rows.items():
            print(f"{clip:<12}{name:<20}{row['step_ms']:>9.1f}"
                  f"{rows['fp32']['step_ms'] / row['step_ms']:>8.2f}"
                  f"{row['heatmaps_mean_abs']:>12.4f}/{row['heatmaps_max_abs']:<7.3f}"
                  f"{row['pafs_mean_abs']:>10.4f}/{row['pafs_max_abs']:<7.3f}")
    if args.json:
        args.json.write_text(json.dumps({"model": args.model.name, "frames": FRAMES,
                                         "quantize_seconds": seconds, "clips": figures}, indent=2))


if __name__ == "__main__":
    main()
