"""frames -> network step -> fields -> poses -> tracks: the public tracking API.

    from staf_deploy import Tracker
    for result in Tracker("model.onnx").track(frames):   # frames: BGR arrays or (index, time, BGR)
        for person in result.people:
            print(result.index, person.id, person.keypoints)
"""

import numpy as np

from .appearance import describe, part_keypoints
from .poses import Decoder, DecoderOptions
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
    options, decoder_options: the tracker's and the decoder's thresholds.
    detect_shots: reset the recurrent state at a detected shot change (the tracklets are kept
    for re-identification by looks, unless options.keep_tracks_at_shot_change is False).
    """

    def __init__(self, model=None, provider="auto", precision="auto", height=None,
                 multi_scale=False, options=None, detect_shots=True, threads=0,
                 decoder_options=None):
        if model is None:
            from staf_models import DEFAULT_MODEL
            model = DEFAULT_MODEL
        self.network = NetworkStep(model, provider=provider, precision=precision, height=height,
                                   multi_scale=multi_scale, threads=threads)
        self.card = self.network.card
        skeleton, stride = self.card["skeleton"], self.card["stride"]
        self.decoder = Decoder(skeleton, stride, decoder_options or DecoderOptions())
        self.options = options or TrackerOptions()
        self.poses = PoseTracker(skeleton, self.card["taf_links"], stride, self.options)
        self.appearance_parts = part_keypoints(skeleton)
        self.shots = ShotChangeDetector() if detect_shots else None
        self.shot_changes = 0
        self._clock = None
        self._first_of_shot = True

    def reset(self):
        self.network.reset()
        self.poses.reset()
        self._clock = None
        self._first_of_shot = True
        if self.shots is not None:
            self.shots.reset()

    def track(self, frames, fps=0.0):
        """Yield a FrameResult per frame; frames are BGR arrays or (index, time, BGR) tuples."""
        self.reset()
        for position, item in enumerate(frames):
            index, time, frame = item if isinstance(item, tuple) else \
                (position, position / fps if fps else 0.0, item)
            yield self.track_frame(frame, index, time)

    def shot_change(self):
        """Start a new shot: forget the recurrent state; the tracker keeps or drops its tracklets."""
        self.network.reset()
        self.poses.shot_change()
        self._first_of_shot = True
        self.shot_changes += 1

    def track_frame(self, frame, index=0, time=0.0):
        if self.shots is not None and self.shots.update(frame):
            self.shot_change()
        # The tracker's clock: the frame's time, or frames at its assumed rate where the time
        # does not move on (frames given without times).
        if self._clock is None or time > self._clock:
            self._clock = time
        else:
            self._clock += 1.0 / PoseTracker.ASSUMED_FPS
        fields = self.network(frame)
        # The first frame of a shot has no previous frame for its TAFs to link from.
        tafs = None if self._first_of_shot else fields.tafs
        self._first_of_shot = False
        poses = self.decoder(fields.heatmaps, fields.pafs,
                             reweigh=None if tafs is None else self.poses.transitivity(tafs))
        keypoints = fields.to_source(poses.keypoints)
        # Sub-pixel peaks next to the padding can land a fraction past the frame's edge.
        np.clip(keypoints[..., 0], 0, frame.shape[1] - 1, out=keypoints[..., 0])
        np.clip(keypoints[..., 1], 0, frame.shape[0] - 1, out=keypoints[..., 1])
        looks = describe(frame, keypoints, self.appearance_parts) \
            if self.options.reidentify_by_appearance else None
        tracked = self.poses.step(poses.keypoints, poses.scores, tafs, self._clock, looks)
        # A person too small to start a tracklet and matched to none (id -1) is not reported.
        people = [Person(id=int(i), score=float(s), keypoints=k.astype(np.float32))
                  for i, s, k in zip(tracked.ids, tracked.scores, keypoints) if i >= 0]
        return FrameResult(index=index, time=time, people=people)
