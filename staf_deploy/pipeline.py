"""frames -> network step -> fields -> poses -> tracks: the public tracking API.

    from staf_deploy import Tracker
    for result in Tracker("model.onnx").track(frames):   # frames: BGR arrays or (index, time, BGR)
        for person in result.people:
            print(result.index, person.id, person.keypoints)
"""

from dataclasses import replace

import numpy as np

from .results import FrameResult, Person
from .step import NetworkStep
from .tracks import PoseTracker, TrackerOptions
from .video import ShotChangeDetector


class Tracker:
    """Tracks everyone's pose through a video with one STAF step model.

    model: path of a STAF step graph (default: the shipped Model I-B).
    provider, precision: the engine (staf_deploy.engines); "auto" takes the fastest one that
    passed its accuracy check in the model card and is installed here.
    height: network input height (default: the model card's); multi_scale also runs 2x and
    0.5x that height and averages the fields (the paper's MS: 736, 368, 184).
    detect_shots: reset the recurrent state and the tracklets at a detected shot change.
    """

    def __init__(self, model=None, provider="auto", precision="auto", height=None,
                 multi_scale=False, options=None, detect_shots=True, threads=0):
        if model is None:
            from staf_models import DEFAULT_MODEL
            model = DEFAULT_MODEL
        self.network = NetworkStep(model, provider=provider, precision=precision, height=height,
                                   multi_scale=multi_scale, threads=threads)
        self.card = self.network.card
        self.options = replace(options or TrackerOptions(), stride=self.card["stride"])
        self.poses = PoseTracker(self.card["skeleton"], self.card["taf_links"], self.options)
        self.shots = ShotChangeDetector() if detect_shots else None
        self.shot_changes = 0

    def reset(self):
        self.network.reset()
        self.poses.reset()
        if self.shots is not None:
            self.shots.reset()

    def track(self, frames, fps=0.0):
        """Yield a FrameResult per frame; frames are BGR arrays or (index, time, BGR) tuples."""
        self.reset()
        for position, item in enumerate(frames):
            index, time, frame = item if isinstance(item, tuple) else \
                (position, position / fps if fps else 0.0, item)
            yield self.track_frame(frame, index, time)

    def track_frame(self, frame, index=0, time=0.0):
        if self.shots is not None and self.shots.update(frame):
            self.network.reset()
            self.poses.reset()
            self.shot_changes += 1
        fields = self.network(frame)
        tracked = self.poses.step(fields.heatmaps, fields.pafs, fields.tafs)
        keypoints = fields.to_source(tracked.keypoints)
        # Sub-pixel peaks next to the padding can land a fraction past the frame's edge.
        np.clip(keypoints[..., 0], 0, frame.shape[1] - 1, out=keypoints[..., 0])
        np.clip(keypoints[..., 1], 0, frame.shape[0] - 1, out=keypoints[..., 1])
        # A person too small to start a tracklet and matched to none (id -1) is not reported.
        people = [Person(id=int(i), score=float(s), keypoints=k.astype(np.float32))
                  for i, s, k in zip(tracked.ids, tracked.scores, keypoints) if i >= 0]
        return FrameResult(index=index, time=time, people=people)
