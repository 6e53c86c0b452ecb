"""Decoder + tracker on exact fields rendered from known poses: every keypoint, every identity.

On exact fields the expected output is fully determined: each connected part (over the limbs
between visible keypoints) of a person with at least min_parts keypoints is one decoded person,
its keypoints within 1.5 input pixels (1.5 / 8 grid cells); each person keeps the id it was given
on first sight, no id goes to two people, and a person with more than min_keypoints_new
connected keypoints is tracked.
"""

import functools
from dataclasses import dataclass, field, fields

import numpy as np
import pytest

import oracle_sequences as oracle
from staf_deploy.card import Skeleton
from staf_deploy.pipeline import ASSUMED_FPS
from staf_deploy.poses import Decoder, DecoderOptions
from staf_deploy.skeletons import taf_links
from staf_deploy.tracks import Detections, PoseTracker, TrackerOptions, Tracklets
from staf_export.field_rendering import render_segment_field

TOLERANCE = 1.5 / 8


class DecodeAndTrack:
    """The Decoder and the PoseTracker on one frame's exact fields, as the pipeline joins them;
    frames given no time are ASSUMED_FPS apart, as the pipeline's clock makes them."""

    def __init__(self, links, options=TrackerOptions(), skeleton=oracle.SKELETON,
                 decoder_options=DecoderOptions()):
        skeleton = Skeleton.from_dict(skeleton)
        self.decoder = Decoder(skeleton, oracle.STRIDE, decoder_options, links)
        self.tracker = PoseTracker(len(skeleton.keypoints), links, oracle.STRIDE, options)
        self.frames = 0

    def step(self, heatmaps, pafs, tafs, time=None):
        poses = self.decoder(heatmaps, pafs, tafs, self.tracker.previous_poses())
        time = self.frames / ASSUMED_FPS if time is None else time
        self.frames += 1
        return self.tracker.update(Detections(poses.keypoints, poses.scores), tafs, time)

    def reset(self):
        self.tracker.reset()
        self.frames = 0


@functools.lru_cache(maxsize=None)
def scenario_fields(name, topology):
    walkers, num_frames = getattr(oracle, name)()
    poses = oracle.sequence_poses(walkers, num_frames)
    links = taf_links(oracle.SKELETON, topology)
    return poses, links, list(oracle.sequence_fields(poses, links))


def track(name, topology, options=TrackerOptions(), decoder_options=DecoderOptions()):
    poses, links, fields = scenario_fields(name, topology)
    tracker = DecodeAndTrack(links, options, decoder_options=decoder_options)
    return poses, [tracker.step(*frame) for frame in fields]


def connected_parts(visible, limbs):
    """Connected sets of visible keypoints over the limbs joining two visible keypoints."""
    parent = list(range(len(visible)))

    def root(k):
        while parent[k] != k:
            k = parent[k]
        return k

    for a, b in limbs:
        if visible[a] and visible[b]:
            parent[root(a)] = root(b)
    parts = {}
    for k in np.flatnonzero(visible):
        parts.setdefault(root(k), set()).add(int(k))
    return sorted(parts.values(), key=len, reverse=True)


@dataclass
class Report:
    max_error: float = 0.0
    missed: list = field(default_factory=list)           # (frame, person, keypoints)
    false_positives: list = field(default_factory=list)  # (frame, output index)
    id_switches: list = field(default_factory=list)      # (frame, person, first id, id now)
    shared_ids: list = field(default_factory=list)       # (frame, id, people)
    untracked: list = field(default_factory=list)        # (frame, person)
    tracked_frames: int = 0
    first_ids: dict = field(default_factory=dict)


