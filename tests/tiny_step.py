"""A tiny STAF step graph for pipeline tests: it plays back given fields, one frame per step.

Its one state, `state_frame`, counts the steps since the state was last zeroed, and picks the
frame of fields to output, so a reset of the recurrent state is visible in what comes out: the
playback starts again from its first frame.
"""

import json

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

import oracle_sequences as oracle
from staf_deploy.skeletons import taf_links


def make_step_graph(path, poses, topology="B", height=368):
    """Write a step graph playing back the exact fields of `poses` (T, N, K, 3), on the oracle
    grid (46 x 82: a 368 x 656 input), with a model card."""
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
    graph = helper.make_graph(
        nodes, "playback",
        [helper.make_tensor_value_info("image", TensorProto.UINT8, [1, "H", "W", 3]),
         helper.make_tensor_value_info("state_frame", TensorProto.FLOAT, [1, 1, "h", "w"])],
        outputs + [helper.make_tensor_value_info("next_state_frame", TensorProto.FLOAT,
                                                 [1, 1, "h", "w"])],
        initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    card = {"format": "staf-step/1", "name": "playback", "model_type": "test", "topology": topology,
            "stride": oracle.STRIDE, "default_height": height, "skeleton": oracle.SKELETON,
            "taf_links": [list(map(int, link)) for link in links],
            "outputs": {name: [1, count, "H/8", "W/8"] for name, count in channels.items()},
            "state": [{"input": "state_frame", "output": "next_state_frame", "shape": [1, 1, "H/8", "W/8"],
                       "dtype": "float32"}]}
    helper.set_model_props(model, {"staf_card": json.dumps(card)})
    onnx.save(model, str(path))
    return path
