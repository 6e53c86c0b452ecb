"""Read the pretrained PAF network's frozen TensorFlow GraphDef without TensorFlow.

Every weight of the frozen graph is a `Const` node holding raw little-endian float32; the
protobuf definitions that `tensorboard` ships parse the file.
"""

from pathlib import Path

import numpy as np

DEFAULT_GRAPH = "tfpose_mobilenet_thin_graph_opt.pb"


def read_graph_constants(path):
    """{node name: float32 array in TensorFlow layout} for every float Const of the graph."""
    from tensorboard.compat.proto import graph_pb2, types_pb2

    graph = graph_pb2.GraphDef()
    try:
        graph.ParseFromString(Path(path).read_bytes())
    except Exception as error:  # protobuf raises its own DecodeError
        raise ValueError(f"{path}: not a TensorFlow GraphDef ({error})") from None
    constants = {}
    for node in graph.node:
        if node.op != "Const":
            continue
        tensor = node.attr["value"].tensor
        if tensor.dtype != types_pb2.DT_FLOAT:
            continue
        shape = [dim.size for dim in tensor.tensor_shape.dim]
        if tensor.tensor_content:
            values = np.frombuffer(tensor.tensor_content, dtype="<f4")
        else:
            values = np.array(tensor.float_val, dtype=np.float32)
            if values.size == 1 and np.prod(shape) > 1:
                values = np.full(int(np.prod(shape)), values[0], dtype=np.float32)
        constants[node.name] = values.reshape(shape).astype(np.float32)
    return constants


def conv_weight(tf_weight):
    """TF Conv2D kernel [kh, kw, in, out] -> PyTorch [out, in, kh, kw]."""
    return np.ascontiguousarray(tf_weight.transpose(3, 2, 0, 1))


def depthwise_weight(tf_weight):
    """TF depthwise kernel [kh, kw, channels, 1] -> PyTorch grouped conv [channels, 1, kh, kw]."""
    return np.ascontiguousarray(tf_weight.transpose(2, 3, 0, 1))


def _separable(prefix):
    return {
        "depthwise.weight": depthwise_weight_of(prefix + "_depthwise/depthwise_weights"),
        "pointwise.weight": conv_weight_of(prefix + "_pointwise/weights"),
        "pointwise.bias": prefix + "_pointwise/Conv2D_bn_offset",
    }


def depthwise_weight_of(name):
    return ("depthwise", name)


def conv_weight_of(name):
    return ("conv", name)


def pretrained_names(step):
    """PyTorch parameter name -> TF constant name (tagged with its layout) for `step`.

    Model I takes all six stages. Models II and III take stages 1..`step.first_frame_depth`
    (the first-frame path) and stage `step.recurrent_stage` as their recurrent stage.
    """
    names = {"backbone.conv0.weight": conv_weight_of("MobilenetV1/Conv2d_0/weights"),
             "backbone.conv0.bias": "MobilenetV1/Conv2d_0/Conv2D_bn_offset"}
    for index in range(1, 12):
        for key, value in _separable(f"MobilenetV1/Conv2d_{index}").items():
            names[f"backbone.blocks.{index - 1}.{key}"] = value
    if step.model_type == "I":
        sources = {f"stages.{s - 1}": s for s in range(1, 7)}
    else:
        sources = {"stages.0": 1, "stages.1": step.recurrent_stage}
        sources |= {f"first_frame_stages.{s - 2}": s for s in range(2, step.first_frame_depth + 1)}
    for module, stage in sources.items():
        for branch, tf_branch in (("paf", "L1"), ("heatmap", "L2")):
            for layer in range(5):
                prefix = f"Openpose/MConv_Stage{stage}_{tf_branch}_{layer + 1}"
                for key, value in _separable(prefix).items():
                    names[f"{module}.{branch}.layers.{layer}.{key}"] = value
    return names


def _to_torch_layout(constants, tagged):
    if isinstance(tagged, tuple):
        layout, name = tagged
        convert = depthwise_weight if layout == "depthwise" else conv_weight
        return convert(constants[name])
    return constants[tagged]


def load_pretrained(step, graph_path):
    """Load every tensor of the frozen PAF network into `step` (a network.StafStep).

    Parameters the pretrained network has no counterpart for (the TAF block) keep their
    warm-start initialisation. Model III's PAF branch reads more inputs than the pretrained
    one: the pretrained input channels keep their weights, the extra ones start at zero.
    """
    import torch

    constants = read_graph_constants(graph_path)
    state = step.state_dict()
    for parameter, tagged in pretrained_names(step).items():
        value = torch.from_numpy(_to_torch_layout(constants, tagged))
        target = state[parameter]
        if value.shape != target.shape:
            value = _widen_model3_input(step, parameter, value, target)
        state[parameter] = value
    step.load_state_dict(state)
    return step


def _widen_model3_input(step, parameter, value, target):
    """Pretrained first PAF layer input (L, K, V) -> Model III's (L, V^t, V^{t-1}, R).

    V^{t-1} gets V's depthwise filters, R identity ones (training keeps first-layer depthwise
    filters fixed); the pointwise weights of both start at zero, so the branch starts blind to
    them and training opens them."""
    if step.model_type != "III" or not parameter.startswith("stages.1.paf.layers.0."):
        raise ValueError(f"{parameter}: pretrained shape {tuple(value.shape)} does not fit "
                         f"{tuple(target.shape)}")
    pafs, heatmaps = step.paf_channels, step.heatmap_channels
    features = value.shape[0 if "depthwise" in parameter else 1] - pafs - heatmaps
    widened = target.clone().zero_()
    keep = list(range(pafs)) + list(range(pafs + heatmaps, pafs + heatmaps + features))
    if "depthwise" in parameter:
        widened[:pafs + features] = value[keep]
        widened[pafs + features:pafs + 2 * features] = value[pafs + heatmaps:]
        widened[pafs + 2 * features:, 0, value.shape[2] // 2, value.shape[3] // 2] = 1.0
    else:
        widened[:, :pafs + features] = value[:, keep]
    return widened
