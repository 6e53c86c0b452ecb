"""The network's input height chosen from the people it sees.

The network finds people best when they are a certain size in network pixels: the model
card's `scale` entry (ScaleCard) holds its accuracy against the person's size, and the band of
sizes it handles best, measured on human labels by `python -m bench scale_band`. A person's
size is their height as a standing person's keypoints span it (eyes to ankles), estimated
from whatever limbs were found: each limb's length over its usual share of that height, the
median over the limbs (so that a sitting or half-seen person still has a size).

A height is chosen for the people seen (fitting_height): the one where that curve predicts the
best mean accuracy for all of them. Video (HeightChooser): the tracked people's sizes choose
the next frames' height from the card's ladder (topped by the budget's own height), with
hysteresis; a discovery pass at a finer height, paid for from a budget of network pixels per
frame, finds people too small for the current height. Photos
(staf_deploy.pipeline.Tracker.photo_heights): a cheap first pass, then a rung above the height
that fits the people found (the average with the coarse first pass wants it finer), and its
neighbours, their fields averaged.
"""

from collections import Counter
from dataclasses import dataclass

import numpy as np


# A lower height whose predicted mean OKS is within this of the best height's is taken instead.
CHEAPER_WITHIN = 0.01


@dataclass(frozen=True)
class ScaleCard:
    """What the runtime reads of a model card's `scale` entry: the accuracy-by-size curve, how
    a size is estimated, the heights it may run at. (The entry's band and best size are there
    for people: the runtime chooses by the curve.)"""
    size_limbs: np.ndarray  # (L, 2) keypoint numbers of the limbs a size is estimated from
    limb_per_height: np.ndarray  # (L,) each limb's median length over a standing height
    heights: tuple  # the ladder of input heights, ascending
    # The measured curve: mean OKS of a person against their size in network pixels.
    curve_sizes: np.ndarray
    curve_accuracy: np.ndarray

    @classmethod
    def from_dict(cls, scale, keypoints):
        index = {name: i for i, name in enumerate(keypoints)}
        return cls(size_limbs=np.array([[index[a], index[b]] for a, b in scale["size_limbs"]],
                                       np.int64).reshape(-1, 2),
                   limb_per_height=np.asarray(scale["limb_per_height"], np.float64),
                   heights=tuple(sorted(scale["heights"])),
                   curve_sizes=np.array([size for size, _ in scale["accuracy_by_size"]], float),
                   curve_accuracy=np.array([oks for _, oks in scale["accuracy_by_size"]], float))

    def accuracy(self, sizes):
        """The curve's mean OKS for people of these sizes (network pixels), interpolated in
        log size; past its ends, its end values."""
        return np.interp(np.log(np.maximum(sizes, 1e-3)), np.log(self.curve_sizes),
                         self.curve_accuracy)


def person_sizes(keypoints, size_limbs, limb_per_height):
    """(N,) each pose's size (standing height, in the keypoints' units) from its (N, K, 3+)
    keypoints: the median over its found limbs of length / limb_per_height; 0 with none."""
    keypoints = np.asarray(keypoints, np.float64)
    if len(keypoints) == 0:
        return np.zeros(0)
    a, b = keypoints[:, size_limbs[:, 0]], keypoints[:, size_limbs[:, 1]]
    found = (a[..., 2] > 0) & (b[..., 2] > 0)
    estimates = np.hypot(*(a[..., :2] - b[..., :2]).transpose(2, 0, 1)) / limb_per_height
    estimates = np.where(found, estimates, np.nan)
    sizes = np.zeros(len(keypoints))
    some = found.any(axis=1)
    sizes[some] = np.nanmedian(estimates[some], axis=1)
    return sizes


def cost(height, default_height):
    """Network pixels of an input `height` high, relative to one at the default height."""
    return (height / default_height) ** 2


