"""The decoder: fields -> poses. Heatmap peaks joined into people by their PAF scores (the
paper's Algorithm 1), no identities (those are staf_deploy.tracks').

Coordinates are grid coordinates (cell (i, j) has its centre at x=j, y=i). The thresholds'
values live in DecoderOptions; the functions below take them as parameters.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from staf_deploy.kernels import find_peaks, score_limb_pairs


class LimbCandidates(NamedTuple):
    """Candidate connections between two peaks, one per row."""
    limb: np.ndarray    # (C,) int64 index into the skeleton's limbs
    peak_a: np.ndarray  # (C,) int64 peak of the limb's first keypoint
    peak_b: np.ndarray  # (C,) int64 peak of the limb's second keypoint
    score: np.ndarray   # (C,) float32 line-integral score


def peaks_by_keypoint(heatmaps, num_keypoints, keypoint_threshold):
    """Peaks of the K keypoint channels (the background channel is ignored): (P, 4) float32 rows
    [x, y, confidence, keypoint], and (K+1,) offsets: keypoint k's peaks are the rows
    offsets[k]:offsets[k+1]."""
    peaks = find_peaks(np.ascontiguousarray(heatmaps[:num_keypoints], dtype=np.float32),
                       np.float32(keypoint_threshold))
    offsets = np.searchsorted(peaks[:, 3], np.arange(num_keypoints + 1), side="left").astype(np.int64)
    return peaks, offsets


def limb_candidates(peaks, offsets, pafs, limbs, paf_channels, *, stride, paf_threshold,
                    paf_min_fraction, max_length=np.inf):
    """All peak pairs of every limb no longer than `max_length`, scored by the PAF line
    integral; kept when at least `paf_min_fraction` of the samples exceed `paf_threshold` and
    the score is positive."""
    limbs = np.asarray(limbs, dtype=np.int64).reshape(-1, 2)
    channels = np.asarray(paf_channels, dtype=np.int64).reshape(-1, 2)
    return LimbCandidates(*score_limb_pairs(
        peaks, offsets, limbs[:, 0], limbs[:, 1], np.ascontiguousarray(pafs, dtype=np.float32),
        np.ascontiguousarray(channels[:, 0]), np.ascontiguousarray(channels[:, 1]),
        float(max_length), float(stride), float(paf_threshold), float(paf_min_fraction)))


@njit(cache=True)
def _assemble_greedy(order, cand_limb, cand_a, cand_b, cand_score, limb_a, limb_b, peak_score,
                     num_keypoints):
    """Algorithm 1 over the candidates in `order`: both ends free -> new person; one end in a
    person whose slot for the other keypoint is free -> extend; both in one person -> add the
    score; in two persons with no keypoint in common -> merge. Returns per person the peak of
    each keypoint (-1 where missing), the total score (peaks + limbs), and whether it survived
    (merged persons do not)."""
    num_peaks = peak_score.shape[0]
    person_of_peak = np.full(num_peaks, -1, dtype=np.int64)
    members = np.full((num_peaks, num_keypoints), -1, dtype=np.int64)
    total = np.zeros(num_peaks, dtype=np.float64)
    alive = np.zeros(num_peaks, dtype=np.bool_)
    count = 0
    for c in order:
        ka, kb = limb_a[cand_limb[c]], limb_b[cand_limb[c]]
        i, j, score = cand_a[c], cand_b[c], cand_score[c]
        pa, pb = person_of_peak[i], person_of_peak[j]
        if pa < 0 and pb < 0:
            members[count, ka], members[count, kb] = i, j
            person_of_peak[i] = person_of_peak[j] = count
            total[count] = peak_score[i] + peak_score[j] + score
            alive[count] = True
            count += 1
        elif pb < 0:
            if members[pa, kb] < 0:
                members[pa, kb] = j
                person_of_peak[j] = pa
                total[pa] += peak_score[j] + score
        elif pa < 0:
            if members[pb, ka] < 0:
                members[pb, ka] = i
                person_of_peak[i] = pb
                total[pb] += peak_score[i] + score
        elif pa == pb:
            total[pa] += score
        else:
            conflict = False
            for k in range(num_keypoints):
                if members[pa, k] >= 0 and members[pb, k] >= 0:
                    conflict = True
            if not conflict:
                for k in range(num_keypoints):
                    if members[pb, k] >= 0:
                        members[pa, k] = members[pb, k]
                        person_of_peak[members[pb, k]] = pa
                total[pa] += total[pb] + score
                alive[pb] = False
    return members[:count], total[:count], alive[:count]


def assemble_poses(peaks, candidates, limbs, num_keypoints, *, min_parts, min_person_score):
    """People from scored limb candidates, strongest candidate first. A person is kept with at
    least `min_parts` keypoints and a score of at least `min_person_score`, where the score is
    OpenPose's (sum of keypoint confidences + sum of limb scores) / number of keypoints.

    Returns keypoints (N, K, 3) float32 [x, y, confidence], zeros where missing, and scores (N,)
    float32, strongest person first.
    """
    limbs = np.asarray(limbs, dtype=np.int64).reshape(-1, 2)
    order = np.argsort(-candidates.score, kind="stable")
    members, total, alive = _assemble_greedy(
        order, candidates.limb, candidates.peak_a, candidates.peak_b,
        candidates.score.astype(np.float64), limbs[:, 0], limbs[:, 1],
        peaks[:, 2].astype(np.float64), num_keypoints)
    parts = (members >= 0).sum(axis=1)
    scores = total / np.maximum(parts, 1)
    keep = alive & (parts >= min_parts) & (scores >= min_person_score)
    members, scores = members[keep], scores[keep]
    strongest_first = np.argsort(-scores, kind="stable")
    members, scores = members[strongest_first], scores[strongest_first]
    keypoints = np.zeros((len(members), num_keypoints, 3), dtype=np.float32)
    found = members >= 0
    keypoints[found] = peaks[members[found], :3]
    return keypoints, scores.astype(np.float32)


@dataclass(frozen=True)
class DecoderOptions:
    """Every threshold of the decoder."""

    # Peaks: heatmap value a keypoint must exceed (OpenPose: 0.05).
    keypoint_threshold: float = 0.05
    # PAF line integral: a sample counts when its dot exceeds paf_threshold; a candidate limb
    # needs paf_min_fraction of its samples to count and a positive score (OpenPose: 0.05, 0.8).
    paf_threshold: float = 0.05
    paf_min_fraction: float = 0.8
    # Pairs of peaks further apart than this fraction of the grid's height are not scored as a
    # limb: the longest limbs (neck to hip, thigh, shin) are under a third of a person's height,
    # so only a person much taller than the picture has longer ones. In a crowd such pairs are
    # most of the decoder's work.
    max_limb_length: float = 0.35
    # A person needs min_parts keypoints and a mean score (OpenPose's: keypoint confidences plus
    # limb scores, over keypoints) of min_person_score (OpenPose: 3, 0.4).
    min_parts: int = 3
    min_person_score: float = 0.4


class Poses(NamedTuple):
    """One frame's decoded people, strongest first, in grid coordinates."""
    keypoints: np.ndarray  # (N, K, 3) float32 [x, y, confidence], zeros where missing
    scores: np.ndarray     # (N,) float32


