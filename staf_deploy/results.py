"""The one result type everywhere: what the tracker says about one frame."""

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Person:
    id: int
    score: float
    keypoints: np.ndarray  # (K, 3): x, y, confidence in source-frame pixels; all 0 where missing
    # True on a frame the network did not run on (TrackOptions.stride): the keypoints are
    # interpolated between the processed frames either side.
    interpolated: bool = False

    @property
    def bbox(self):
        """[x, y, w, h] around the detected keypoints, in source-frame pixels."""
        found = self.keypoints[self.keypoints[:, 2] > 0]
        if len(found) == 0:
            return [0.0, 0.0, 0.0, 0.0]
        x0, y0 = found[:, 0].min(), found[:, 1].min()
        x1, y1 = found[:, 0].max(), found[:, 1].max()
        return [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]


@dataclass
class FrameResult:
    index: int  # frame number in the video, counting from 0
    time: float  # seconds from the start of the video
    people: list = field(default_factory=list)  # list[Person]: the tracked people reported
    wall_time: float | None = None  # Unix seconds when a live frame was captured; None for files
    # Every person the decoder found, tracked or not (a staf_deploy.poses.Poses: keypoints
    # (N, K, 3) float32 in source-frame pixels, scores (N,)); people are those of them given an id.
    detections: object = None
    # Seconds each stage took on this frame: "network", "decode", "track", and "appearance"
    # where appearances were computed.
    timings: dict = field(default_factory=dict)
    # False on a frame skipped by TrackOptions.stride: its people are interpolated, its
    # detections are those people, and it has no timings.
    network_ran: bool = True
