"""The decoder: fields -> poses. Heatmap peaks joined into people by their PAF scores (the
paper's Algorithm 1), no identities (those are staf_deploy.tracks').

Coordinates are grid coordinates (cell (i, j) has its centre at x=j, y=i). The thresholds'
values live in DecoderOptions; the functions below take them as parameters.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from staf_deploy.kernels import find_peaks, score_limb_pairs, score_segments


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


def assemble_poses(peaks, candidates, limbs, num_keypoints, *, min_parts, min_person_score,
                   person_score):
    """People from scored limb candidates, strongest candidate first. A person is kept with at
    least `min_parts` keypoints and an OpenPose score of at least `min_person_score`: (sum of
    keypoint confidences + sum of limb scores) / number of keypoints found.

    Each person's score is, with person_score "keypoints", the sum of its keypoint confidences
    over the skeleton's keypoints, so that a whole person outranks a confident fragment; with
    "openpose", the OpenPose score.

    Returns keypoints (N, K, 3) float32 [x, y, confidence], zeros where missing, and scores (N,)
    float32, highest score first.
    """
    limbs = np.asarray(limbs, dtype=np.int64).reshape(-1, 2)
    order = np.argsort(-candidates.score, kind="stable")
    members, total, alive = _assemble_greedy(
        order, candidates.limb, candidates.peak_a, candidates.peak_b,
        candidates.score.astype(np.float64), limbs[:, 0], limbs[:, 1],
        peaks[:, 2].astype(np.float64), num_keypoints)
    parts = (members >= 0).sum(axis=1)
    openpose_scores = total / np.maximum(parts, 1)
    keep = alive & (parts >= min_parts) & (openpose_scores >= min_person_score)
    members = members[keep]
    keypoints = np.zeros((len(members), num_keypoints, 3), dtype=np.float32)
    found = members >= 0
    keypoints[found] = peaks[members[found], :3]
    if person_score == "openpose":
        scores = openpose_scores[keep]
    else:
        scores = keypoints[:, :, 2].sum(axis=1, dtype=np.float64) / num_keypoints
    strongest_first = np.argsort(-scores, kind="stable")
    return keypoints[strongest_first], scores[strongest_first].astype(np.float32)


@dataclass(frozen=True)
class DecoderOptions:
    """Every threshold of the decoder. The defaults are those that scored best against human
    labels (python -m bench labelled); openpose() gives OpenPose's."""

    # Peaks: heatmap value a keypoint must exceed (OpenPose: 0.05).
    keypoint_threshold: float = 0.05
    # PAF line integral: a sample counts when its dot exceeds paf_threshold; a candidate limb
    # needs paf_min_fraction of its samples to count and a positive score (OpenPose: 0.05, 0.8).
    paf_threshold: float = 0.05
    paf_min_fraction: float = 0.8
    # Pairs of peaks further apart than this fraction of the grid's height are not scored as a
    # limb. A person filling the picture has thighs and shins of up to half its height; in a
    # crowd such pairs are most of the decoder's work.
    max_limb_length: float = 0.5
    # A person needs min_parts keypoints and a mean score (OpenPose's: keypoint confidences plus
    # limb scores, over keypoints) of min_person_score (OpenPose: 3, 0.4).
    min_parts: int = 3
    min_person_score: float = 0.4
    # The score a person is reported and ranked by: "keypoints" (the sum of its keypoint
    # confidences over the skeleton's keypoints) or "openpose" (the mean score above).
    person_score: str = "keypoints"
    # Transitivity (the paper's Eq. for L^{t,n}): a candidate limb k -> k' gets the score
    # (1 - alpha) * TAF(K_k of tracklet n at t-1 -> K_k' at t) + alpha * PAF(K_k -> K_k' at t),
    # n being the tracklet whose keypoint k at t-1 lies within transitivity_radius of the
    # candidate's K_k (for a TAF link k' -> k the roles swap). Needs the topology to hold such a
    # link (B or C). alpha = 1 is PAF only, i.e. off, the default: on vtest.avi with Model I it
    # added id switches (docs/tracker_switches.json).
    transitivity_alpha: float = 1.0
    transitivity_radius: float = 2.0

    def __post_init__(self):
        if self.person_score not in ("keypoints", "openpose"):
            raise ValueError(f"person_score {self.person_score!r}: expected 'keypoints' or "
                             "'openpose'")

    @classmethod
    def openpose(cls):
        """OpenPose's person score, with limbs of up to 0.35 of the grid's height."""
        return cls(max_limb_length=0.35, person_score="openpose")


class Poses(NamedTuple):
    """One frame's people, strongest first: the decoder's in grid coordinates, a FrameResult's
    `detections` in source-frame pixels."""
    keypoints: np.ndarray  # (N, K, 3) float32 [x, y, confidence], zeros where missing
    scores: np.ndarray     # (N,) float32


