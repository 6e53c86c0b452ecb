"""frames -> network step -> fields -> poses -> tracks: the public tracking API.

    from staf_deploy import Tracker, TrackOptions
    for result in Tracker(TrackOptions(model="model.onnx")).track(frames):  # BGR arrays or
        for person in result.people:                                      # (index, time, BGR)
            print(result.index, person.id, person.keypoints)
"""

import time as clock
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .appearance import describe, part_keypoints
from .interpolation import interpolated_frame
from .poses import Decoder, DecoderOptions, Poses
from .results import FrameResult, Person
from .step import NetworkStep
from .tracks import Detections, PoseTracker, TrackerOptions
from .video import ASSUMED_FPS, ShotChangeDetector

# --stride auto: the largest stride that still runs the network on about this many frames a
# second of video, and never one over MAX_AUTO_STRIDE.
AUTO_PROCESSED_FPS = 10.0
MAX_AUTO_STRIDE = 4


@dataclass(frozen=True)
class TrackOptions:
    """Everything a tracking run is told; staf-track, staf-batch and bench build one.

    model: path of a STAF step graph (None: the shipped Model I-B).
    provider, precision: the engine (staf_deploy.engines); "auto" takes the fastest one that
    passed its accuracy check in the model card and is installed here.
    height: network input height (None: the model card's); multi_scale also runs 2x and 0.5x
    that height and averages the fields (the paper's MS: 736, 368, 184); flip also runs the
    mirror image and averages its fields, mirrored back (flip-test averaging).
    threads: onnxruntime intra-op threads (0: its default).
    detect_shots: reset the recurrent state at a detected shot change (the tracklets are kept
    for re-identification by looks, unless tracker.keep_tracks_at_shot_change is False).
    reidentify_by_appearance: describe each person's looks (colour histograms) for the
    tracker to re-identify lost tracklets by.
    stills: every frame is a photo of its own (staf_deploy.video.ImageSource with stills),
    tracked as a first frame: no state, no tracklets carried from the one before.
    stride: run the network on every stride-th frame only (and on the last, and on the frame
    before a cut); the frames between get the people seen on both sides, interpolated
    (staf_deploy.interpolation), so that every frame still has its FrameResult. "auto": the
    stride for the video's frame rate (stride_for_fps of the fps Tracker.track is given).
    tracker, decoder: the tracker's and the decoder's thresholds.
    """
    model: str | Path | None = None
    provider: str = "auto"
    precision: str = "auto"
    height: int | None = None
    multi_scale: bool = False
    flip: bool = False
    threads: int = 0
    detect_shots: bool = True
    reidentify_by_appearance: bool = True
    stills: bool = False
    stride: int | str = 1
    tracker: TrackerOptions = field(default_factory=TrackerOptions)
    decoder: DecoderOptions = field(default_factory=DecoderOptions)

    def __post_init__(self):
        if self.stride != "auto" and (not isinstance(self.stride, int) or self.stride < 1):
            raise ValueError(f"stride must be a whole number of at least 1 or 'auto', not "
                             f"{self.stride!r}")
        if self.stills and self.stride not in (1, "auto"):
            raise ValueError("stride applies to a video; stills are photos of their own")


