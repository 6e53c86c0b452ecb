import os
import time
import warnings

import cv2
import numpy as np
import pytest

import synthetic_footage as synthetic
from conftest import SHARED_DATA
from staf_deploy.video import (
    MAX_CONSECUTIVE_BAD_FRAMES, CorruptFrameWarning, ShotChangeDetector, VideoError, open_video)

DATA = str(SHARED_DATA)
VTEST = os.path.join(DATA, "vtest.avi")
CAM01 = os.path.join(DATA, "cam01.mp4")
needs_data = pytest.mark.skipif(not os.path.exists(VTEST), reason="shared sample videos not present")

WIDTH, HEIGHT = 64, 48


def numbered_frame(number):
    """A frame whose brightness encodes its number, so a decoded frame says which it was."""
    return np.full((HEIGHT, WIDTH, 3), 6 * number, np.uint8)


def write_mjpg(path, count, fps=10.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (WIDTH, HEIGHT))
    for number in range(count):
        writer.write(numbered_frame(number))
    writer.release()
    return path


def frame_number(frame):
    return round(frame.mean() / 6)


def corrupt_frames(path, frame_numbers):
    """Overwrite the start of the JPEGs of the given frames so the decoder rejects them."""
    data = bytearray(path.read_bytes())
    starts = [i for i in range(len(data) - 2) if data[i:i + 3] == b"\xff\xd8\xff"]
    for number in frame_numbers:
        data[starts[number]:starts[number] + 200] = bytes(200)
    path.write_bytes(bytes(data))


