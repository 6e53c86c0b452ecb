"""TrackOptions.stride / --stride: the network runs on every N-th frame, and every frame is still
written, the frames between with the people seen on both sides interpolated. On a tiny step
graph that plays back the exact fields of the processed frames (tests/tiny_step.py)."""

import json
import os

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

import oracle_sequences as oracle
import synthetic_footage as synthetic
from conftest import FRAME_HW, SHARED_DATA, frames_from
from staf_cli.batch import main as staf_batch
from staf_cli.track import main as staf_track
from staf_deploy.pipeline import TrackOptions, Tracker, stride_for_fps
from tiny_step import make_step_graph

FRAMES = 11
STRIDE = 3
PROCESSED = [0, 3, 6, 9, 10]  # every 3rd frame, and the last
CAM01, CAM02 = SHARED_DATA / "cam01.mp4", SHARED_DATA / "cam02.mp4"


def grey_frames(count):
    return [np.full((*FRAME_HW, 3), 90, np.uint8)] * count


def playback_of_processed(tmp_path, walkers, processed=PROCESSED):
    """The truth of every frame, and a step graph playing back the processed frames' fields
    (its TAFs link each processed frame to the one before, as the network's would)."""
    poses = oracle.sequence_poses(walkers, FRAMES)
    return poses, make_step_graph(tmp_path / "playback.onnx", poses[processed])


def tracked(graph, stride, count=FRAMES, frames=None):
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0], stride=stride))
    return list(tracker.track(frames or grey_frames(count), fps=25.0))


def by_id(result):
    return {person.id: person for person in result.people}


def test_interpolated_keypoints_lie_on_the_segment_between_the_processed_frames(tmp_path):
    # Not swinging its limbs, the walker moves at a constant velocity: the truth of the frames
    # between is on the segment too.
    poses, graph = playback_of_processed(tmp_path, [oracle.Walker(x=20, feet_y=40, height=20,
                                                                  vx=1.5, gait=0.0)])
    results = tracked(graph, STRIDE)
    assert [r.index for r in results] == list(range(FRAMES))
    assert [r.index for r in results if r.network_ran] == PROCESSED
    for before, after in zip(PROCESSED, PROCESSED[1:]):
        start, end = by_id(results[before])[0], by_id(results[after])[0]
        assert not start.interpolated and not end.interpolated
        for index in range(before + 1, after):
            result = results[index]
            assert not result.network_ran and result.timings == {}
            person = by_id(result)[0]
            assert person.interpolated
            weight = (index - before) / (after - before)
            np.testing.assert_allclose(person.keypoints, (1 - weight) * start.keypoints
                                       + weight * end.keypoints, atol=1e-4)
            np.testing.assert_allclose(person.keypoints[:, :2],
                                       poses[index, 0, :, :2] * oracle.STRIDE + 3.5, atol=1.5)
            np.testing.assert_array_equal(result.detections.keypoints, [person.keypoints])


def test_a_keypoint_found_on_one_side_only_is_left_out(tmp_path):
    poses = oracle.sequence_poses([oracle.Walker(x=20, feet_y=40, height=20, vx=1.0)], FRAMES)
    poses[6, 0, 4, 2] = 0  # the right wrist is not seen on processed frame 6
    graph = make_step_graph(tmp_path / "playback.onnx", poses[PROCESSED])
    results = tracked(graph, STRIDE)
    assert results[6].people[0].keypoints[4, 2] == 0
    for index in (4, 5, 7, 8):
        keypoints = results[index].people[0].keypoints
        assert (keypoints[4] == 0).all() and (keypoints[np.arange(18) != 4, 2] > 0).all()


def test_a_person_seen_on_one_side_only_is_not_invented(tmp_path):
    walkers = [oracle.Walker(x=15, feet_y=40, height=20, vx=0.5),
               oracle.Walker(x=60, feet_y=40, height=20, start=4),  # first processed at 6
               oracle.Walker(x=40, feet_y=40, height=20, end=5)]    # last processed at 3
    _, graph = playback_of_processed(tmp_path, walkers)
    results = tracked(graph, STRIDE)
    ids = [sorted(by_id(r)) for r in results]
    assert len(ids[3]) == 2 and len(ids[6]) == 2 and ids[3] != ids[6]
    common = set(ids[3]) & set(ids[6])
    assert len(common) == 1
    assert ids[4] == ids[5] == sorted(common)


