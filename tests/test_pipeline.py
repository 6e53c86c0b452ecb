"""The Tracker pipeline (network step -> decoder -> tracker -> results) on a tiny step graph that
plays back exact fields: coordinates through the padding, shot-change wiring, identities."""

import os
from types import SimpleNamespace

import numpy as np
import pytest

import oracle_sequences as oracle
import synthetic_footage as synthetic
from conftest import FRAME_HW, SHARED_DATA, frames_from
from staf_deploy.card import Skeleton
from staf_deploy.pipeline import TrackOptions, Tracker
from staf_deploy.skeletons import taf_links
from staf_deploy.step import Mirror
from tiny_step import make_step_graph

CAM01, CAM02 = SHARED_DATA / "cam01.mp4", SHARED_DATA / "cam02.mp4"
needs_data = pytest.mark.skipif(not os.path.exists(CAM01), reason="shared sample videos not present")


def walker_poses(num_frames):
    return oracle.sequence_poses([oracle.Walker(x=20, feet_y=40, height=20, vx=1.0)], num_frames)


@pytest.fixture(scope="module")
def one_walker(tmp_path_factory):
    poses = walker_poses(24)
    return poses, make_step_graph(tmp_path_factory.mktemp("graph") / "walker.onnx", poses)


def test_keypoints_come_back_in_source_pixels_through_the_padding(one_walker):
    poses, graph = one_walker
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0]))
    frames = [np.full((*FRAME_HW, 3), 90, np.uint8)] * 5
    results = list(tracker.track(frames, fps=25.0))
    assert [r.index for r in results] == list(range(5))
    assert results[2].time == pytest.approx(0.08)
    for result, truth in zip(results, poses):
        assert [p.id for p in result.people] == [0]
        found = result.people[0].keypoints
        # Grid cell (i, j) is the centre of its 8 x 8 block: x_source = 8 x + 3.5.
        np.testing.assert_allclose(found[:, :2], truth[0, :, :2] * oracle.STRIDE + 3.5, atol=1.5)


def test_a_doubled_height_halves_the_coordinates_back(one_walker):
    poses, graph = one_walker
    small = np.full((FRAME_HW[0] // 2, FRAME_HW[1] // 2, 3), 90, np.uint8)
    # The frame is scaled up 2x.
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0]))
    result = tracker.track_frame(small)
    expected = ((poses[0, 0, :, :2] + 0.5) * oracle.STRIDE / 2.0) - 0.5
    np.testing.assert_allclose(result.people[0].keypoints[:, :2], expected, atol=1.0)



def test_a_result_carries_every_decoded_pose_and_the_stage_timings(tmp_path):
    # A second walker with four keypoints: decoded, but too small to start a tracklet (id -1).
    poses = oracle.sequence_poses([oracle.Walker(x=20, feet_y=40, height=20, vx=1.0),
                                   oracle.Walker(x=60, feet_y=40, height=20, vx=0.0)], 3)
    poses[:, 1, 4:, 2] = 0
    graph = make_step_graph(tmp_path / "two.onnx", poses)
    frame = np.full((*FRAME_HW, 3), 90, np.uint8)
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0]))
    assert tracker.card.model_info == {"name": "playback", "type": "test", "topology": "B"}
    result = tracker.track_frame(frame)
    detections = result.detections
    assert detections.keypoints.shape == (2, 18, 3) and detections.keypoints.dtype == np.float32
    assert detections.scores.shape == (2,)
    assert [p.id for p in result.people] == [0]
    tracked = np.argmax((detections.keypoints[:, :, 2] > 0).sum(axis=1))
    np.testing.assert_array_equal(detections.keypoints[tracked], result.people[0].keypoints)
    assert set(result.timings) == {"network", "decode", "appearance", "track"}
    assert all(seconds >= 0 for seconds in result.timings.values())
    without_looks = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0],
                                         reidentify_by_appearance=False))
    assert set(without_looks.track_frame(frame).timings) == {"network", "decode", "track"}



def test_the_model_card_is_read_once_per_run(one_walker, monkeypatch):
    import staf_deploy.card

    _, graph = one_walker
    parsed = []
    parse_card = staf_deploy.card.parse_card
    monkeypatch.setattr(staf_deploy.card, "parse_card",
                        lambda text: parsed.append(text) or parse_card(text))
    Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0]))
    assert len(parsed) == 1