def evaluate(poses, outputs, options=TrackerOptions()):
    limbs = oracle.SKELETON["limbs"]
    report = Report()
    owner_of_id = {}
    for t, (truth, out) in enumerate(zip(poses, outputs)):
        present = out.keypoints[:, :, 2] > 0
        matched = set()
        for person, pose in enumerate(truth):
            for rank, part in enumerate(connected_parts(pose[:, 2] > 0, limbs)):
                if len(part) < DecoderOptions().min_parts:
                    continue
                keypoints = sorted(part)
                candidates = [o for o in range(len(out.ids))
                              if set(np.flatnonzero(present[o])) == part]
                errors = [np.linalg.norm(out.keypoints[o, keypoints, :2] - pose[keypoints, :2],
                                         axis=1).max() for o in candidates]
                if not errors or min(errors) >= TOLERANCE:
                    report.missed.append((t, person, keypoints))
                    continue
                o = candidates[int(np.argmin(errors))]
                matched.add(o)
                report.max_error = max(report.max_error, min(errors))
                track_id = int(out.ids[o])
                if track_id < 0:
                    if rank == 0 and len(part) > options.min_keypoints_new:
                        report.untracked.append((t, person))
                    continue
                report.tracked_frames += 1
                first = report.first_ids.setdefault(person, track_id)
                if first != track_id:
                    report.id_switches.append((t, person, first, track_id))
                if owner_of_id.setdefault(track_id, person) != person:
                    report.shared_ids.append((t, track_id, (owner_of_id[track_id], person)))
        report.false_positives += [(t, o) for o in range(len(out.ids)) if o not in matched]
        ids = out.ids[out.ids >= 0]
        if len(set(ids.tolist())) != len(ids):
            report.shared_ids.append((t, ids.tolist(), "in one frame"))
    return report


def assert_perfect(report, num_people):
    assert report.missed == []
    assert report.false_positives == []
    assert report.max_error < TOLERANCE
    assert report.id_switches == []
    assert report.shared_ids == []
    assert report.untracked == []
    assert sorted(report.first_ids) == list(range(num_people))


SCENARIOS = ["crossing", "enter_leave_still", "still_person_occluded", "parallel_walkers", "crowd"]


@pytest.mark.parametrize("name", SCENARIOS)
def test_topology_b_recovers_every_keypoint_and_identity(name):
    poses, outputs = track(name, "B")
    report = evaluate(poses, outputs)
    assert_perfect(report, poses.shape[1])
    assert report.tracked_frames > 0.8 * len(poses) * poses.shape[1] * 0.5


def test_the_scenarios_hold_what_they_claim():
    crossing, _, _ = scenario_fields("crossing", "B")
    hidden = (crossing[:, 1, :, 2] == 0).all(axis=1)
    assert 2 <= hidden.sum() <= 5 and not hidden[0] and not hidden[-1]
    entering, _, _ = scenario_fields("enter_leave_still", "B")
    counts = entering[:, :, :, 2].sum(axis=2)
    assert counts[0, 0] == 0 and counts[-1, 0] == 18 and counts[0, 1] == 18 and counts[-1, 1] == 0
    np.testing.assert_array_equal(entering[0, 2, :, :2], entering[-1, 2, :, :2])  # standing still
    crowd, _, _ = scenario_fields("crowd", "B")
    assert crowd.shape[1] == 6 and (crowd[:, :, :, 2].sum(axis=2) == 0).any()


def test_taf_votes_alone_carry_identity_with_topology_a_and_b():
    # No occlusion memory, no distance fallback: OpenPose's STAF tracker, on moving people.
    baseline = TrackerOptions(reacquire_seconds=0.0, reidentify_by_distance=False)
    for topology in ("A", "B"):
        poses, outputs = track("parallel_walkers", topology, baseline)
        assert_perfect(evaluate(poses, outputs, baseline), poses.shape[1])


def test_topology_a_cannot_follow_a_still_person_by_taf_alone():
    # A keypoint that does not move has no k -> k TAF; the distance fallback covers it.
    taf_only = TrackerOptions(reidentify_by_distance=False)
    poses, outputs = track("enter_leave_still", "A", taf_only)
    assert evaluate(poses, outputs, taf_only).id_switches != []
    poses, outputs = track("enter_leave_still", "A")
    assert_perfect(evaluate(poses, outputs), poses.shape[1])


@pytest.mark.parametrize("name", ["crossing", "still_person_occluded"])
def test_occlusion_memory_keeps_the_id_of_a_hidden_person(name):
    poses, outputs = track(name, "B", TrackerOptions(reacquire_seconds=0.0))
    report = evaluate(poses, outputs)
    assert report.id_switches != []  # deleted at once, back with a new id
    poses, outputs = track(name, "B", TrackerOptions())
    assert_perfect(evaluate(poses, outputs), poses.shape[1])