def test_output_frames_and_indices_equal_stride_ones(tmp_path):
    _, graph = playback_of_processed(tmp_path, [oracle.Walker(x=20, feet_y=40, height=20)],
                                     processed=list(range(FRAMES)))
    every = tracked(graph, 1)
    strided = tracked(graph, 4, count=FRAMES)
    assert [(r.index, r.time) for r in strided] == [(r.index, r.time) for r in every]
    assert all(r.network_ran for r in every)
    assert [r.index for r in strided if r.network_ran] == [0, 4, 8, 10]


@pytest.mark.skipif(not os.path.exists(CAM01), reason="shared sample videos not present")
def test_the_frame_before_a_cut_is_processed_and_nothing_is_interpolated_across_it(tmp_path):
    poses = oracle.sequence_poses([oracle.Walker(x=20, feet_y=40, height=20, vx=1.0)], 16)
    processed = [0, 3, 6, 7, 8, 11, 14, 15]
    # After the cut at frame 8 the state is zeroed: the playback starts again from its first frame.
    graph = make_step_graph(tmp_path / "playback.onnx", poses[processed[:4]])
    frames = frames_from(CAM01, 8) + frames_from(CAM02, 8)
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0], stride=3))
    results = list(tracker.track(frames, fps=25.0))
    assert tracker.shot_changes == 1
    assert [r.index for r in results if r.network_ran] == processed
    np.testing.assert_allclose(results[7].people[0].keypoints[:, :2],
                               poses[7, 0, :, :2] * oracle.STRIDE + 3.5, atol=1.5)


def test_stride_auto_runs_about_ten_frames_a_second_and_never_over_four():
    assert [stride_for_fps(fps) for fps in (0, 8, 10, 15, 25, 29.97, 30, 50, 60, 120)] == \
        [1, 1, 1, 1, 2, 2, 3, 4, 4, 4]


def test_an_auto_stride_is_the_one_for_the_frame_rate_the_tracker_is_given(tmp_path):
    walker = oracle.Walker(x=20, feet_y=40, height=20, vx=1.0, gait=0.0)
    _, graph = playback_of_processed(tmp_path, [walker], list(range(FRAMES)))
    tracker = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0], stride="auto"))
    at_60 = list(tracker.track(grey_frames(FRAMES), fps=60.0))
    assert tracker.stride_for(60.0) == 4
    assert [r.index for r in at_60 if r.network_ran] == [0, 4, 8, 10]
    at_10 = list(tracker.track(grey_frames(FRAMES), fps=10.0))
    assert tracker.stride_for(10.0) == 1 and all(r.network_ran for r in at_10)


def test_stills_take_an_auto_stride_as_one_and_refuse_any_other(tmp_path):
    _, graph = playback_of_processed(tmp_path, [oracle.Walker(x=20, feet_y=40, height=20)])
    stills = Tracker(TrackOptions(model=graph, provider="cpu", height=FRAME_HW[0], stills=True,
                                  stride="auto"))
    assert stills.stride_for(60.0) == 1
    with pytest.raises(ValueError, match="stride applies to a video"):
        TrackOptions(stills=True, stride=2)


@pytest.mark.parametrize("stride", [0, -2, 1.5, "3", "Auto"])
def test_track_options_take_whole_strides_of_at_least_one(stride):
    with pytest.raises(ValueError, match="stride"):
        TrackOptions(stride=stride)


@pytest.fixture(scope="module")
def playback_video(tmp_path_factory):
    """An 11-frame grey video of the oracle's frame size and a graph playing back a walker's
    fields at its processed frames (stride 3)."""
    folder = tmp_path_factory.mktemp("video")
    poses, graph = playback_of_processed(folder, [oracle.Walker(x=20, feet_y=40, height=20,
                                                                vx=1.0)])
    path = folder / "grey.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, FRAME_HW[::-1])
    for frame in grey_frames(FRAMES):
        writer.write(frame)
    writer.release()
    return path, graph


def track_video(playback_video, out, *args):
    video, graph = playback_video
    return CliRunner().invoke(staf_track, [str(video), "-o", str(out), "--model", str(graph),
                                           "--provider", "cpu", "--height", str(FRAME_HW[0]),
                                           "--quiet", *map(str, args)])


