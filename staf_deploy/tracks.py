"""The tracker: poses + TAFs -> identities, with re-acquisition of people lost for a while.

Per frame, after the decoder (staf_deploy.poses.Decoder) has made the poses: each person takes
the id most of its keypoints' best TAF links point to; a tracklet the TAFs did not claim can
still take a person found where it was predicted to be (its last pose moved on at its last
velocity), or, once it has been lost for a frame or more, one that looks the same (colour
histograms of torso and legs, staf_deploy.appearance). A tracklet unseen for longer than
`reacquire_seconds` ends. Positions are in grid coordinates (cell (i, j) centred at x=j, y=i),
time in seconds.
"""

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from staf_deploy.appearance import similarity
from staf_deploy.kernels import score_pose_links


@dataclass(frozen=True)
class TrackerOptions:
    """Every threshold of the tracker. Distances are in grid cells (x stride = input px)."""

    # TAF line integral: a link counts when taf_min_fraction of its samples exceed taf_threshold
    # (OpenPose's STAF: 0.05 and 95 %).
    taf_threshold: float = 0.05
    taf_min_fraction: float = 0.95
    # TAF links are only scored between a tracklet and a person whose keypoint boxes come within
    # this many grid cells of each other (a TAF link spans at most a limb plus a frame's motion).
    taf_search_margin: float = 6.0
    # Nor is a link scored that is longer than max_link_length times the tracklet's size (the
    # larger side of its keypoint box) plus link_slack cells: a TAF link spans a limb plus a
    # frame's motion. In a crowd the links between near neighbours are most of the work.
    max_link_length: float = 1.0
    link_slack: float = 2.0
    # A person takes a tracklet's id with at least min_votes keypoint votes; an unmatched person
    # with more than min_keypoints_new keypoints starts a tracklet (OpenPose's STAF: 5 and 5).
    min_votes: int = 5
    min_keypoints_new: int = 5
    # Re-acquisition: seconds a tracklet no person matched is kept, to be matched again (by
    # position or by looks). 0 = OpenPose's STAF, which deletes it at once.
    reacquire_seconds: float = 2.0
    # Frames a matched tracklet remembers (moved on at its velocity) keypoints it no longer sees.
    keypoint_memory: int = 10
    # Re-identification by position, for tracklets the TAF votes did not claim (a person back
    # from an occlusion, whose previous-frame TAF is gone): an unclaimed person whose keypoints
    # lie within reidentify_distance on average of the tracklet's predicted pose, over at least
    # reidentify_min_keypoints shared keypoints. The gate grows by reidentify_spread tracklet
    # heights per second lost: the longer the gap, the less the prediction is worth.
    reidentify_by_distance: bool = True
    reidentify_distance: float = 3.0
    reidentify_min_keypoints: int = 3
    reidentify_spread: float = 0.5
    # Re-identification by looks (when the pipeline computes appearances), for tracklets lost
    # for a frame or more: a person whose appearance similarity (Bhattacharyya coefficient of
    # the colour histograms, 1 = same) is at least appearance_similarity and who is within
    # appearance_reach tracklet heights per second lost (plus one height) of where the tracklet
    # was last seen.
    appearance_similarity: float = 0.85
    appearance_reach: float = 1.5
    # At a shot change the recurrent state is reset. Keep the tracklets (True) for
    # re-identification by looks only (positions mean nothing after a true cut), or drop them.
    keep_tracks_at_shot_change: bool = True


def keypoint_boxes(poses):
    """(N, 4) [x0, y0, x1, y1] around each pose's present keypoints; empty poses get an empty box."""
    present = poses[:, :, 2] > 0
    x, y = poses[:, :, 0], poses[:, :, 1]
    return np.stack([np.where(present, x, np.inf).min(axis=1, initial=np.inf),
                     np.where(present, y, np.inf).min(axis=1, initial=np.inf),
                     np.where(present, x, -np.inf).max(axis=1, initial=-np.inf),
                     np.where(present, y, -np.inf).max(axis=1, initial=-np.inf)], axis=1)



