"""The online tracker: poses from each frame's fields, identities carried by the TAFs.

Per frame: peaks and PAF candidates (optionally reweighed through the previous poses' TAFs, the
paper's transitivity), Algorithm 1 assembly, then each person takes the id most of its keypoints'
best TAF links point to. Everything is in grid coordinates (cell (i, j) centred at x=j, y=i).
"""

from dataclasses import dataclass

import numpy as np

from staf_deploy.kernels import score_segments
from staf_deploy.poses import assemble_poses, limb_candidates, peaks_by_keypoint


@dataclass(frozen=True)
class TrackerOptions:
    """Every threshold of the decoder and tracker. Distances are in grid cells (x stride = input px)."""

    # Peaks: heatmap value a keypoint must exceed (OpenPose: 0.05).
    keypoint_threshold: float = 0.05
    # Network output stride; the line integral's sample count is taken in input pixels.
    stride: int = 8
    # PAF line integral: a sample counts when its dot exceeds paf_threshold; a candidate limb
    # needs paf_min_fraction of its samples to count and a positive score (OpenPose: 0.05, 0.8).
    paf_threshold: float = 0.05
    paf_min_fraction: float = 0.8
    # A person needs min_parts keypoints and a mean score (OpenPose's: keypoint confidences plus
    # limb scores, over keypoints) of min_person_score (OpenPose: 3, 0.4).
    min_parts: int = 3
    min_person_score: float = 0.4
    # TAF line integral: a link counts when taf_min_fraction of its samples exceed taf_threshold
    # (OpenPose's STAF: 0.05 and 95 %).
    taf_threshold: float = 0.05
    taf_min_fraction: float = 0.95
    # TAF links are only scored between a tracklet and a person whose keypoint boxes come within
    # this many grid cells of each other (a TAF link spans at most a limb plus a frame's motion).
    taf_search_margin: float = 6.0
    # A person takes a tracklet's id with at least min_votes keypoint votes; an unmatched person
    # with more than min_keypoints_new keypoints starts a tracklet (OpenPose's STAF: 5 and 5).
    min_votes: int = 5
    min_keypoints_new: int = 5
    # Occlusion memory: frames an unmatched tracklet is kept and may be matched again.
    # 0 = OpenPose's STAF, which deletes it at once.
    max_missing: int = 10
    # Fallback for tracklets the TAF votes did not claim (a person back from an occlusion, whose
    # previous-frame TAF is gone): match an unclaimed person whose keypoints lie within
    # reidentify_distance on average of the tracklet's pose moved on at its last velocity, over
    # at least reidentify_min_keypoints shared keypoints. False = TAF votes only.
    reidentify_by_distance: bool = True
    reidentify_distance: float = 3.0
    reidentify_min_keypoints: int = 3
    # Transitivity (the paper's Eq. for L^{t,n}): a candidate limb k -> k' gets the score
    # (1 - alpha) * TAF(K_k of tracklet n at t-1 -> K_k' at t) + alpha * PAF(K_k -> K_k' at t),
    # n being the tracklet whose keypoint k at t-1 lies within transitivity_radius of the
    # candidate's K_k (for a TAF link k' -> k the roles swap). Needs the topology to hold such a
    # link (B or C). alpha = 1 is PAF only, i.e. off, the default: with exact fields PAFs are
    # never ambiguous, and on network fields its value has yet to be measured.
    transitivity_alpha: float = 1.0
    transitivity_radius: float = 2.0


def _boxes(poses):
    """(N, 4) [x0, y0, x1, y1] around each pose's present keypoints; empty poses get an empty box."""
    present = poses[:, :, 2] > 0
    x, y = poses[:, :, 0], poses[:, :, 1]
    return np.stack([np.where(present, x, np.inf).min(axis=1, initial=np.inf),
                     np.where(present, y, np.inf).min(axis=1, initial=np.inf),
                     np.where(present, x, -np.inf).max(axis=1, initial=-np.inf),
                     np.where(present, y, -np.inf).max(axis=1, initial=-np.inf)], axis=1)