def test_transitivity_keeps_exact_fields_exact():
    poses, outputs = track("crowd", "B", decoder_options=DecoderOptions(transitivity_alpha=0.5))
    assert_perfect(evaluate(poses, outputs), poses.shape[1])


def test_reset_forgets_tracklets_and_keeps_ids_counting():
    poses, links, fields = scenario_fields("parallel_walkers", "B")
    tracker = DecodeAndTrack(links)
    before = [tracker.step(*frame) for frame in fields[:5]]
    tracker.reset()
    heatmaps, pafs, _ = fields[5]
    after = tracker.step(heatmaps, pafs, np.zeros_like(fields[5][2]))
    seen = sorted(set(np.concatenate([out.ids for out in before]).tolist()) - {-1})
    assert seen == [0, 1, 2] and len(after.ids) == 3
    assert sorted(after.ids.tolist()) == [3, 4, 5]


def test_output_types():
    poses, links, fields = scenario_fields("parallel_walkers", "B")
    out = DecodeAndTrack(links).step(*fields[0])
    assert out.ids.dtype == np.int64 and out.keypoints.dtype == np.float32
    assert out.scores.dtype == np.float32
    assert out.keypoints.shape == (len(out.ids), 18, 3) and out.scores.shape == (len(out.ids),)
    assert (out.keypoints[out.keypoints[:, :, 2] == 0] == 0).all()


def test_transitivity_resolves_an_ambiguous_paf():
    # Two people side by side. In the last frame the right forearm PAF also draws a stronger
    # false limb from A's elbow to B's wrist: PAF alone gives A the wrong wrist; reweighed with
    # the TAF from A's elbow a frame earlier, the true forearm wins.
    walkers = [oracle.Walker(x=28, feet_y=40, height=16, vx=1.0),
               oracle.Walker(x=46, feet_y=40, height=16, vx=1.0)]
    poses = oracle.sequence_poses(walkers, 3)
    links = taf_links(oracle.SKELETON, "B")
    fields = list(oracle.sequence_fields(poses, links))
    heatmaps, pafs, tafs = fields[-1]
    elbow, wrist = 3, 4
    channels = oracle.SKELETON["paf_channels"][oracle.SKELETON["limbs"].index([elbow, wrist])]
    false_limb = render_segment_field(poses[-1, :1, elbow, :2], poses[-1, 1:, wrist, :2],
                                      oracle.GRID_HW, oracle.LIMB_WIDTH)
    ambiguous = pafs.copy()
    ambiguous[channels] = np.where(pafs[channels] != 0, 0.9 * pafs[channels], false_limb)

    def wrist_of_a(alpha):
        # The false forearm is longer than a third of the picture's height, which the decoder
        # would not even score: let it, to see what transitivity does.
        tracker = DecodeAndTrack(links, decoder_options=DecoderOptions(
            max_limb_length=1.0, transitivity_alpha=alpha))
        for frame in fields[:-1]:
            tracker.step(*frame)
        out = tracker.step(heatmaps, ambiguous, tafs)
        person_a = np.argmin(np.abs(out.keypoints[:, 1, 0] - poses[-1, 0, 1, 0]))  # by the neck
        return out.keypoints[person_a, wrist, :2]

    a_wrist, b_wrist = poses[-1, 0, wrist, :2], poses[-1, 1, wrist, :2]
    assert np.linalg.norm(wrist_of_a(1.0) - b_wrist) < TOLERANCE
    assert np.linalg.norm(wrist_of_a(0.5) - a_wrist) < TOLERANCE


def test_distance_fallback_is_not_blocked_by_a_tracklet_sharing_no_keypoints():
    from staf_deploy.skeletons import SKELETONS

    skeleton = SKELETONS["COCO-18"]
    tracker = PoseTracker(len(skeleton["keypoints"]), taf_links(skeleton, "B"), 8)
    upper = np.zeros((1, 18, 3), np.float32)
    upper[0, :8] = [[10, 5, 1], [10, 7, 1], [9, 7, 1], [9, 9, 1], [9, 11, 1], [11, 7, 1],
                    [11, 9, 1], [11, 11, 1]]
    legs = np.zeros((1, 18, 3), np.float32)
    legs[0, 8:14] = [[30, 12, 1], [30, 15, 1], [30, 18, 1], [32, 12, 1], [32, 15, 1],
                     [32, 18, 1]]
    tracker.tracks = Tracklets.new([7, 8], np.concatenate([legs, upper]), 0.0)
    person_track = np.array([-1])
    claimed = np.zeros(2, bool)
    tracker._reidentify(upper + [[0.5, 0, 0]], person_track, claimed, 0.04)
    assert person_track.tolist() == [1] and claimed.tolist() == [False, True]