def _extents(poses):
    """(N,) height and (N,) larger side of each pose's keypoint box (the height at least 1)."""
    boxes = np.nan_to_num(keypoint_boxes(poses), neginf=0.0, posinf=0.0)
    height = boxes[:, 3] - boxes[:, 1]
    return np.maximum(height, 1.0), np.maximum(height, boxes[:, 2] - boxes[:, 0])


def _centres(poses):
    boxes = keypoint_boxes(poses)
    return np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2], axis=1)


class Detections(NamedTuple):
    """One frame's decoded people, the tracker's input."""
    keypoints: np.ndarray  # (N, K, 3) float32 [x_grid, y_grid, confidence], zeros where missing
    scores: np.ndarray  # (N,) float32
    appearance: np.ndarray | None = None  # (N, parts, bins) from staf_deploy.appearance.describe


@dataclass
class TrackedPoses:
    """One frame's tracked people, strongest first."""
    ids: np.ndarray        # (N,) int64 track ids; -1 for a person neither matched nor new
    keypoints: np.ndarray  # (N, K, 3) float32 [x_grid, y_grid, confidence], zeros where missing
    scores: np.ndarray     # (N,) float32


@dataclass
class Tracklets:
    """Every tracklet's state, one row per tracklet in each array."""
    ids: np.ndarray  # (M,) int64
    poses: np.ndarray  # (M, K, 3) float32: the last pose, remembered keypoints moved on
    age: np.ndarray  # (M, K) int64: frames since each keypoint was seen
    velocity: np.ndarray  # (M, 2) float32 grid cells per frame
    missing: np.ndarray  # (M,) int64 frames since last matched
    last_seen: np.ndarray  # (M,) float64 seconds
    height: np.ndarray  # (M,) float32 of the last pose's keypoint box (at least 1)
    size: np.ndarray  # (M,) float32 larger side of that box
    after_cut: np.ndarray  # (M,) bool: last seen before the latest shot change
    looks: np.ndarray | None  # (M, parts, bins) float32 once appearances come; None until then

    @classmethod
    def new(cls, ids, poses, time, looks=None):
        """Tracklets starting now from these poses (N, K, 3)."""
        count, num_keypoints = poses.shape[:2]
        height, size = _extents(poses)
        return cls(ids=np.asarray(ids, np.int64), poses=poses,
                   age=np.zeros((count, num_keypoints), np.int64),
                   velocity=np.zeros((count, 2), np.float32), missing=np.zeros(count, np.int64),
                   last_seen=np.full(count, time, np.float64), height=height, size=size,
                   after_cut=np.zeros(count, bool), looks=looks)

    def __len__(self):
        return len(self.ids)

    def select(self, rows):
        """The tracklets at `rows` (a boolean mask or indices)."""
        return Tracklets(**{name: None if value is None else value[rows]
                            for name, value in self._arrays()})

    def concatenate(self, other):
        """These tracklets, then `other`'s; looks that one side lacks are zeros."""
        def joined(mine, theirs):
            if mine is None and theirs is None:
                return None
            if mine is None:
                mine = np.zeros((len(self), *theirs.shape[1:]), theirs.dtype)
            if theirs is None:
                theirs = np.zeros((len(other), *mine.shape[1:]), mine.dtype)
            return np.concatenate([mine, theirs])
        return Tracklets(**{name: joined(value, getattr(other, name))
                            for name, value in self._arrays()})

    def _arrays(self):
        return [(field.name, getattr(self, field.name)) for field in fields(self)]