class Decoder:
    """Fields -> poses for one skeleton at one network stride (both from the model card).

    `reweigh`, if given to a call, takes and returns the scored LimbCandidates with the peaks,
    before assembly: the tracker's hook for transitivity.
    """

    def __init__(self, skeleton, stride, options=DecoderOptions()):
        self.skeleton = skeleton
        self.stride = stride
        self.options = options
        self.num_keypoints = len(skeleton["keypoints"])
        self.limbs = np.asarray(skeleton["limbs"], dtype=np.int64).reshape(-1, 2)
        self.paf_channels = np.asarray(skeleton["paf_channels"], dtype=np.int64).reshape(-1, 2)

    def __call__(self, heatmaps, pafs, reweigh=None):
        """heatmaps (K+1, h, w), PAFs (2*limbs, h, w) at grid resolution -> Poses."""
        options = self.options
        peaks, offsets = peaks_by_keypoint(heatmaps, self.num_keypoints, options.keypoint_threshold)
        candidates = limb_candidates(
            peaks, offsets, pafs, self.limbs, self.paf_channels, stride=self.stride,
            paf_threshold=options.paf_threshold, paf_min_fraction=options.paf_min_fraction,
            max_length=options.max_limb_length * heatmaps.shape[1])
        if reweigh is not None:
            candidates = reweigh(candidates, peaks)
        keypoints, scores = assemble_poses(
            peaks, candidates, self.limbs, self.num_keypoints,
            min_parts=options.min_parts, min_person_score=options.min_person_score)
        return Poses(keypoints, scores)