@dataclass
class TrackedPoses:
    """One frame's tracked people, strongest first."""
    ids: np.ndarray        # (N,) int64 track ids; -1 for a person neither matched nor new
    keypoints: np.ndarray  # (N, K, 3) float32 [x_grid, y_grid, confidence], zeros where missing
    scores: np.ndarray     # (N,) float32


class PoseTracker:
    """Online multi-person pose tracker over per-frame heatmaps, PAFs and TAFs.

    `taf_links` lists (keypoint at t-1, keypoint at t) per TAF link, link i in TAF channels
    (2i, 2i+1), as `staf_deploy.skeletons.taf_links` makes them.
    """

    def __init__(self, skeleton, taf_links, options=TrackerOptions()):
        self.skeleton = skeleton
        self.options = options
        self.num_keypoints = len(skeleton["keypoints"])
        self.limbs = np.asarray(skeleton["limbs"], dtype=np.int64).reshape(-1, 2)
        self.paf_channels = np.asarray(skeleton["paf_channels"], dtype=np.int64).reshape(-1, 2)
        links = np.asarray(taf_links, dtype=np.int64).reshape(-1, 2)
        self.link_from, self.link_to = links[:, 0], links[:, 1]
        self.link_channels = np.stack([2 * np.arange(len(links)), 2 * np.arange(len(links)) + 1], 1)
        # For transitivity: per limb (a, b), the TAF link a -> b and the link b -> a, or -1.
        link_index = {(int(a), int(b)): i for i, (a, b) in enumerate(links)}
        self.limb_forward_link = np.array([link_index.get((int(a), int(b)), -1) for a, b in self.limbs])
        self.limb_backward_link = np.array([link_index.get((int(b), int(a)), -1) for a, b in self.limbs])
        self.next_id = 0
        self.reset()

    def reset(self):
        """Forget every tracklet (first frame, shot change). Ids keep counting up, so an id is
        never reused within one tracker."""
        self.track_ids = np.zeros(0, dtype=np.int64)
        self.track_poses = np.zeros((0, self.num_keypoints, 3), dtype=np.float32)
        self.track_age = np.zeros((0, self.num_keypoints), dtype=np.int64)
        self.track_velocity = np.zeros((0, 2), dtype=np.float32)
        self.track_missing = np.zeros(0, dtype=np.int64)

    def step(self, heatmaps, pafs, tafs):
        """Decode and track one frame: heatmaps (K+1, h, w), PAFs (2*limbs, h, w), TAFs
        (2*links, h, w), float32 at grid resolution."""
        options = self.options
        tafs = np.ascontiguousarray(tafs, dtype=np.float32)
        peaks, offsets = peaks_by_keypoint(heatmaps, self.num_keypoints, options.keypoint_threshold)
        candidates = limb_candidates(
            peaks, offsets, pafs, self.limbs, self.paf_channels, stride=options.stride,
            paf_threshold=options.paf_threshold, paf_min_fraction=options.paf_min_fraction)
        if options.transitivity_alpha < 1.0 and len(self.track_ids):
            candidates = self._reweigh_by_transitivity(candidates, peaks, tafs)
        keypoints, scores = assemble_poses(
            peaks, candidates, self.limbs, self.num_keypoints,
            min_parts=options.min_parts, min_person_score=options.min_person_score)
        ids = self._associate(keypoints, tafs)
        return TrackedPoses(ids=ids, keypoints=keypoints, scores=scores)

    def _reweigh_by_transitivity(self, candidates, peaks, tafs):
        alpha, options = self.options.transitivity_alpha, self.options
        recent = self.track_missing == 0
        previous = self.track_poses[recent]
        if len(previous) == 0 or len(candidates.score) == 0:
            return candidates
        # The tracklet whose same keypoint at t-1 is nearest each peak, within the radius.
        peak_keypoint = peaks[:, 3].astype(np.int64)
        previous_at_peak = previous[:, peak_keypoint]  # (M, P, 3)
        distance = np.hypot(previous_at_peak[..., 0] - peaks[:, 0],
                            previous_at_peak[..., 1] - peaks[:, 1])
        distance[previous_at_peak[..., 2] <= 0] = np.inf
        nearest = distance.argmin(axis=0)
        owned = distance[nearest, np.arange(len(peaks))] <= options.transitivity_radius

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
        taf_scores, _ = score_segments(
            tafs, np.ascontiguousarray(starts), peaks[target_peak, :2],
            self.link_channels[link, 0], self.link_channels[link, 1],
            float(options.stride), float(options.taf_threshold), 0.0)
        score = candidates.score.copy()
        score[has_path] = (1.0 - alpha) * taf_scores + alpha * score[has_path]
        return candidates._replace(score=score)

    def _link_scores(self, keypoints, tafs):
        """(M, N, links) TAF scores from each tracklet's last pose to each person; -1 where a
        link is missing or fails the fraction test."""
        options = self.options
        previous = self.track_poses
        scores = np.full((len(previous), len(keypoints), len(self.link_from)), -1.0, np.float32)
        # Only pairs whose boxes come within the search margin can be linked: keeps the cost
        # linear in the number of people instead of quadratic.
        before, now = _boxes(previous), _boxes(keypoints)
        margin = options.taf_search_margin
        near_track, near_person = np.nonzero(
            (before[:, None, 0] - margin <= now[None, :, 2])
            & (now[None, :, 0] <= before[:, None, 2] + margin)
            & (before[:, None, 1] - margin <= now[None, :, 3])
            & (now[None, :, 1] <= before[:, None, 3] + margin))
        both_present = (previous[near_track][:, self.link_from, 2] > 0) & (
            keypoints[near_person][:, self.link_to, 2] > 0)
        pair, link = np.nonzero(both_present)
        if len(pair) == 0:
            return scores
        track, person = near_track[pair], near_person[pair]
        values, passed = score_segments(
            tafs, previous[track, self.link_from[link], :2], keypoints[person, self.link_to[link], :2],
            self.link_channels[link, 0], self.link_channels[link, 1],
            float(options.stride), float(options.taf_threshold), float(options.taf_min_fraction))
        passed &= values > options.taf_threshold
        scores[track[passed], person[passed], link[passed]] = values[passed]
        return scores

    def _vote(self, keypoints, tafs):
        """Each keypoint of each person votes for the tracklet its best TAF link comes from.
        Returns (N, M) vote counts and summed winning scores."""
        num_tracks, num_people = len(self.track_ids), len(keypoints)
        link_scores = self._link_scores(keypoints, tafs)
        best_into_keypoint = np.full((num_tracks, num_people, self.num_keypoints), -1.0, np.float32)
        for link, target in enumerate(self.link_to):
            np.maximum(best_into_keypoint[:, :, target], link_scores[:, :, link],
                       out=best_into_keypoint[:, :, target])
        winner = best_into_keypoint.argmax(axis=0)  # (N, K)
        winning_score = best_into_keypoint.max(axis=0)
        person, keypoint = np.nonzero(winning_score > 0)
        votes = np.zeros((num_people, num_tracks), dtype=np.int64)
        score_sum = np.zeros((num_people, num_tracks), dtype=np.float64)
        np.add.at(votes, (person, winner[person, keypoint]), 1)
        np.add.at(score_sum, (person, winner[person, keypoint]), winning_score[person, keypoint])
        return votes, score_sum

    def _reidentify(self, keypoints, person_track, claimed):
        """Distance-gated matches of unclaimed persons to unclaimed tracklets."""
        options = self.options
        free_people = np.flatnonzero(person_track < 0)
        free_tracks = np.flatnonzero(~claimed)
        if len(free_people) == 0 or len(free_tracks) == 0:
            return
        tracks, people = self.track_poses[free_tracks], keypoints[free_people]
        steps = (self.track_missing[free_tracks] + 1)[:, None, None]
        predicted = tracks[:, :, :2] + steps * self.track_velocity[free_tracks][:, None, :]
        shared = (tracks[:, None, :, 2] > 0) & (people[None, :, :, 2] > 0)
        distance = np.linalg.norm(predicted[:, None] - people[None, :, :, :2], axis=-1)
        num_shared = shared.sum(axis=-1)
        mean_distance = np.where(shared, distance, 0.0).sum(axis=-1) / np.maximum(num_shared, 1)
        acceptable = (num_shared >= options.reidentify_min_keypoints) & (
            mean_distance <= options.reidentify_distance)
        # Pairs sharing too few keypoints (mean distance 0 by the division) must not sort first.
        mean_distance = np.where(acceptable, mean_distance, np.inf)
        nearest_first = np.unravel_index(np.argsort(mean_distance, axis=None), mean_distance.shape)
        for t, p in zip(*nearest_first):
            if not acceptable[t, p]:
                break
            track, person = free_tracks[t], free_people[p]
            if claimed[track] or person_track[person] >= 0:
                continue
            claimed[track] = True
            person_track[person] = track

    def _associate(self, keypoints, tafs):
        """Track ids for this frame's persons; updates the tracklets."""
        options = self.options
        num_people, num_tracks = len(keypoints), len(self.track_ids)
        person_track = np.full(num_people, -1, dtype=np.int64)
        claimed = np.zeros(num_tracks, dtype=bool)
        if num_people and num_tracks:
            votes, score_sum = self._vote(keypoints, tafs)
            person, track = np.nonzero(votes >= options.min_votes)
            for i in np.lexsort((-score_sum[person, track], -votes[person, track])):
                if person_track[person[i]] < 0 and not claimed[track[i]]:
                    person_track[person[i]] = track[i]
                    claimed[track[i]] = True
            if options.reidentify_by_distance:
                self._reidentify(keypoints, person_track, claimed)

        ids = np.full(num_people, -1, dtype=np.int64)
        matched = person_track >= 0
        ids[matched] = self.track_ids[person_track[matched]]
        self._update_matched(keypoints, person_track, matched)

        keypoint_counts = (keypoints[:, :, 2] > 0).sum(axis=1)
        newcomers = np.flatnonzero(~matched & (keypoint_counts > options.min_keypoints_new))
        ids[newcomers] = np.arange(self.next_id, self.next_id + len(newcomers))
        self.next_id += len(newcomers)

        self.track_missing[~claimed] += 1
        kept = self.track_missing <= options.max_missing
        self.track_ids = np.concatenate([self.track_ids[kept], ids[newcomers]])
        self.track_poses = np.concatenate([self.track_poses[kept], keypoints[newcomers]])
        self.track_age = np.concatenate(
            [self.track_age[kept], np.zeros((len(newcomers), self.num_keypoints), np.int64)])
        self.track_velocity = np.concatenate(
            [self.track_velocity[kept], np.zeros((len(newcomers), 2), np.float32)])
        self.track_missing = np.concatenate(
            [self.track_missing[kept], np.zeros(len(newcomers), dtype=np.int64)])
        return ids

    def _update_matched(self, keypoints, person_track, matched):
        """A matched tracklet takes the person's keypoints; the ones not seen now are remembered,
        moved on at the tracklet's velocity, for up to max_missing frames (for re-identification
        after a partial occlusion)."""
        tracks = person_track[matched]
        new_poses = keypoints[matched]
        old_poses = self.track_poses[tracks]
        seen_now = new_poses[:, :, 2] > 0
        shared = (old_poses[:, :, 2] > 0) & seen_now
        num_shared = shared.sum(axis=1)
        displacement = np.where(shared[..., None], new_poses[:, :, :2] - old_poses[:, :, :2], 0.0)
        steps = (self.track_missing[tracks] + 1)[:, None]
        velocity = np.where(num_shared[:, None] > 0,
                            displacement.sum(axis=1) / np.maximum(num_shared, 1)[:, None] / steps,
                            self.track_velocity[tracks])
        remembered = old_poses.copy()
        remembered[:, :, :2] += steps[:, :, None] * velocity[:, None, :]
        age = self.track_age[tracks] + steps
        remembered[age > self.options.max_missing] = 0.0
        self.track_poses[tracks] = np.where(seen_now[..., None], new_poses, remembered)
        self.track_age[tracks] = np.where(seen_now, 0, age)
        self.track_velocity[tracks] = velocity
        self.track_missing[tracks] = 0
