"""The teacher: a top-down cascade of two stronger pose models, to pseudo-label training images.

RTMDet-nano finds person boxes; MoveNet SinglePose Thunder places COCO-17 keypoints in a square
crop of each box grown by a quarter (shared/data/MANIFEST.md, "teachers/"). It is far more
accurate than the shipped networks, and far slower: it labels offline, and `python -m bench
labelled` measures it. It is never shipped nor a runtime dependency (onnxruntime, OpenCV and
NumPy only).
"""

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

DETECTOR_MEAN = np.array([103.53, 116.28, 123.675], np.float32)  # BGR, as mmdet trains it
DETECTOR_STD = np.array([57.375, 57.12, 58.395], np.float32)
DETECTOR_PAD = 114
THUNDER_SIZE = 256


def session(path, threads):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@dataclass
class TeacherOptions:
    detector_size: int = 320  # the detector's square input
    min_box_score: float = 0.1
    box_growth: float = 1.25  # the crop's side: the box's longer side times this


class Teacher:
    """`people(bgr) -> (keypoints (N, 17, 3) [x, y, score] in source pixels, COCO-17 order;
    person scores (N,); boxes (N, 5) x0, y0, x1, y1, box score)`, best first; `detect` gives
    the first two, as bench's peers do."""

    def __init__(self, folder, options=TeacherOptions(), threads=1):
        folder = Path(folder)
        self.detector = session(folder / "rtmdet-nano-person.onnx", threads)
        self.thunder = session(folder / "movenet-thunder.onnx", threads)
        self.options = options
        self.name = f"teacher cascade (RTMDet-nano {options.detector_size}, then Thunder)"

    def boxes(self, image):
        """(N, 5): person boxes in source pixels, with their scores, at least min_box_score."""
        size = self.options.detector_size
        height, width = image.shape[:2]
        scale = size / max(height, width)
        resized = cv2.resize(image, (round(width * scale), round(height * scale)),
                             interpolation=cv2.INTER_LINEAR)
        canvas = np.full((size, size, 3), DETECTOR_PAD, np.float32)
        canvas[:resized.shape[0], :resized.shape[1]] = resized
        blob = ((canvas - DETECTOR_MEAN) / DETECTOR_STD).transpose(2, 0, 1)[None]
        dets, labels = self.detector.run(None, {"input": np.ascontiguousarray(blob)})
        dets = dets[0][(labels[0] == 0) & (dets[0][:, 4] >= self.options.min_box_score)]
        dets = dets.astype(np.float32)
        dets[:, :4] /= scale
        dets[:, [0, 2]] = dets[:, [0, 2]].clip(0, width)
        dets[:, [1, 3]] = dets[:, [1, 3]].clip(0, height)
        return dets[np.argsort(-dets[:, 4], kind="stable")]

    def keypoints_in_box(self, image, box):
        """(17, 3) [x, y, score] of the person in a box, from a square crop around it."""
        x0, y0, x1, y1 = box[:4]
        side = max(x1 - x0, y1 - y0) * self.options.box_growth
        centre_x, centre_y = (x0 + x1) / 2, (y0 + y1) / 2
        scale = THUNDER_SIZE / max(side, 1.0)
        # The crop's pixel (u, v) is the image's (left + u / scale, top + v / scale).
        left, top = centre_x - side / 2, centre_y - side / 2
        matrix = np.array([[scale, 0, -left * scale], [0, scale, -top * scale]], np.float32)
        crop = cv2.warpAffine(image, matrix, (THUNDER_SIZE, THUNDER_SIZE),
                              flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        blob = crop[None, :, :, ::-1].astype(np.int32)
        yxs = self.thunder.run(None, {"input:0": blob})[0][0, 0]
        keypoints = np.empty((17, 3), np.float32)
        keypoints[:, 0] = left + yxs[:, 1] * side
        keypoints[:, 1] = top + yxs[:, 0] * side
        keypoints[:, 2] = yxs[:, 2]
        return keypoints

    def detect(self, image):
        keypoints, scores, _ = self.people(image)
        return keypoints, scores

    def people(self, image, min_keypoints_box=0.0):
        """Every box's person; keypoints (all zero) only in boxes scoring at least
        `min_keypoints_box`, to save Thunder's time on boxes that labelling only masks."""
        boxes = self.boxes(image)
        keypoints = np.zeros((len(boxes), 17, 3), np.float32)
        for n, box in enumerate(boxes):
            if box[4] >= min_keypoints_box:
                keypoints[n] = self.keypoints_in_box(image, box)
        scores = boxes[:, 4] * keypoints[:, :, 2].mean(axis=1)
        order = np.argsort(-scores, kind="stable")
        return keypoints[order], scores[order], boxes[order]


IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


def label_images(teacher, root, paths, min_keypoints_box=0.3, log=print):
    """The teacher's raw output for each image (relative path under `root` -> boxes, keypoints
    and scores as lists), thresholded later, when training reads it; keypoints only in boxes
    scoring at least `min_keypoints_box` (the others can only be masked)."""
    labels = {}
    for number, path in enumerate(paths, start=1):
        image = cv2.imread(str(path))
        if image is None:
            raise ValueError(f"cannot read image {path}")
        keypoints, scores, boxes = teacher.people(image, min_keypoints_box)
        labels[str(Path(path).relative_to(root))] = {
            "boxes": np.round(boxes, 2).tolist(), "keypoints": np.round(keypoints, 3).tolist(),
            "scores": np.round(scores, 4).tolist()}
        if number % 100 == 0 or number == len(paths):
            log(f"teacher: {number}/{len(paths)} images")
    return labels


def main(argv=None):
    """python -m staf_export.teacher --teachers DIR --root DIR --out LABELS.json FOLDER...:
    the teacher's labels of every image under the folders, written once (JSON, paths relative
    to --root)."""
    import argparse
    import json

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--teachers", type=Path, required=True,
                        help="the folder with rtmdet-nano-person.onnx and movenet-thunder.onnx")
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--min-keypoints-box", type=float, default=0.3,
                        help="run Thunder only in boxes scoring this much (default 0.3)")
    args = parser.parse_args(argv)
    paths = sorted(path for folder in args.folders for path in folder.rglob("*")
                   if path.suffix.lower() in IMAGE_SUFFIXES)
    teacher = Teacher(args.teachers, threads=args.threads)
    labels = label_images(teacher, args.root, paths, args.min_keypoints_box)
    document = {"teacher": teacher.name, "options": vars(teacher.options),
                "min_keypoints_box": args.min_keypoints_box, "images": labels}
    partial = args.out.with_suffix(".partial")
    partial.write_text(json.dumps(document))
    partial.replace(args.out)


if __name__ == "__main__":
    main()