@needs_data
def test_exposure_steps_and_a_flare_change_nothing(one_walker):
    poses, graph = one_walker
    frames = synthetic.gain_step(frames_from(CAM01, 20), 1.25, at=5)
    frames = frames[:12] + synthetic.moving_flare(frames[12:], radius=120)
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0]))
    results = list(tracker.track(frames, fps=25.0))
    assert tracker.shot_changes == 0
    assert {p.id for r in results for p in r.people} == {0}
    # The playback went on: no reset of the recurrent state.
    np.testing.assert_allclose(results[-1].people[0].keypoints[:, :2],
                               poses[19, 0, :, :2] * oracle.STRIDE + 3.5, atol=1.5)


@needs_data
@pytest.mark.parametrize("keep", [True, False])
def test_a_cut_resets_the_state_and_keeps_or_drops_the_tracklets(one_walker, keep):
    from staf_deploy.tracks import TrackerOptions

    poses, graph = one_walker
    frames = frames_from(CAM01, 8) + frames_from(CAM02, 8)
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0],
                                   tracker=TrackerOptions(keep_tracks_at_shot_change=keep)))
    results = list(tracker.track(frames, fps=25.0))
    assert tracker.shot_changes == 1
    # After the cut the playback restarts from its first frame: the state was zeroed.
    np.testing.assert_allclose(results[8].people[0].keypoints[:, :2],
                               poses[0, 0, :, :2] * oracle.STRIDE + 3.5, atol=1.5)
    ids = [[p.id for p in r.people] for r in results]
    assert ids[:8] == [[0]] * 8
    # Kept, the tracklet can be re-identified by looks only; the person's pixels (the clip's,
    # not the walker's) changed with the cut, so it is a new id either way, and never two.
    assert all(len(frame_ids) == 1 for frame_ids in ids[8:])
    assert len(tracker.poses.tracks) == (2 if keep else 1)


def test_a_keyframe_every_k_steps_starts_the_state_afresh_and_keeps_the_tracks(tmp_path):
    poses = walker_poses(24)
    graph = make_step_graph(tmp_path / "keyframes.onnx", poses, keyframe_every=3)
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0]))
    results = list(tracker.track([np.full((*FRAME_HW, 3), 90, np.uint8)] * 8, fps=25.0))
    # The playback restarts at every 3rd step: frames 0, 1, 2, 0, 1, 2, 0, 1 of the fields.
    for index, result in enumerate(results):
        np.testing.assert_allclose(result.people[0].keypoints[:, :2],
                                   poses[index % 3, 0, :, :2] * oracle.STRIDE + 3.5, atol=1.5)
    assert [[p.id for p in r.people] for r in results] == [[0]] * 8
    assert tracker.shot_changes == 0


@pytest.mark.parametrize("topology", ["A", "B", "C"])
def test_flip_mirrors_the_fields_of_the_mirror_image_back_exactly(topology):
    """Mirror maps the exact fields of mirrored poses (x -> W-1-x, left and right swapped) onto
    the exact fields of the poses themselves: heatmaps, PAFs and TAFs of every topology
    (A: keypoint links, B: limbs both ways, C: both)."""
    poses = oracle.sequence_poses([oracle.Walker(x=20, feet_y=40, height=18, vx=1.0),
                                   oracle.Walker(x=55, feet_y=38, height=14, vx=-0.5, gait=0.6)],
                                  3)
    previous, now = poses[1], poses[2]
    names = oracle.SKELETON["keypoints"]
    swap = [names.index(n.replace("left", "@").replace("right", "left").replace("@", "right"))
            for n in names]

    def mirrored(pose):
        pose = pose[:, swap].copy()
        pose[..., 0] = np.where(pose[..., 2] > 0, oracle.GRID_HW[1] - 1 - pose[..., 0], 0)
        return pose

    links = taf_links(oracle.SKELETON, topology)
    fields = oracle.oracle_fields(now, previous, links)
    fields_of_mirror = oracle.oracle_fields(mirrored(now), mirrored(previous), links)
    card = SimpleNamespace(skeleton=Skeleton.from_dict(oracle.SKELETON), taf_links=links,
                           outputs={"heatmaps": [1, fields[0].shape[0]],
                                    "pafs": [1, fields[1].shape[0]],
                                    "tafs": [1, fields[2].shape[0]]})
    for name, expected, got in zip(("heatmaps", "pafs", "tafs"), fields,
                                   Mirror(card)(*fields_of_mirror)):
        assert np.abs(expected).max() > 0.5, name
        np.testing.assert_allclose(got, expected, atol=1e-4, err_msg=name)
