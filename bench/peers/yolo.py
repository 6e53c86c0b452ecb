"""YOLO11n-pose run from its ONNX export with onnxruntime alone (no torch, no ultralytics).

The graph (see export_yolo.py) takes a 1x3xSxS float RGB image in 0..1 and gives 1x56xA: per
anchor a box (centre x, centre y, width, height in input pixels), the person score (after its
sigmoid), then 17 keypoints as (x, y in input pixels, visibility after its sigmoid). The pre- and
post-processing below follow ultralytics' own predict path: a letterbox padded with grey 114,
a score threshold, class-agnostic NMS at IoU 0.7 keeping at most 300 people, and the letterbox
undone. The threshold defaults to 0.001, as ultralytics' COCO validation uses for AP.
"""
from __future__ import annotations

import cv2
import numpy as np

from .runtime import cpu_session

NUM_KEYPOINTS = 17


def letterbox(image, size):
    """Scale the image to fit size x size keeping its aspect, pad the rest with grey 114 evenly.

    Returns the padded image, the (x, y) scales of the rounded resize, as ultralytics maps
    back by, and the (left, top) padding in pixels.
    """
    height, width = image.shape[:2]
    scale = min(size / height, size / width)
    new_width, new_height = round(width * scale), round(height * scale)
    if (new_width, new_height) != (width, height):
        image = cv2.resize(image, (new_width, new_height), interpolation=cv2.INTER_LINEAR)
    pad_x, pad_y = (size - new_width) / 2, (size - new_height) / 2
    top, bottom = round(pad_y - 0.1), round(pad_y + 0.1)
    left, right = round(pad_x - 0.1), round(pad_x + 0.1)
    padded = cv2.copyMakeBorder(image, top, bottom, left, right, cv2.BORDER_CONSTANT,
                                value=(114, 114, 114))
    return padded, (new_width / width, new_height / height), (left, top)


def box_iou(box, boxes):
    """IoU of one (x1, y1, x2, y2) box with each row of boxes."""
    top_left = np.maximum(box[:2], boxes[:, :2])
    bottom_right = np.minimum(box[2:], boxes[:, 2:])
    intersection = np.prod(np.clip(bottom_right - top_left, 0, None), axis=1)
    area = np.prod(box[2:] - box[:2])
    areas = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
    return intersection / (area + areas - intersection + 1e-9)


def non_max_suppression(boxes, scores, iou_threshold, max_detections):
    """Indices of the boxes kept, best score first (greedy, as torchvision.ops.nms)."""
    order = np.argsort(-scores, kind="stable")
    kept = []
    while order.size and len(kept) < max_detections:
        best = order[0]
        kept.append(best)
        rest = order[1:]
        order = rest[box_iou(boxes[best], boxes[rest]) <= iou_threshold]
    return np.array(kept, dtype=np.int64)


class YoloPose:
    def __init__(self, onnx_path, size=640, score_threshold=0.001, iou_threshold=0.7,
                 max_detections=300, threads=2):
        self.session, self.input_name = cpu_session(onnx_path, threads)
        graph_size = self.session.get_inputs()[0].shape[2:]
        if list(graph_size) != [size, size]:
            raise ValueError(f"{onnx_path} takes {graph_size}, not {size}x{size}")
        self.size = size
        self.score_threshold = score_threshold
        self.iou_threshold = iou_threshold
        self.max_detections = max_detections
        self.name = f"YOLO11n-pose {size}"

    def detect(self, image):
        """People in a BGR image: keypoints (N, 17, 3) float32 [x, y, score] in source pixels
        and person scores (N,), best first."""
        padded, (scale_x, scale_y), (left, top) = letterbox(image, self.size)
        blob = np.ascontiguousarray(padded[:, :, ::-1].transpose(2, 0, 1)[None], np.float32) / 255
        output = self.session.run(None, {self.input_name: blob})[0][0].T  # (anchors, 56)
        output = output[output[:, 4] > self.score_threshold]
        centre, extent = output[:, 0:2], output[:, 2:4]
        boxes = np.concatenate([centre - extent / 2, centre + extent / 2], axis=1)
        kept = non_max_suppression(boxes, output[:, 4], self.iou_threshold, self.max_detections)
        scores = output[kept, 4].astype(np.float32)
        keypoints = output[kept, 5:].reshape(-1, NUM_KEYPOINTS, 3).astype(np.float32)
        keypoints[..., 0] = (keypoints[..., 0] - left) / scale_x
        keypoints[..., 1] = (keypoints[..., 1] - top) / scale_y
        height, width = image.shape[:2]
        np.clip(keypoints[..., 0], 0, width, out=keypoints[..., 0])
        np.clip(keypoints[..., 1], 0, height, out=keypoints[..., 1])
        return keypoints, scores