def stride_for_fps(fps):
    """The stride `--stride auto` picks for a video of `fps` frames a second (0: unknown, 1)."""
    return int(min(max(fps // AUTO_PROCESSED_FPS, 1), MAX_AUTO_STRIDE))


class Tracker:
    """Tracks everyone's pose through a video with one STAF step model (see TrackOptions)."""

    def __init__(self, options=TrackOptions()):
        self.options = options
        model = options.model
        if model is None:
            from staf_models import DEFAULT_MODEL
            model = DEFAULT_MODEL
        self.network = NetworkStep(model, provider=options.provider, precision=options.precision,
                                   height=options.height, multi_scale=options.multi_scale,
                                   threads=options.threads, flip=options.flip)
        self.card = self.network.card
        self.decoder = Decoder.from_card(self.card, options.decoder)
        self.poses = PoseTracker.from_card(self.card, options.tracker)
        # Stills carry nothing from one image to the next: no looks to re-identify by, no shots.
        self.appearance_parts = part_keypoints(self.card.skeleton) \
            if options.reidentify_by_appearance and not options.stills else None
        self.shots = ShotChangeDetector() if options.detect_shots and not options.stills else None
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

    def stride_for(self, fps):
        """The stride of a run at `fps` frames a second: the options' own, or the one for `fps`
        where it is auto (1 for stills)."""
        if self.options.stills:
            return 1
        return stride_for_fps(fps) if self.options.stride == "auto" else self.options.stride

    def track(self, frames, fps=0.0):
        """Yield a FrameResult per frame; frames are BGR arrays or (index, time, BGR) tuples
        (arrays are timed at `fps`, or not at all where it is 0; `fps` also sets an auto
        stride)."""
        for _, result in self.track_with_frames(frames, fps):
            yield result

    def track_with_frames(self, frames, fps=0.0):
        """As track, each result with its frame: (BGR frame, FrameResult). The one frame loop.

        With a stride over 1 the frames after a processed one are held back (stride - 1 at
        most) until the next processed frame is tracked, then come out in order, interpolated.
        Shot detection sees every frame; the frame before a cut is processed, so that nothing
        is interpolated across it, and so is the last frame."""
        self.reset()
        stride = self.stride_for(fps)
        held, last = [], None  # frames since the last processed one; its FrameResult
        for position, item in enumerate(frames):
            index, time, frame = item if isinstance(item, tuple) else \
                (position, position / fps if fps else 0.0, item)
            starts_shot = self._starts_shot(frame)
            if starts_shot and held:
                last = yield from self._track_last_held(held, last)
            if last is None or starts_shot or len(held) == stride - 1:
                last = yield from self._track_after_held(held, last, frame, index, time,
                                                         starts_shot)
            else:
                held.append((frame, index, time))
        if held:
            yield from self._track_last_held(held, last)

    def _track_last_held(self, held, last):
        """Process the last held frame (after the frames held before it); its FrameResult."""
        frame, index, time = held.pop()
        return (yield from self._track_after_held(held, last, frame, index, time, False))

    def _track_after_held(self, held, last, frame, index, time, starts_shot):
        """Track `frame`, then yield the held frames, interpolated between `last` and it, and
        it, emptying `held`; its FrameResult."""
        result = self._track(frame, index, time, starts_shot)
        for held_frame, held_index, held_time in held:
            yield held_frame, interpolated_frame(last, result, held_index, held_time)
        held.clear()
        yield frame, result
        return result

    def shot_change(self):
        """Start a new shot: forget the recurrent state; the tracker keeps or drops its tracklets."""
        self.network.reset()
        self.poses.shot_change()
        self._first_of_shot = True
        self.shot_changes += 1

    def track_frame(self, frame, index=0, time=0.0):
        """The FrameResult of the next frame (BGR) of the video, `time` seconds into it. Its
        timings: "network" (the step, resizing included), "decode" (poses, mapped to source
        pixels), "appearance" (where computed), "track"; shot detection is in none of them."""
        return self._track(frame, index, time, self._starts_shot(frame))

    def _starts_shot(self, frame):
        return self.shots is not None and self.shots.update(frame)

    def _track(self, frame, index, time, starts_shot):
        if self.options.stills:
            self.reset()
        elif starts_shot:
            self.shot_change()
        # The tracker's clock: the frame's time, or frames at ASSUMED_FPS where the time does
        # not move on (frames given without times).
        if self._clock is None or time > self._clock:
            self._clock = time
        else:
            self._clock += 1.0 / ASSUMED_FPS
        timings = {}
        started = clock.perf_counter()
        fields = self.network(frame)
        started = _lap(timings, "network", started)
        # The first frame of a shot has no previous frame for its TAFs to link from.
        tafs = None if self._first_of_shot else fields.tafs
        self._first_of_shot = False
        poses = self.decoder(fields.heatmaps, fields.pafs, tafs, self.poses.previous_poses())
        keypoints = fields.to_source(poses.keypoints, frame.shape)
        started = _lap(timings, "decode", started)
        looks = None
        if self.appearance_parts is not None:
            looks = describe(frame, keypoints, self.appearance_parts)
            started = _lap(timings, "appearance", started)
        tracked = self.poses.update(Detections(poses.keypoints, poses.scores, looks), tafs,
                                    self._clock)
        _lap(timings, "track", started)
        # A person too small to start a tracklet and matched to none (id -1) is not reported.
        people = [Person(id=int(i), score=float(s), keypoints=k.astype(np.float32))
                  for i, s, k in zip(tracked.ids, tracked.scores, keypoints) if i >= 0]
        return FrameResult(index=index, time=time, people=people,
                           detections=Poses(keypoints, poses.scores), timings=timings)


def _lap(timings, stage, started):
    """Record the seconds since `started` as `stage`'s; the time now, for the next stage."""
    now = clock.perf_counter()
    timings[stage] = now - started
    return now