def hidden_for(frames, start=10, num_frames=50):
    """A walker, and a second one hidden from frame `start` for `frames` frames; the hidden one
    walks on unseen and comes back where it was heading."""
    walkers = [oracle.Walker(x=10, feet_y=42, height=16, vx=0.6),
               oracle.Walker(x=40, feet_y=30, height=13, vx=0.3, gait=0.2)]
    poses = oracle.sequence_poses(walkers, num_frames)
    poses[start:start + frames, 1, :, 2] = 0
    links = taf_links(oracle.SKELETON, "B")
    return poses, links, list(oracle.sequence_fields(poses, links))


def test_a_person_hidden_for_30_frames_keeps_their_id_and_is_not_invented_meanwhile():
    poses, links, fields = hidden_for(30)
    tracker = DecodeAndTrack(links)
    outputs = [tracker.step(*frame) for frame in fields]  # at 25 fps: 1.2 s hidden
    report = evaluate(poses, outputs)
    assert_perfect(report, 2)
    ids_per_frame = [sorted(out.ids.tolist()) for out in outputs]
    # Reported with the gap, nothing invented in it.
    assert all(ids == [report.first_ids[0]] for ids in ids_per_frame[10:40])
    assert ids_per_frame[40:] == [[0, 1]] * 10
    # Without re-acquisition (OpenPose's rule) the person comes back under a new id.
    tracker = DecodeAndTrack(links, TrackerOptions(reacquire_seconds=0.0))
    assert evaluate(poses, [tracker.step(*frame) for frame in fields]).id_switches != []


def test_reacquisition_is_counted_in_seconds_not_frames():
    poses, links, fields = hidden_for(30)
    for fps, same_id in ((25.0, True), (10.0, False)):  # 1.2 s, then 3 s hidden
        tracker = DecodeAndTrack(links)
        outputs = [tracker.step(*frame, time=t / fps) for t, frame in enumerate(fields)]
        assert (evaluate(poses, outputs).id_switches == []) == same_id


def test_an_id_is_never_held_by_two_people_after_a_shot_change():
    # At a shot change the tracklets are kept for re-identification by looks only: with no
    # looks given, everyone after the change gets a new id, and no id is shared.
    poses, links, fields = scenario_fields("parallel_walkers", "B")
    tracker = DecodeAndTrack(links)
    before = [tracker.step(*frame) for frame in fields[:5]]
    tracker.tracker.shot_change()
    heatmaps, pafs, _ = fields[5]
    after = tracker.step(heatmaps, pafs, None)
    assert sorted(after.ids.tolist()) == [3, 4, 5]
    assert len(tracker.tracker.tracks) == 6  # the old ones are still there, to be re-identified
    assert set(before[-1].ids.tolist()) == {0, 1, 2}


def test_tracklets_select_and_concatenate_every_array():
    def standing(count):
        poses = np.zeros((count, 18, 3), np.float32)
        poses[:, :4] = [[10, 5, 1], [10, 7, 1], [10, 9, 1], [10, 11, 1]]
        return poses

    first = Tracklets.new([1, 2], standing(2), 0.5)
    looks = np.ones((1, 2, 4), np.float32)
    joined = first.select(np.array([False, True])).concatenate(
        Tracklets.new([3], standing(1), 1.0, looks))
    assert joined.ids.tolist() == [2, 3] and joined.last_seen.tolist() == [0.5, 1.0]
    assert all(len(getattr(joined, array.name)) == 2 for array in fields(joined))
    assert joined.height.tolist() == [6.0, 6.0] and joined.poses.dtype == np.float32
    # Looks the first tracklets never had are zeros beside the new one's.
    np.testing.assert_array_equal(joined.looks, np.concatenate([np.zeros_like(looks), looks]))
