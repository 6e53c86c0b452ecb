"""frames -> network step -> fields -> poses -> tracks: the public tracking API.

    from staf_deploy import Tracker, TrackOptions
    for result in Tracker(TrackOptions(model="model.onnx")).track(frames):  # BGR arrays or
        for person in result.people:                                      # (index, time, BGR)
            print(result.index, person.id, person.keypoints)
"""

import time as clock
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .appearance import describe, part_keypoints
from .interpolation import interpolated_frame
from .poses import Decoder, DecoderOptions, Poses
from .results import FrameResult, Person
from .scale import HeightChooser, PassLog, cost, fitting_height, nearest, person_sizes
from .step import NetworkStep, average_fields, network_input_size
from .tracks import Detections, PoseTracker, TrackerOptions, keypoint_boxes
from .video import ASSUMED_FPS, ShotChangeDetector

# --stride auto: the largest stride that still runs the network on about this many frames a
# second of video, and never one over MAX_AUTO_STRIDE.
AUTO_PROCESSED_FPS = 10.0
MAX_AUTO_STRIDE = 4
# A photo's later passes are averaged with its coarse first pass: the average is best with the
# main one this many rungs finer than the height that fits the people alone
# (bench/experiments/photo_passes.py).
PHOTO_RUNGS_FINER = 1
# A photo's passes after the main one: rungs of the ladder from it, in the order the budget
# buys them.
PHOTO_NEIGHBOURS = (1, -1, 2, -2, 3, -3)


