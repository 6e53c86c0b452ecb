"""The --render overlay video: skeletons and track ids drawn over the input frames."""

import colorsys
import os
import struct

import cv2

from .atomic import AtomicOutput, CommitsOnExit, OutputError

_GOLDEN_RATIO_CONJUGATE = 0.618033988749895


def track_colour(track_id):
    """A BGR colour for a track id: stable, and far from the colours of nearby ids."""
    # Stepping the hue by the golden ratio spreads consecutive ids around the colour wheel.
    hue = (int(track_id) * _GOLDEN_RATIO_CONJUGATE) % 1.0
    red, green, blue = colorsys.hsv_to_rgb(hue, 0.9, 1.0)
    return (round(blue * 255), round(green * 255), round(red * 255))


class OverlayWriter(CommitsOnExit):
    """Writes frames with each person's skeleton drawn over them to an mp4 (mp4v), atomically;
    a person interpolated between processed frames (--stride) is drawn thinner.

    cv2.VideoWriter reports no write errors, so finish() reads the video back: one that is cut
    short or unreadable (a full disk) raises OutputError and is discarded.
    """

    def __init__(self, path, fps, width, height, skeleton):
        self._output = AtomicOutput(path)
        self._frames = 0
        self._size = (int(width), int(height))
        self._limbs = [tuple(limb) for limb in skeleton["limbs"]]
        self._keypoint_count = len(skeleton["keypoints"])
        self._thickness = max(2, round(min(width, height) / 300))
        self._writer = cv2.VideoWriter(
            self._output.temp_path, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), self._size)
        if not self._writer.isOpened():
            self._output.discard()
            raise OutputError(f"cannot write {self._output.shown}: OpenCV cannot open an mp4v "
                              f"video writer at {fps} fps, {width}x{height}")

    def write(self, frame_bgr, frame_result):
        if self._state != "open":
            raise ValueError("write() on a closed OverlayWriter")
        height, width = frame_bgr.shape[:2]
        # cv2.VideoWriter silently drops frames of the wrong size.
        if (width, height) != self._size:
            raise ValueError(f"frame is {width}x{height}, the overlay video is {self._size[0]}x{self._size[1]}")
        canvas = frame_bgr.copy()
        for person in frame_result.people:
            self._draw_person(canvas, person)
        self._writer.write(canvas)
        self._frames += 1

    def _draw_person(self, canvas, person):
        keypoints = person.keypoints
        if keypoints.shape != (self._keypoint_count, 3):
            raise ValueError(f"person {person.id} has keypoints of shape {keypoints.shape}, "
                             f"the skeleton wants ({self._keypoint_count}, 3)")
        colour = track_colour(person.id)
        thickness = max(1, self._thickness // 2) if person.interpolated else self._thickness
        points = [(round(float(x)), round(float(y))) for x, y, _ in keypoints]
        found = keypoints[:, 2] > 0
        for a, b in self._limbs:
            if found[a] and found[b]:
                cv2.line(canvas, points[a], points[b], colour, thickness, cv2.LINE_AA)
        for point, is_found in zip(points, found):
            if is_found:
                cv2.circle(canvas, point, thickness + 1, colour, -1, cv2.LINE_AA)
        if found.any():
            self._draw_label(canvas, str(person.id), person.bbox, colour)

    def _draw_label(self, canvas, text, bbox, colour):
        x, y, width, _ = bbox
        scale = self._thickness / 4
        (text_width, text_height), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, self._thickness)
        # Centred just above the bbox, kept inside the frame.
        left = int(min(max(x + (width - text_width) / 2, 0), self._size[0] - text_width))
        bottom = int(min(max(y - 2 * self._thickness, text_height), self._size[1]))
        for ink, weight in (((0, 0, 0), self._thickness + 2), (colour, self._thickness)):
            cv2.putText(canvas, text, (left, bottom), cv2.FONT_HERSHEY_SIMPLEX, scale, ink, weight, cv2.LINE_AA)

    def _finish(self):
        self._writer.release()
        with self._output.writing():
            complete = _complete_mp4(self._output.temp_path)
        written = _frame_count(self._output.temp_path) if complete else 0
        if not complete or written != self._frames:
            problem = f"has {written} of its {self._frames} frames" if complete else "is unreadable"
            raise OutputError(f"cannot write {self._output.shown}: the video written {problem} "
                              "(is the disk full?)")

    def _release(self):
        self._writer.release()


def _complete_mp4(path):
    """Whether the file is a sequence of whole MP4 boxes that includes the index ("moov").

    Checked before OpenCV opens it, so that a truncated file fails quietly, not with FFmpeg's
    "moov atom not found" on stderr.
    """
    size, position, boxes = os.path.getsize(path), 0, set()
    with open(path, "rb") as file:
        while position + 8 <= size:
            file.seek(position)
            length, kind = struct.unpack(">I4s", file.read(8))
            if length == 1:  # a 64-bit size follows the type
                length = struct.unpack(">Q", file.read(8))[0]
            elif length == 0:  # the box runs to the end of the file
                length = size - position
            if length < 8:
                return False
            boxes.add(kind)
            position += length
    return position == size and b"moov" in boxes


def _frame_count(path):
    capture = cv2.VideoCapture(path)
    try:
        return int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
    finally:
        capture.release()
