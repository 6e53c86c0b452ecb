"""MoveNet MultiPose (Lightning, Apache-2.0) run from ../shared/data/peers/movenet-multipose.onnx.

The graph takes a 1xHxWx3 int32 RGB image in 0..255, H and W multiples of 32, and gives 1x6x56:
six people, each 17 keypoints as (y, x, score) normalised to the input, then a box (ymin, xmin,
ymax, xmax) and the person score. As the model's card describes (it recommends 256 for the
larger side; the issue's figures used 480), the image is scaled so that its larger side is
`size`, keeping its aspect, and padded (right and bottom, black) up to multiples of 32. All
six slots are returned with their scores: the model finds at most six.
"""
from __future__ import annotations

import cv2
import numpy as np

from .runtime import cpu_session

NUM_KEYPOINTS = 17


class MoveNetMultiPose:
    def __init__(self, onnx_path, size=480, threads=2):
        if size % 32:
            raise ValueError(f"MoveNet needs a size that is a multiple of 32, not {size}")
        self.session, self.input_name = cpu_session(onnx_path, threads)
        self.size = size
        self.name = f"MoveNet MultiPose {size}"

    def detect(self, image):
        """People in a BGR image: keypoints (N, 17, 3) float32 [x, y, score] in source pixels
        and person scores (N,), best first."""
        height, width = image.shape[:2]
        scale = self.size / max(height, width)
        new_width, new_height = round(width * scale), round(height * scale)
        input_height, input_width = -(-new_height // 32) * 32, -(-new_width // 32) * 32
        blob = np.zeros((1, input_height, input_width, 3), np.int32)
        blob[0, :new_height, :new_width] = cv2.resize(
            image, (new_width, new_height), interpolation=cv2.INTER_LINEAR)[:, :, ::-1]
        people = self.session.run(None, {self.input_name: blob})[0][0]  # (6, 56)
        people = people[np.argsort(-people[:, 55], kind="stable")]
        normalised = people[:, :51].reshape(-1, NUM_KEYPOINTS, 3)
        keypoints = np.empty_like(normalised, dtype=np.float32)
        keypoints[..., 0] = normalised[..., 1] * input_width / scale
        keypoints[..., 1] = normalised[..., 0] * input_height / scale
        keypoints[..., 2] = normalised[..., 2]
        np.clip(keypoints[..., 0], 0, width, out=keypoints[..., 0])
        np.clip(keypoints[..., 1], 0, height, out=keypoints[..., 1])
        return keypoints, people[:, 55].astype(np.float32)