def read_all(source, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = list(source.frames(**kwargs))
    return frames, [str(w.message) for w in caught if issubclass(w.category, CorruptFrameWarning)]


def test_properties_and_frames(tmp_path):
    source = open_video(write_mjpg(tmp_path / "clip.avi", 20))
    assert (source.width, source.height, source.fps, source.frame_count) == (WIDTH, HEIGHT, 10.0, 20)
    assert source.info() == {"path": str(tmp_path / "clip.avi"), "width": WIDTH, "height": HEIGHT,
                             "fps": 10.0, "frame_count": 20}
    frames, warned = read_all(source)
    assert [index for index, _, _ in frames] == list(range(20))
    assert [frame_number(frame) for _, _, frame in frames] == list(range(20))
    assert frames[5][1] == pytest.approx(0.5)
    assert frames[0][2].dtype == np.uint8 and frames[0][2].shape == (HEIGHT, WIDTH, 3)
    assert warned == []


def test_start_and_max_frames(tmp_path):
    source = open_video(write_mjpg(tmp_path / "clip.avi", 20))
    frames, _ = read_all(source, start=7, max_frames=4)
    assert [index for index, _, _ in frames] == [7, 8, 9, 10]
    assert [frame_number(frame) for _, _, frame in frames] == [7, 8, 9, 10]
    assert [time for _, time, _ in frames] == pytest.approx([0.7, 0.8, 0.9, 1.0])


def test_missing_file(tmp_path):
    with pytest.raises(VideoError, match="no such file"):
        open_video(tmp_path / "nothing.mp4")


def test_directory_is_not_a_video(tmp_path):
    with pytest.raises(VideoError, match="is a directory"):
        open_video(tmp_path)


def test_text_file_is_not_a_video(tmp_path):
    path = tmp_path / "notes.mp4"
    path.write_text("these are not the frames you are looking for\n" * 20)
    with pytest.raises(VideoError, match="not a video"):
        open_video(path)


def test_zero_frames(tmp_path):
    path = write_mjpg(tmp_path / "empty.avi", 0)
    with pytest.raises(VideoError, match="no frames"):
        open_video(path)


def test_corrupt_first_frame(tmp_path):
    path = write_mjpg(tmp_path / "clip.avi", 5)
    corrupt_frames(path, [0])
    with pytest.raises(VideoError, match="first frame cannot be decoded"):
        open_video(path)


def test_corrupt_frames_mid_stream_are_skipped_with_a_warning(tmp_path):
    path = write_mjpg(tmp_path / "clip.avi", 20)
    corrupt_frames(path, [8, 9, 10])
    frames, warned = read_all(open_video(path))
    expected = [n for n in range(20) if n not in (8, 9, 10)]
    assert [index for index, _, _ in frames] == expected
    # The indices stay true to the file: frame 11 is still frame 11, not 8.
    assert [frame_number(frame) for _, _, frame in frames] == expected
    assert frames[8][1] == pytest.approx(1.1)
    assert len(warned) == 1 and "frames 8-10" in warned[0]


def test_corrupt_last_frame_is_reported(tmp_path):
    path = write_mjpg(tmp_path / "clip.avi", 10)
    corrupt_frames(path, [9])
    frames, warned = read_all(open_video(path))
    assert [index for index, _, _ in frames] == list(range(9))
    assert len(warned) == 1 and "frame 9 " in warned[0]


def test_long_run_of_bad_frames_ends_the_stream(tmp_path):
    count = MAX_CONSECUTIVE_BAD_FRAMES + 10
    path = write_mjpg(tmp_path / "clip.avi", count)
    corrupt_frames(path, range(2, count))
    frames, warned = read_all(open_video(path))
    assert [index for index, _, _ in frames] == [0, 1]
    assert len(warned) == 1 and "stopped at frame 2" in warned[0]


CAM02 = os.path.join(DATA, "cam02.mp4")


def detections(frames, detector=None):
    detector = detector or ShotChangeDetector()
    return [index for index, frame in enumerate(frames) if detector.update(frame)]


@needs_data
def test_shot_detector_quiet_on_real_clips():
    for path, count in ((VTEST, 300), (CAM01, 100), (CAM02, 100)):
        detector = ShotChangeDetector()
        seen = []
        for frame in synthetic.read_frames(path, count):
            assert not detector.update(frame), f"{path}: cut reported at change {detector.distance:.3f}"
            seen.append(detector.distance)
        assert 0 < max(seen) < detector.min_change / 4  # the frames do differ, a little


@pytest.fixture(scope="module")
def clips():
    return {"vtest": synthetic.read_frames(VTEST, 20, start=100),
            "cam01": synthetic.read_frames(CAM01, 20), "cam02": synthetic.read_frames(CAM02, 20),
            "person": cv2.imread(os.path.join(DATA, "person.jpg")),
            "solvay": cv2.imread(os.path.join(DATA, "Solvay_conference_1927_Version2_1280x881.jpg"))}


@needs_data
@pytest.mark.parametrize("clip", ["vtest", "cam01", "cam02"])
def test_shot_detector_ignores_light_shake_and_occluders(clips, clip):
    frames = clips[clip]
    non_cuts = {"gain step -25%": synthetic.gain_step(frames, 0.75),
                "gain step +25%": synthetic.gain_step(frames, 1.25),
                "gain ramp +25%": synthetic.gain_ramp(frames, 1.25),
                "moving flare": synthetic.moving_flare(frames),
                "flare appearing": synthetic.moving_flare(frames, appear_at=10),
                "shake from still": synthetic.shaken(frames, start=10),
                "occluder": synthetic.passing_occluder(frames, clips["person"])}
    for name, changed in non_cuts.items():
        assert detections(changed) == [], name


@needs_data
def test_shot_detector_ignores_a_fast_pan(clips):
    assert detections(synthetic.pan(clips["solvay"], 12, speed=0.08)) == []


@needs_data
def test_shot_detector_fires_on_cuts(clips):
    vtest, cam01, cam02 = clips["vtest"][:5], clips["cam01"][:5], clips["cam02"][:5]
    frames, cuts = synthetic.concatenation(vtest, cam01, cam02, vtest)
    assert cuts == [5, 10, 15] and detections(frames) == cuts
    frames, cuts = synthetic.concatenation(synthetic.shaken(cam01), synthetic.shaken(cam02))
    assert detections(frames) == cuts
    solvay = clips["solvay"]
    frames, cuts = synthetic.concatenation(synthetic.pan(solvay, 8), synthetic.pan(solvay, 8, start=20))
    assert detections(frames) == cuts
    frames, cuts = synthetic.concatenation(vtest, cam01)
    assert detections(synthetic.gain_ramp(frames, 1.25, over=8)) == cuts


@needs_data
def test_shot_detector_reset_and_parameters(clips):
    vtest, cam01 = clips["vtest"], clips["cam01"]
    detector = ShotChangeDetector()
    assert detections(vtest[:3] + cam01[:3], detector) == [3]
    detector.reset()
    assert detector.update(vtest[0]) is False  # after a reset the first frame starts a shot quietly
    assert detections(vtest[:4], ShotChangeDetector(min_change=0.0, adaptive_ratio=0.0)) == [1, 2, 3]
    # A cut while the picture already changes a lot is judged against the recent changes.
    assert detections(vtest[:3] + cam01[:3], ShotChangeDetector(adaptive_ratio=1e6)) == []


@needs_data
def test_shot_detector_is_cheap(clips):
    frames = clips["cam01"]  # 1088x1920, the largest sample
    detector = ShotChangeDetector()
    # CPU time, so that other work on the machine does not count; small beside a network step.
    began = time.process_time()
    for frame in frames:
        detector.update(frame)
    assert (time.process_time() - began) / len(frames) < 0.010