class Decoder:
    """Fields -> poses for one skeleton (a staf_deploy.card.Skeleton) at one network stride;
    `taf_links` (T, 2), as a ModelCard's, are needed for transitivity only."""

    def __init__(self, skeleton, stride, options=DecoderOptions(), taf_links=()):
        self.skeleton = skeleton
        self.stride = stride
        self.options = options
        self.num_keypoints = len(skeleton.keypoints)
        links = np.asarray(taf_links, dtype=np.int64).reshape(-1, 2)
        self.link_from = links[:, 0]
        # For transitivity: per limb (a, b), the TAF link a -> b and the link b -> a, or -1.
        link_index = {(int(a), int(b)): i for i, (a, b) in enumerate(links)}
        self.limb_forward_link = np.array(
            [link_index.get((int(a), int(b)), -1) for a, b in skeleton.limbs], dtype=np.int64)
        self.limb_backward_link = np.array(
            [link_index.get((int(b), int(a)), -1) for a, b in skeleton.limbs], dtype=np.int64)

    @classmethod
    def from_card(cls, card, options=DecoderOptions()):
        """The decoder for a staf_deploy.card.ModelCard's skeleton, stride and TAF links."""
        return cls(card.skeleton, card.stride, options, card.taf_links)

    def __call__(self, heatmaps, pafs, tafs=None, previous=None):
        """heatmaps (K+1, h, w), PAFs (2*limbs, h, w) at grid resolution -> Poses.

        For transitivity (off unless options.transitivity_alpha < 1), this frame's TAFs
        (2*links, h, w) and `previous`, the poses (M, K, 3) of the people tracked in the frame
        before (as PoseTracker.previous_poses gives them), much as OpenPifPaf's decoders take
        initial annotations; either None on the first frame of a shot.
        """
        options = self.options
        peaks, offsets = peaks_by_keypoint(heatmaps, self.num_keypoints, options.keypoint_threshold)
        candidates = limb_candidates(
            peaks, offsets, pafs, self.skeleton.limbs, self.skeleton.paf_channels,
            stride=self.stride, paf_threshold=options.paf_threshold,
            paf_min_fraction=options.paf_min_fraction,
            max_length=options.max_limb_length * heatmaps.shape[1])
        if options.transitivity_alpha < 1.0 and tafs is not None and previous is not None \
                and len(previous) and len(candidates.score):
            candidates = self._reweigh_by_transitivity(
                candidates, peaks, np.ascontiguousarray(tafs, dtype=np.float32), previous)
        keypoints, scores = assemble_poses(
            peaks, candidates, self.skeleton.limbs, self.num_keypoints,
            min_parts=options.min_parts, min_person_score=options.min_person_score,
            person_score=options.person_score)
        return Poses(keypoints, scores)

    def _reweigh_by_transitivity(self, candidates, peaks, tafs, previous):
        alpha, radius = self.options.transitivity_alpha, self.options.transitivity_radius
        # The previous person whose same keypoint is nearest each peak, within the radius.
        peak_keypoint = peaks[:, 3].astype(np.int64)
        previous_at_peak = previous[:, peak_keypoint]  # (M, P, 3)
        distance = np.hypot(previous_at_peak[..., 0] - peaks[:, 0],
                            previous_at_peak[..., 1] - peaks[:, 1])
        distance[previous_at_peak[..., 2] <= 0] = np.inf
        nearest = distance.argmin(axis=0)
        owned = distance[nearest, np.arange(len(peaks))] <= radius

        forward = self.limb_forward_link[candidates.limb]
        backward = self.limb_backward_link[candidates.limb]
        use_forward = (forward >= 0) & owned[candidates.peak_a]
        use_backward = ~use_forward & (backward >= 0) & owned[candidates.peak_b]
        link = np.where(use_forward, forward, backward)
        source_peak = np.where(use_forward, candidates.peak_a, candidates.peak_b)
        target_peak = np.where(use_forward, candidates.peak_b, candidates.peak_a)
        has_path = use_forward | use_backward
        if not has_path.any():
            return candidates
        link, source_peak, target_peak = link[has_path], source_peak[has_path], target_peak[has_path]
        starts = previous[nearest[source_peak], self.link_from[link], :2]
        # Every sample counts (no early exit), so the threshold does not matter here.
        taf_scores, _ = score_segments(
            tafs, np.ascontiguousarray(starts), peaks[target_peak, :2],
            2 * link, 2 * link + 1, float(self.stride), 0.0, 0.0)
        score = candidates.score.copy()
        score[has_path] = (1.0 - alpha) * taf_scores + alpha * score[has_path]
        return candidates._replace(score=score)
