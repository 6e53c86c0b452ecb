"""The onnxruntime session every peer runs in: the CPU provider, `threads` intra-op threads."""

import onnxruntime as ort


def cpu_session(onnx_path, threads):
    """(session, name of its one input)."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
    return session, session.get_inputs()[0].name