class PoseTracker:
    """Online identities for decoded poses, carried by the TAFs and re-acquired after a gap.

    `taf_links` lists (keypoint at t-1, keypoint at t) per TAF link, link i in TAF channels
    (2i, 2i+1), as `staf_deploy.skeletons.taf_links` makes them; `stride` is the network's (the
    line integral's sample count is taken in input pixels). Both come from the model card.
    The caller (staf_deploy.pipeline) owns the clock and says when a shot changes.
    """

    def __init__(self, num_keypoints, taf_links, stride, options=TrackerOptions()):
        self.options = options
        self.stride = stride
        self.num_keypoints = num_keypoints
        links = np.asarray(taf_links, dtype=np.int64).reshape(-1, 2)
        self.link_from, self.link_to = links[:, 0], links[:, 1]
        self.next_id = 0
        self.reset()

    @classmethod
    def from_card(cls, card, options=TrackerOptions()):
        """The tracker for a staf_deploy.card.ModelCard's skeleton, TAF links and stride."""
        return cls(len(card.skeleton.keypoints), card.taf_links, card.stride, options)

    def reset(self):
        """Forget every tracklet (a new video). Ids keep counting up, so an id is never reused
        within one tracker."""
        self.tracks = Tracklets.new([], np.zeros((0, self.num_keypoints, 3), np.float32), 0.0)

    def shot_change(self):
        """A new shot starts: TAFs and positions no longer link to the tracklets. They are kept
        for re-identification by looks, or dropped (options.keep_tracks_at_shot_change)."""
        if not self.options.keep_tracks_at_shot_change:
            self.reset()
            return
        self.tracks.after_cut[:] = True
        self.tracks.velocity[:] = 0.0

    def rescale(self, factor):
        """The network's grid changed by `factor` (new cells per old cell, as when the input
        height changes): every tracklet's positions, velocities and sizes move to the new grid."""
        tracks = self.tracks
        found = tracks.poses[:, :, 2] > 0
        tracks.poses[:, :, :2] = np.where(found[..., None],
                                          (tracks.poses[:, :, :2] + 0.5) * factor - 0.5, 0.0)
        tracks.velocity *= factor
        tracks.height *= factor
        tracks.size *= factor

    def previous_poses(self):
        """(M, K, 3) poses of the tracklets matched in the last frame of this shot: the
        decoder's input for transitivity."""
        tracks = self.tracks
        return tracks.poses[(tracks.missing == 0) & ~tracks.after_cut]

    def update(self, detections, tafs, time):
        """Identities for one frame's Detections: TAFs (2*links, h, w) at grid resolution (None
        on the first frame of a shot: nothing to link to), time in seconds."""
        appearance = detections.appearance
        if appearance is not None and self.tracks.looks is None:
            self.tracks.looks = np.zeros((len(self.tracks), *appearance.shape[1:]), np.float32)
        ids = self._associate(detections.keypoints, tafs, time, appearance)
        return TrackedPoses(ids=ids, keypoints=detections.keypoints, scores=detections.scores)

    def _recent(self):
        """Tracklets TAFs may link to: seen within keypoint_memory frames, in this shot."""
        return (self.tracks.missing <= self.options.keypoint_memory) & ~self.tracks.after_cut

    def _links(self, keypoints, tafs, linkable):
        """The TAF links that pass, from each linkable tracklet's last pose to each person:
        (track, person, link, score) arrays."""
        options = self.options
        previous = self.tracks.poses
        # Only pairs whose boxes come within the search margin can be linked: keeps the cost
        # linear in the number of people instead of quadratic.
        before, now = keypoint_boxes(previous), keypoint_boxes(keypoints)
        margin = options.taf_search_margin
        near_track, near_person = np.nonzero(
            linkable[:, None]
            & (before[:, None, 0] - margin <= now[None, :, 2])
            & (now[None, :, 0] <= before[:, None, 2] + margin)
            & (before[:, None, 1] - margin <= now[None, :, 3])
            & (now[None, :, 1] <= before[:, None, 3] + margin))
        reach = options.max_link_length * self.tracks.size[near_track] + options.link_slack
        pair, link, values = score_pose_links(
            tafs, previous, np.ascontiguousarray(keypoints, dtype=np.float32), near_track,
            near_person, self.link_from, self.link_to, reach, float(self.stride),
            float(options.taf_threshold), float(options.taf_min_fraction))
        return near_track[pair], near_person[pair], link, values

    def _vote(self, keypoints, tafs):
        """Each keypoint of each person votes for the tracklet its best TAF link comes from.
        Returns (N, M) vote counts and summed winning scores."""
        num_tracks, num_people = len(self.tracks.ids), len(keypoints)
        votes = np.zeros((num_people, num_tracks), dtype=np.int64)
        score_sum = np.zeros((num_people, num_tracks), dtype=np.float64)
        track, person, link, values = self._links(keypoints, tafs, self._recent())
        if len(track) == 0:
            return votes, score_sum
        # The best link into each (person, keypoint): the first of its run, strongest first.
        into = person * self.num_keypoints + self.link_to[link]
        order = np.lexsort((-values, into))
        best = order[np.r_[True, into[order][1:] != into[order][:-1]]]
        np.add.at(votes, (person[best], track[best]), 1)
        np.add.at(score_sum, (person[best], track[best]), values[best])
        return votes, score_sum

    def _reidentify(self, keypoints, person_track, claimed, time):
        """Distance-gated matches of unclaimed persons to unclaimed tracklets of this shot."""
        options = self.options
        free_people = np.flatnonzero(person_track < 0)
        free_tracks = np.flatnonzero(~claimed & ~self.tracks.after_cut)
        if len(free_people) == 0 or len(free_tracks) == 0:
            return
        tracks, people = self.tracks.poses[free_tracks], keypoints[free_people]
        steps = (self.tracks.missing[free_tracks] + 1)[:, None, None]
        predicted = tracks[:, :, :2] + steps * self.tracks.velocity[free_tracks][:, None, :]
        shared = (tracks[:, None, :, 2] > 0) & (people[None, :, :, 2] > 0)
        distance = np.linalg.norm(predicted[:, None] - people[None, :, :, :2], axis=-1)
        num_shared = shared.sum(axis=-1)
        mean_distance = np.where(shared, distance, 0.0).sum(axis=-1) / np.maximum(num_shared, 1)
        lost_for = time - self.tracks.last_seen[free_tracks]
        gate = options.reidentify_distance + options.reidentify_spread * \
            self.tracks.height[free_tracks] * np.maximum(lost_for, 0.0)
        acceptable = (num_shared >= options.reidentify_min_keypoints) & (
            mean_distance <= gate[:, None])
        # Pairs sharing too few keypoints (mean distance 0 by the division) must not sort first.
        self._greedy(np.where(acceptable, mean_distance, np.inf), acceptable, free_tracks,
                     free_people, person_track, claimed)

    def _reidentify_by_looks(self, keypoints, appearance, person_track, claimed, time):
        """Appearance matches of unclaimed persons to tracklets lost for a frame or more."""
        options = self.options
        free_people = np.flatnonzero(person_track < 0)
        lost = (self.tracks.missing >= 1) | self.tracks.after_cut
        free_tracks = np.flatnonzero(~claimed & lost)
        if len(free_people) == 0 or len(free_tracks) == 0:
            return
        alike = similarity(self.tracks.looks[free_tracks], appearance[free_people])  # (T, P)
        moved = np.linalg.norm(_centres(self.tracks.poses)[free_tracks][:, None]
                               - _centres(keypoints[free_people])[None], axis=-1)
        lost_for = time - self.tracks.last_seen[free_tracks]
        reach = self.tracks.height[free_tracks] * (1.0 + options.appearance_reach * lost_for)
        within = (moved <= reach[:, None]) | self.tracks.after_cut[free_tracks][:, None]
        acceptable = within & (alike >= options.appearance_similarity)
        self._greedy(np.where(acceptable, -alike, np.inf), acceptable, free_tracks, free_people,
                     person_track, claimed)

    @staticmethod
    def _greedy(cost, acceptable, tracks, people, person_track, claimed):
        """Match (tracks[t], people[p]) pairs cheapest first, each at most once."""
        order = np.unravel_index(np.argsort(cost, axis=None, kind="stable"), cost.shape)
        for t, p in zip(*order):
            if not acceptable[t, p]:
                break
            track, person = tracks[t], people[p]
            if claimed[track] or person_track[person] >= 0:
                continue
            claimed[track] = True
            person_track[person] = track

    def _associate(self, keypoints, tafs, time, appearance):
        """Track ids for this frame's persons; updates the tracklets."""
        options = self.options
        num_people, num_tracks = len(keypoints), len(self.tracks.ids)
        person_track = np.full(num_people, -1, dtype=np.int64)
        claimed = np.zeros(num_tracks, dtype=bool)
        if num_people and num_tracks:
            if tafs is not None:
                votes, score_sum = self._vote(keypoints, np.ascontiguousarray(tafs, np.float32))
                person, track = np.nonzero(votes >= options.min_votes)
                for i in np.lexsort((-score_sum[person, track], -votes[person, track])):
                    if person_track[person[i]] < 0 and not claimed[track[i]]:
                        person_track[person[i]] = track[i]
                        claimed[track[i]] = True
            if options.reidentify_by_distance:
                self._reidentify(keypoints, person_track, claimed, time)
            if appearance is not None:
                self._reidentify_by_looks(keypoints, appearance, person_track, claimed, time)

        ids = np.full(num_people, -1, dtype=np.int64)
        matched = person_track >= 0
        ids[matched] = self.tracks.ids[person_track[matched]]
        self._update_matched(keypoints, person_track, matched, time, appearance)

        keypoint_counts = (keypoints[:, :, 2] > 0).sum(axis=1)
        newcomers = np.flatnonzero(~matched & (keypoint_counts > options.min_keypoints_new))
        ids[newcomers] = np.arange(self.next_id, self.next_id + len(newcomers))
        self.next_id += len(newcomers)

        self.tracks.missing[~claimed] += 1
        kept = claimed | (time - self.tracks.last_seen <= options.reacquire_seconds)
        if options.reacquire_seconds <= 0:
            kept = claimed
        if len(newcomers) or not kept.all():
            self.tracks = self.tracks.select(kept).concatenate(Tracklets.new(
                ids[newcomers], keypoints[newcomers], time,
                None if appearance is None else appearance[newcomers]))
        return ids

    def _update_matched(self, keypoints, person_track, matched, time, appearance):
        """A matched tracklet takes the person's keypoints; the ones not seen now are remembered,
        moved on at the tracklet's velocity, for up to keypoint_memory frames (for
        re-identification after a partial occlusion). Its looks are a running average."""
        rows = person_track[matched]
        new_poses = keypoints[matched]
        old_poses = self.tracks.poses[rows]
        seen_now = new_poses[:, :, 2] > 0
        shared = (old_poses[:, :, 2] > 0) & seen_now & ~self.tracks.after_cut[rows][:, None]
        num_shared = shared.sum(axis=1)
        displacement = np.where(shared[..., None], new_poses[:, :, :2] - old_poses[:, :, :2], 0.0)
        steps = (self.tracks.missing[rows] + 1)[:, None]
        velocity = np.where(num_shared[:, None] > 0,
                            displacement.sum(axis=1) / np.maximum(num_shared, 1)[:, None] / steps,
                            self.tracks.velocity[rows])
        remembered = old_poses.copy()
        remembered[:, :, :2] += steps[:, :, None] * velocity[:, None, :]
        age = self.tracks.age[rows] + steps
        forgotten = (age > self.options.keypoint_memory) | self.tracks.after_cut[rows][:, None]
        remembered[forgotten] = 0.0
        self.tracks.poses[rows] = np.where(seen_now[..., None], new_poses, remembered)
        self.tracks.age[rows] = np.where(seen_now, 0, age)
        self.tracks.velocity[rows] = velocity
        self.tracks.missing[rows] = 0
        self.tracks.last_seen[rows] = time
        self.tracks.height[rows], self.tracks.size[rows] = _extents(new_poses)
        self.tracks.after_cut[rows] = False
        if appearance is not None and len(rows):
            new_looks = appearance[matched]
            old_looks = self.tracks.looks[rows]
            seen = new_looks.sum(axis=-1, keepdims=True) > 0
            known = old_looks.sum(axis=-1, keepdims=True) > 0
            self.tracks.looks[rows] = np.where(
                seen, np.where(known, 0.8 * old_looks + 0.2 * new_looks, new_looks), old_looks)