def test_staf_track_writes_every_frame_and_marks_the_interpolated_ones(playback_video, tmp_path):
    every = track_video(playback_video, tmp_path / "every.json")
    strided = track_video(playback_video, tmp_path / "strided.json", "--stride", STRIDE)
    assert every.exit_code == 0 and strided.exit_code == 0, strided.output
    assert f"stride {STRIDE}: the network ran on {len(PROCESSED)} of {FRAMES} frames" in \
        strided.output
    frames = json.loads((tmp_path / "strided.json").read_text())["frames"]
    assert [f["index"] for f in frames] == \
        [f["index"] for f in json.loads((tmp_path / "every.json").read_text())["frames"]]
    for frame in frames:
        ran = frame["index"] in PROCESSED
        assert frame.get("network_ran", True) == ran
        assert [p.get("interpolated", False) for p in frame["people"]] == [not ran]


def test_staf_track_picks_the_stride_auto_gives_for_the_videos_frame_rate(playback_video,
                                                                          tmp_path):
    result = track_video(playback_video, tmp_path / "auto.json", "--stride", "auto")
    assert result.exit_code == 0, result.output
    assert "stride 2 (auto at 25 fps): the network ran on 6 of 11 frames" in result.output
    frames = json.loads((tmp_path / "auto.json").read_text())["frames"]
    assert [f["index"] for f in frames if f.get("network_ran", True)] == [0, 2, 4, 6, 8, 10]


def test_every_format_says_which_people_are_interpolated(playback_video, tmp_path):
    for output_format, out in (("jsonl", "t.jsonl"), ("posetrack18", "t.json"),
                               ("openpose", "openpose"), ("coco", "c.json")):
        result = track_video(playback_video, tmp_path / out, "--stride", STRIDE,
                             "--format", output_format)
        assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()[1:]]
    assert [line.get("network_ran", True) for line in lines] == \
        [index in PROCESSED for index in range(FRAMES)]
    assert [line["people"][0].get("interpolated", False) for line in lines] == \
        [index not in PROCESSED for index in range(FRAMES)]
    posetrack = json.loads((tmp_path / "t.json").read_text())
    assert [a.get("interpolated", False) for a in posetrack["annotations"]] == \
        [index not in PROCESSED for index in range(FRAMES)]
    assert [i.get("network_ran", True) for i in posetrack["images"]] == \
        [index in PROCESSED for index in range(FRAMES)]
    for index in range(FRAMES):
        openpose = json.loads((tmp_path / "openpose" / f"grey_{index:012d}_keypoints.json")
                              .read_text())
        assert openpose.get("network_ran", True) == (index in PROCESSED)
        assert openpose["people"][0].get("interpolated", False) == (index not in PROCESSED)
    coco = json.loads((tmp_path / "c.json").read_text())
    assert [r["image_id"] for r in coco] == list(range(FRAMES))
    assert [r.get("interpolated", False) for r in coco] == \
        [index not in PROCESSED for index in range(FRAMES)]


def test_the_overlay_draws_interpolated_people_thinner(tmp_path):
    from staf_deploy.render import OverlayWriter
    from staf_deploy.results import FrameResult, Person
    from staf_deploy.skeletons import SKELETONS

    size = 1200  # lines 4 pixels thick, and 2 where interpolated
    keypoints = np.zeros((18, 3), np.float32)
    keypoints[[1, 2]] = [[600, 300, 1], [600, 900, 1]]  # neck, right shoulder: one limb
    with OverlayWriter(tmp_path / "o.mp4", 25.0, size, size, SKELETONS["COCO-18"]) as overlay:
        for interpolated in (False, True):
            person = Person(id=0, score=1.0, keypoints=keypoints, interpolated=interpolated)
            overlay.write(np.zeros((size, size, 3), np.uint8),
                          FrameResult(index=0, time=0.0, people=[person]))
    widths = [int((frame[600] > 100).any(axis=1).sum())  # the limb's width at y = 600
              for frame in synthetic.read_frames(tmp_path / "o.mp4", 2)]
    assert widths[1] < widths[0]


@pytest.mark.parametrize("value", ["0", "-1", "two", "2.5", ""])
@pytest.mark.parametrize("command", [staf_track, staf_batch])
def test_a_bad_stride_is_a_usage_error(command, value, tmp_path):
    result = CliRunner().invoke(command, ["any.mp4", "-o", str(tmp_path / "out"),
                                          "--stride", value])
    assert result.exit_code == 2
    assert "Invalid value for '--stride'" in result.output
    assert not (tmp_path / "out").exists()


def test_stride_is_for_files(tmp_path):
    result = CliRunner().invoke(staf_track, ["0", "-o", str(tmp_path / "t.json"), "--stride", "2"])
    assert result.exit_code == 2 and "--stride applies to files only" in result.output