@dataclass(frozen=True)
class TrackOptions:
    """Everything a tracking run is told; staf-track, staf-batch and bench build one.

    model: path of a STAF step graph (None: the shipped Model I-B).
    provider, precision: the engine (staf_deploy.engines); "auto" takes the fastest one that
    passed its accuracy check in the model card and is installed here.
    height: a fixed network input height; None: the height follows the people
    (staf_deploy.scale) where the model card has a `scale` entry, else the card's default.
    budget: with the height following the people, the network pixels a frame may cost on
    average, relative to one pass at the card's default height.
    multi_scale also runs 2x and 0.5x the height and averages the fields (the paper's MS: 736,
    368, 184); flip also runs the mirror image and averages its fields, mirrored back
    (flip-test averaging).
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
    budget: float = 2.0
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
        if not self.budget > 0:
            raise ValueError(f"budget must be a positive number, not {self.budget!r}")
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
        # The adaptive scale: the model card's, unless a height is fixed.
        self.scale = self.card.scale if options.height is None else None
        self.chooser = HeightChooser(self.scale, self.card.default_height, options.budget,
                                     self.card.stride) \
            if self.scale is not None and not options.stills else None
        self.passes = PassLog(self.card.default_height)
        self._grid_to_source = None
        self._clock = None
        self._first_of_shot = True

    def reset(self):
        self.network.reset()
        self.poses.reset()
        if self.chooser is not None:
            self.chooser.reset()
        self._grid_to_source = None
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
        self.passes.frames += 1
        if self.scale is not None and self.options.stills:
            fields, discovery = self._photo_fields(frame), None
        else:
            height, discovery = self.chooser.next_passes() if self.chooser else (None, None)
            fields = self.network(frame, height)
            self.passes.ran(self._run_heights(height, self.options.flip))
        self._follow_grid(fields.grid_to_source)
        started = _lap(timings, "network", started)
        # The first frame of a shot has no previous frame for its TAFs to link from.
        tafs = None if self._first_of_shot else fields.tafs
        self._first_of_shot = False
        poses = self.decoder(fields.heatmaps, fields.pafs, tafs, self.poses.previous_poses())
        started = _lap(timings, "decode", started)
        if discovery is not None:
            poses = self._with_discovered(frame, poses, fields.grid_to_source, discovery)
            started = _lap(timings, "discovery", started)
        keypoints = fields.to_source(poses.keypoints, frame.shape)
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
        if self.chooser is not None:
            self.chooser.update(self._sizes([p.keypoints for p in people]),
                                self._scale_per_height(frame.shape))
        return FrameResult(index=index, time=time, people=people,
                           detections=Poses(keypoints, poses.scores), timings=timings)

    def _run_heights(self, height, flip):
        """The input heights of a pass's runs at base `height`, mirrored ones included."""
        heights = self.network.heights(height)
        return heights * 2 if flip else heights

    def _follow_grid(self, grid_to_source):
        """Where the input height changed, the tracklets move to the new grid."""
        if self._grid_to_source is not None and grid_to_source != self._grid_to_source:
            self.poses.rescale(self._grid_to_source / grid_to_source)
        self._grid_to_source = grid_to_source

    def _sizes(self, keypoints):
        """Each pose's size (staf_deploy.scale.person_sizes), in the keypoints' units."""
        keypoints = np.asarray(keypoints, np.float32).reshape(len(keypoints), -1, 3) \
            if len(keypoints) else np.zeros((0, len(self.card.skeleton.keypoints), 3))
        return person_sizes(keypoints, self.scale.size_limbs, self.scale.limb_per_height)

    def _scale_per_height(self, frame_shape):
        """Network pixels per source pixel, per unit of input height, for this frame."""
        default = self.card.default_height
        return network_input_size(*frame_shape[:2], default, self.card.stride)[0] / default

    def _photo_fields(self, frame):
        """A photo's fields: a cheap first pass finds the people (first_pass), then the passes
        photo_heights chooses for them run on the whole photo, and all their fields are
        averaged on the main pass's grid, the first pass's included. Without --flip the
        first of the later passes runs on the mirror image, at no extra cost, so that the
        average has both views (bench/experiments/photo_passes.py: better than the main
        pass alone, none or other passes mirrored, or passes on a chip around the people,
        for the same budget)."""
        first = self.first_pass(frame)
        heights = self.photo_heights(first, frame.shape)
        later = [height for height in heights if height != first.height]
        runs = [first.fields if height == first.height else self._fresh_pass(
            frame, height, mirrored=height == later[0] and not self.options.flip)
            for height in heights]
        return average_fields(runs + ([] if first.height in heights else [first.fields]))

    def _fresh_pass(self, frame, height, mirrored):
        """A photo's pass at `height`: plain (mirrored too with --flip), or `mirrored` only."""
        self.passes.ran(self._run_heights(height, self.options.flip),
                        "mirrored" if mirrored else "")
        return self.network(frame, height, fresh=True, flip=self.options.flip,
                            mirrored_only=mirrored)

    def first_pass(self, frame):
        """A photo's first pass, at the ladder's rung nearest half the default height."""
        height = nearest(self.scale.heights, self.card.default_height / 2)
        fields = self.network(frame, height, fresh=True, flip=self.options.flip)
        self.passes.ran(self._run_heights(height, self.options.flip), "first pass")
        poses = self.decoder(fields.heatmaps, fields.pafs)
        return FirstPass(fields, height, self._sizes(fields.to_source(poses.keypoints,
                                                                      frame.shape)))

    def photo_heights(self, first, frame_shape):
        """The heights to run a photo at after its first pass, within the budget (counted in
        plain passes: --flip and --multi-scale multiply what each runs): the main height,
        PHOTO_RUNGS_FINER above the one that fits the people found (the largest affordable
        where it found no one, or where the budget stops it), then the ladder's rungs next to
        it, one above, one below, two above, ..., while the budget pays. The first pass's
        height may be among them: its fields are already there."""
        default, ladder = self.card.default_height, list(self.scale.heights)
        left = self.options.budget - cost(first.height, default)
        affordable = [h for h in ladder if cost(h, default) <= left]
        if not affordable:
            return []
        fits = fitting_height(first.sizes, self._scale_per_height(frame_shape), self.scale,
                              affordable) or max(affordable)
        # affordable is the ladder's bottom rungs, those that cost no more than what is left.
        height = affordable[min(affordable.index(fits) + PHOTO_RUNGS_FINER, len(affordable) - 1)]
        if height != first.height:
            left -= cost(height, default)
        chosen, rung = [height], ladder.index(height)
        for step in PHOTO_NEIGHBOURS:
            if 0 <= rung + step < len(ladder) and ladder[rung + step] != first.height \
                    and cost(ladder[rung + step], default) <= left:
                chosen.append(ladder[rung + step])
                left -= cost(ladder[rung + step], default)
        return chosen

    def _with_discovered(self, frame, poses, grid_to_source, height):
        """The poses, with those that a fresh pass at the finer `height` finds where none of
        them is (moved to the main pass's grid), strongest first."""
        fields = self.network(frame, height, fresh=True, flip=False)
        self.passes.ran(self._run_heights(height, False), "discovery")
        found = self.decoder(fields.heatmaps, fields.pafs)
        if len(found.keypoints) == 0:
            return poses
        keypoints = found.keypoints.copy()
        present = keypoints[:, :, 2] > 0
        factor = fields.grid_to_source / grid_to_source
        keypoints[:, :, :2] = np.where(present[..., None],
                                       (keypoints[:, :, :2] + 0.5) * factor - 0.5, 0.0)
        new = ~covered(keypoints, poses.keypoints)
        if not new.any():
            return poses
        all_keypoints = np.concatenate([poses.keypoints, keypoints[new]])
        scores = np.concatenate([poses.scores, found.scores[new]])
        order = np.argsort(-scores, kind="stable")
        return Poses(all_keypoints[order], scores[order])


class FirstPass(NamedTuple):
    """A photo's cheap first pass: its fields, its input height, the sizes (source pixels) of
    the people it found."""
    fields: object
    height: int
    sizes: np.ndarray


def covered(poses, others, margin=0.2):
    """(N,) whether most of each pose's keypoints lie in the box of one of `others` (grown by
    `margin` of its size on every side): a person `others` already has."""
    if len(others) == 0:
        return np.zeros(len(poses), bool)
    boxes = keypoint_boxes(others)
    low, high = boxes[:, :2], boxes[:, 2:]
    grow = margin * np.maximum(high - low, 1.0).max(axis=1, keepdims=True)
    low, high = low - grow, high + grow
    points, found = poses[:, None, :, :2], poses[:, None, :, 2] > 0  # (N, 1, K, 2), (N, 1, K)
    inside = ((points >= low[None, :, None]) & (points <= high[None, :, None])).all(-1) & found
    share = inside.sum(-1) / np.maximum(found.sum(-1), 1)  # (N, M)
    return (share >= 0.5).any(axis=1)


def _lap(timings, stage, started):
    """Record the seconds since `started` as `stage`'s; the time now, for the next stage."""
    now = clock.perf_counter()
    timings[stage] = now - started
    return now