def budget_height(default_height, budget, stride):
    """The largest input height, a multiple of `stride`, that costs no more than `budget`."""
    return int(default_height * budget ** 0.5 // stride * stride)


def fitting_height(sizes, frame_scale_per_height, scale_card, heights=None):
    """The height of `heights` (default: the card's ladder) at which the card's curve predicts
    the best mean accuracy for people of `sizes` (source pixels); of the heights within
    CHEAPER_WITHIN of that, the lowest. `frame_scale_per_height` is network pixels per source
    pixel per unit of height (1 / frame height, for a frame not too wide). None without people.
    """
    sizes = sizes[sizes > 0]
    if len(sizes) == 0:
        return None
    heights = np.asarray(heights or scale_card.heights, np.float64)
    predicted = scale_card.accuracy(sizes[None, :] * heights[:, None] *
                                    frame_scale_per_height).mean(axis=1)
    return int(heights[np.argmax(predicted >= predicted.max() - CHEAPER_WITHIN)])


class HeightChooser:
    """The input height of each frame of a video, and when to run a discovery pass.

    The main pass runs at the height that fits the tracked people (fitting_height), moved one
    rung at a time and only after `patience` frames in a row asked for the move. Its heights
    are the ladder's rungs that `budget` (network pixels per frame, relative to the default
    height) pays for, and above them the budget's own height (budget_height): the rungs are
    1.25x apart, so the top one the budget pays for may leave a third of it unspent, and
    spending that on every frame finds more than discovery passes do (against the teacher
    reference, bench adaptive_scale: the README sample's MOTA 56.2 at 520, 45.8 at 464 with
    discovery passes). With no one tracked it runs at the default height. Whatever the main pass
    leaves of the budget accumulates as credit; when the credit pays for it, the whole frame
    also runs `discovery_rungs` rungs of the ladder finer, for people too small to be seen at
    the main height.
    """

    def __init__(self, scale_card, default_height, budget, stride, patience=5,
                 discovery_rungs=2):
        self.ladder, self.default_height, self.budget = list(scale_card.heights), \
            default_height, budget
        self.card, self.patience, self.discovery_rungs = scale_card, patience, discovery_rungs
        self.heights = [h for h in self.ladder if cost(h, default_height) <= budget] \
            or self.ladder[:1]
        top = budget_height(default_height, budget, stride)
        if top > self.heights[-1]:
            self.heights.append(top)
        self.reset()

    def reset(self):
        self.height = nearest(self.heights, self.default_height)
        self.asked, self.asked_for = 0, 0
        # A video starts with a discovery pass's worth of credit, so that its first frame has one.
        self.credit = self.discovery_cost()

    def discovery_height(self):
        """The ladder's rung discovery_rungs above the highest one at or below the height."""
        rung = max([n for n, h in enumerate(self.ladder) if h <= self.height], default=0)
        return self.ladder[min(rung + self.discovery_rungs, len(self.ladder) - 1)]

    def discovery_cost(self):
        return cost(self.discovery_height(), self.default_height)

    def next_passes(self):
        """(main height, discovery height or None) for the next frame."""
        # Credit is banked for two passes at most: spent evenly, never saved up for a burst.
        self.credit = min(self.credit + self.budget - cost(self.height, self.default_height),
                          2 * self.discovery_cost())
        if self.discovery_height() > self.height and self.credit >= self.discovery_cost():
            self.credit -= self.discovery_cost()
            return self.height, self.discovery_height()
        return self.height, None

    def update(self, sizes, frame_scale_per_height):
        """After a frame: the tracked people's sizes (source pixels) ask for a height."""
        wanted = fitting_height(sizes, frame_scale_per_height, self.card, self.heights) \
            or self.default_height
        rung = self.heights.index(self.height)
        step = int(np.sign(self.heights.index(nearest(self.heights, wanted)) - rung))
        if step == 0 or step != self.asked_for:
            self.asked, self.asked_for = (0, 0) if step == 0 else (1, step)
        else:
            self.asked += 1
        if step and self.asked >= self.patience:
            self.height = self.heights[rung + step]
            self.asked, self.asked_for = 0, 0


def nearest(heights, height):
    """The height of `heights` nearest `height` by ratio."""
    ratios = np.abs(np.log(np.asarray(heights, np.float64) / height))
    return int(heights[int(np.argmin(ratios))])


class PassLog:
    """What the network ran over a video or a set of photos: passes by height and kind, and
    network pixels per frame relative to one pass at the default height."""

    def __init__(self, default_height):
        self.default_height = default_height
        self.counts = Counter()
        self.pixels = 0.0
        self.frames = 0

    def ran(self, heights, kind=""):
        """A pass whose runs (plain, mirrored, multi-scale) had these input heights."""
        self.counts[f"{heights[0]}{' ' + kind if kind else ''}"] += 1
        self.pixels += sum(cost(h, self.default_height) for h in heights)

    def mean_cost(self):
        return self.pixels / self.frames if self.frames else 0.0

    def summary(self):
        """'heights 464 x120, 736 discovery x12; 1.9x the default's network pixels a frame'."""
        passes = ", ".join(f"{name} x{n}" for name, n in
                           sorted(self.counts.items(), key=lambda item: int(item[0].split()[0])))
        return f"heights {passes}; {self.mean_cost():.1f}x the default's network pixels a frame"
