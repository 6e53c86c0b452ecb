"""Tiny STAF step graphs for the runtime's tests, in a few ONNX nodes each.

`make_step_graph` plays back given fields, one frame per step. Its one state, `state_frame`,
counts the steps since the state was last zeroed, and picks the frame of fields to output, so
a reset of the recurrent state is visible in what comes out: the playback starts again from
its first frame.

`zero_step_graph` outputs zero fields in a given card's shapes and passes its state through,
with that card or whatever card text a test gives it.
"""

import json

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

import oracle_sequences as oracle
from staf_deploy.card import CARD_KEY
from staf_deploy.skeletons import taf_links


def save_step_graph(path, nodes, initializers, state_inputs, outputs, card_text):
    """Write a graph of `nodes` with the step's inputs (the image, then `state_inputs`),
    `outputs` and `card_text` as its model card."""
    image = helper.make_tensor_value_info("image", TensorProto.UINT8, [1, "H", "W", 3])
    graph = helper.make_graph(nodes, "tiny-step", [image] + state_inputs, outputs, initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    helper.set_model_props(model, {CARD_KEY: card_text})
    onnx.save(model, str(path))
    return path


def make_step_graph(path, poses, topology="B", height=368, keyframe_every=None):
    """Write a step graph playing back the exact fields of `poses` (T, N, K, 3), on the oracle
    grid (46 x 82: a 368 x 656 input), with a model card (with keyframe_every, if given)."""
    links = taf_links(oracle.SKELETON, topology)
    fields = list(oracle.sequence_fields(poses, links))
    nodes, initializers = [], []
    # The state is a grid (the runtime keeps a state only while its grid matches the frame's),
    # every cell holding the count.
    nodes += [helper.make_node("ReduceMax", ["state_frame", "all_axes"], ["frame_float"], keepdims=0),
              helper.make_node("Reshape", ["frame_float", "one_element"], ["frame_vector"]),
              helper.make_node("Min", ["frame_vector", "last_frame"], ["clamped"]),
              helper.make_node("Cast", ["clamped"], ["frame_index"], to=TensorProto.INT64),
              helper.make_node("Add", ["state_frame", "one"], ["next_state_frame"])]
    initializers += [numpy_helper.from_array(np.array([len(fields) - 1], np.float32), "last_frame"),
                     numpy_helper.from_array(np.array([0, 1, 2, 3], np.int64), "all_axes"),
                     numpy_helper.from_array(np.array([1], np.int64), "one_element"),
                     numpy_helper.from_array(np.array([1.0], np.float32), "one")]
    outputs, channels = [], {}
    for position, name in enumerate(("heatmaps", "pafs", "tafs")):
        stacked = np.stack([frame[position] for frame in fields])[:, None].astype(np.float16)
        initializers.append(numpy_helper.from_array(stacked, f"{name}_all"))
        nodes += [helper.make_node("Gather", [f"{name}_all", "frame_index"], [f"{name}_half"], axis=0),
                  helper.make_node("Squeeze", [f"{name}_half", "zero"], [f"{name}_one"]),
                  helper.make_node("Cast", [f"{name}_one"], [name], to=TensorProto.FLOAT)]
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(stacked.shape[1:])))
        channels[name] = int(stacked.shape[2])
    initializers.append(numpy_helper.from_array(np.array([0], np.int64), "zero"))
    state_grid = [1, 1, "h", "w"]
    card = {"format": "staf-step/1", "name": "playback", "model_type": "test", "topology": topology,
            "stride": oracle.STRIDE, "default_height": height, "skeleton": oracle.SKELETON,
            "taf_links": [list(map(int, link)) for link in links],
            "outputs": {name: [1, count, "H/8", "W/8"] for name, count in channels.items()},
            "state": [{"input": "state_frame", "output": "next_state_frame", "shape": [1, 1, "H/8", "W/8"],
                       "dtype": "float32"}]}
    if keyframe_every is not None:
        card["keyframe_every"] = keyframe_every
    return save_step_graph(
        path, nodes, initializers,
        [helper.make_tensor_value_info("state_frame", TensorProto.FLOAT, state_grid)],
        outputs + [helper.make_tensor_value_info("next_state_frame", TensorProto.FLOAT, state_grid)],
        json.dumps(card))


def zero_step_graph(path, card, card_text=None, heatmap_channels=None, state_channels=None):
    """Write a step graph of zero fields from the image pooled to the stride grid, the state
    passed through, with `card_text` as its card (`card` itself unless given). Its channel
    counts and state are `card`'s, unless given: then it outputs `heatmap_channels` heatmaps, or
    hands back `state_channels` channels of its first state (fewer than it took)."""
    stride = card["stride"]
    channels = {name: shape[1] for name, shape in card["outputs"].items()}
    if heatmap_channels is not None:
        channels["heatmaps"] = heatmap_channels
    nodes = [helper.make_node("Cast", ["image"], ["float_image"], to=TensorProto.FLOAT),
             helper.make_node("Transpose", ["float_image"], ["planes"], perm=[0, 3, 1, 2]),
             helper.make_node("AveragePool", ["planes"], ["pooled"],
                              kernel_shape=[stride, stride], strides=[stride, stride])]
    initializers, inputs, outputs = [], [], []
    for name in ("heatmaps", "pafs", "tafs"):
        initializers.append(helper.make_tensor(f"{name}_weights", TensorProto.FLOAT,
                                               [channels[name], 3, 1, 1],
                                               [0.0] * channels[name] * 3))
        nodes.append(helper.make_node("Conv", ["pooled", f"{name}_weights"], [name]))
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, None))
    for number, spec in enumerate(card["state"]):
        dims = [f"{d}" if isinstance(d, str) else d for d in spec["shape"]]
        inputs.append(helper.make_tensor_value_info(spec["input"], TensorProto.FLOAT, dims))
        if number == 0 and state_channels is not None:
            initializers.append(helper.make_tensor("keep", TensorProto.INT64, [1],
                                                   [state_channels]))
            initializers.append(helper.make_tensor("zero", TensorProto.INT64, [1], [0]))
            initializers.append(helper.make_tensor("axis", TensorProto.INT64, [1], [1]))
            nodes.append(helper.make_node("Slice", [spec["input"], "zero", "keep", "axis"],
                                          [spec["output"]]))
        else:
            nodes.append(helper.make_node("Identity", [spec["input"]], [spec["output"]]))
        outputs.append(helper.make_tensor_value_info(spec["output"], TensorProto.FLOAT, None))
    return save_step_graph(path, nodes, initializers, inputs, outputs,
                           json.dumps(card) if card_text is None else card_text)
