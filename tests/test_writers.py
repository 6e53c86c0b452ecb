import json
import os

import numpy as np
import pytest

from staf_deploy import posetrack
from staf_deploy.atomic import OutputError, check_writable
from staf_deploy.formats import FORMATS, JsonWriter, PoseTrack18Writer, make_writer
from staf_deploy.poses import Poses
from staf_deploy.results import FrameResult, Person
from staf_deploy.skeletons import SKELETONS

SKELETON = SKELETONS["BODY_21A"]
VIDEO = {"path": "/videos/000342_mpii_test.mp4", "width": 640, "height": 480, "fps": 25.0,
         "frame_count": 3}
MODEL = {"name": "staf-body21a", "type": "staf", "topology": "B"}
WHOLE_FORMATS = [name for name, writer in FORMATS.items() if not writer.streamed]


def person(track_id, score, found):
    """A person whose keypoint k sits at (10k + 0.123, 5k + 2.456) with confidence 0.01k + 0.5004."""
    keypoints = np.zeros((len(SKELETON["keypoints"]), 3), np.float32)
    for k in found:
        keypoints[k] = (10 * k + 0.123, 5 * k + 2.456, 0.01 * k + 0.5004)
    return Person(id=track_id, score=score, keypoints=keypoints)


def frame(index, time, people):
    """A FrameResult whose detections are its people, as the tracker's are when all are tracked."""
    keypoints = np.array([one.keypoints for one in people], np.float32).reshape(
        len(people), len(SKELETON["keypoints"]), 3)
    scores = np.array([one.score for one in people], np.float32)
    return FrameResult(index=index, time=time, people=people, detections=Poses(keypoints, scores))


FRAMES = [
    frame(0, 0.0, [person(1, 0.91234, [0, 1, 2, 19, 20]), person(7, 0.5, [3])]),
    frame(1, 0.04, []),
    frame(2, 0.08, [person(7, 0.25, [4, 5])]),
]


def write_all(writer, frames=FRAMES):
    with writer:
        for frame in frames:
            writer.write(frame)


def leftovers(directory):
    return sorted(os.listdir(directory))


def test_json_round_trip(tmp_path):
    path = tmp_path / "tracks.json"
    write_all(make_writer("json", path, VIDEO, MODEL, SKELETON))
    document = json.loads(path.read_text())
    assert document["video"] == VIDEO
    assert document["model"] == MODEL
    assert document["keypoints"] == SKELETON["keypoints"]
    assert document["skeleton"] == SKELETON["limbs"]
    assert [frame["index"] for frame in document["frames"]] == [0, 1, 2]
    assert [frame["time"] for frame in document["frames"]] == [0.0, 0.04, 0.08]
    assert document["frames"][1]["people"] == []
    first = document["frames"][0]["people"][0]
    assert first["id"] == 1 and first["score"] == 0.912
    assert first["bbox"] == [0.12, 2.46, 200.0, 100.0]
    assert first["keypoints"][0] == [0.12, 2.46, 0.5]
    assert first["keypoints"][20] == [200.12, 102.46, 0.7]
    assert first["keypoints"][5] == [0.0, 0.0, 0.0]
    assert len(first["keypoints"]) == 21
    assert document["frames"][2]["people"][0]["keypoints"][5] == [50.12, 27.46, 0.55]
    assert leftovers(tmp_path) == ["tracks.json"]


def test_posetrack18_round_trip_and_mapping(tmp_path):
    path = tmp_path / "000342_mpii_test.json"
    write_all(make_writer("posetrack18", path, VIDEO, MODEL, SKELETON))
    document = json.loads(path.read_text())
    assert document["categories"] == [{"id": 1, "name": "person", "supercategory": "person",
                                       "keypoints": posetrack.KEYPOINTS,
                                       "skeleton": posetrack.SKELETON}]
    # poseval's ids: source type 1 (mpii), sequence 342, frame.
    assert document["images"][1] == {
        "id": 10003420001, "file_name": "images/000342_mpii_test/000001.jpg",
        "frame_id": 10003420001, "vid_id": "000342", "is_labeled": True, "nframes": 3}
    assert [image["id"] for image in document["images"]] == [10003420000, 10003420001, 10003420002]
    annotations = document["annotations"]
    # Track 7 on frame 0 has one PoseTrack joint (right_elbow): no head box, left out.
    assert [(a["image_id"], a["track_id"]) for a in annotations] == [
        (10003420000, 1), (10003420002, 7)]
    assert document["info"]["people_left_out_without_head_box"] == 1
    assert len({a["id"] for a in annotations}) == 2
    first = annotations[0]
    assert first["category_id"] == 1 and first["bbox"] == [0.12, 2.46, 200.0, 100.0]
    # head_top - head_bottom = (10, 5): a square of side 11.18, flagged as derived.
    assert first["bbox_head"][2:] == [11.18, 11.18] and first["bbox_head_derived"] is True
    keypoints = np.array(first["keypoints"]).reshape(17, 3)
    slot = posetrack.KEYPOINTS.index
    # BODY_21A: nose is 0, real_neck (19) stands in for head_bottom, top (20) for head_top.
    assert keypoints[slot("nose")].tolist() == [0.12, 2.46, 1]
    assert keypoints[slot("head_bottom")].tolist() == [190.12, 97.46, 1]
    assert keypoints[slot("head_top")].tolist() == [200.12, 102.46, 1]
    assert keypoints[slot("left_ear")].tolist() == [0, 0, 0]
    assert keypoints[slot("right_shoulder")].tolist() == [20.12, 12.46, 1]  # ours: 2
    assert keypoints[slot("left_shoulder")].tolist() == [0, 0, 0]  # ours: 5, not found
    assert first["scores"][slot("head_top")] == 0.7
    assert first["scores"][slot("left_ear")] == 0.0
    assert sum(first["keypoints"][2::3]) == 4
    second_track7 = np.array(annotations[1]["keypoints"]).reshape(17, 3)
    # Ours 4 = right_wrist, 5 = left_shoulder.
    assert second_track7[slot("right_wrist")].tolist() == [40.12, 22.46, 1]
    assert second_track7[slot("left_shoulder")].tolist() == [50.12, 27.46, 1]


def test_posetrack18_mapping_for_coco18(tmp_path):
    skeleton = SKELETONS["COCO-18"]
    keypoints = np.array([[10.0 * k, 1.0, 0.5] for k in range(18)])
    path = tmp_path / "out.json"
    write_all(PoseTrack18Writer(path, VIDEO, MODEL, skeleton),
              [FrameResult(index=0, time=0.0, people=[Person(3, 0.9, keypoints)])])
    slots = np.array(json.loads(path.read_text())["annotations"][0]["keypoints"]).reshape(17, 3)
    slot = posetrack.KEYPOINTS.index
    # COCO-18 has no head_top and the ears stay zero; the neck (1) stands in for head_bottom.
    assert slots[slot("head_bottom")].tolist() == [10.0, 1.0, 1]
    assert slots[slot("head_top")].tolist() == [0, 0, 0]
    assert slots[slot("right_ear")].tolist() == [0, 0, 0]
    assert slots[slot("left_ankle")].tolist() == [130.0, 1.0, 1]
    assert slots[slot("right_hip")].tolist() == [80.0, 1.0, 1]


def test_posetrack18_sequence_of_an_image_pattern(tmp_path):
    video = dict(VIDEO, path="/data/images/val/001001_mpii_test/%06d.jpg")
    path = tmp_path / "out.json"
    write_all(PoseTrack18Writer(path, video, MODEL, SKELETON), FRAMES[:1])
    image = json.loads(path.read_text())["images"][0]
    assert image["file_name"] == "images/001001_mpii_test/000000.jpg" and image["id"] == 10010010000


def test_posetrack18_names_any_other_video_posetrack_style(tmp_path):
    video = dict(VIDEO, path="/videos/cam01.mp4")
    path = tmp_path / "out.json"
    write_all(PoseTrack18Writer(path, video, MODEL, SKELETON), FRAMES[:1])
    image = json.loads(path.read_text())["images"][0]
    assert image["file_name"] == "images/000000_mpii_cam01/000000.jpg"
    assert image["id"] == image["frame_id"] == 10000000000 and image["vid_id"] == "000000"


def test_openpose_round_trip(tmp_path):
    directory = tmp_path / "keypoints"
    write_all(make_writer("openpose", directory, VIDEO, MODEL, SKELETON))
    names = sorted(os.listdir(directory))
    assert names == [f"000342_mpii_test_{n:012d}_keypoints.json" for n in range(3)]
    first = json.loads((directory / names[0]).read_text())
    assert first["version"] == 1.3
    assert [p["person_id"] for p in first["people"]] == [[1], [7]]
    pose = first["people"][0]["pose_keypoints_2d"]
    assert len(pose) == 21 * 3
    assert pose[:3] == [0.12, 2.46, 0.5] and pose[60:63] == [200.12, 102.46, 0.7]
    assert pose[15:18] == [0.0, 0.0, 0.0]
    for key in ("face_keypoints_2d", "hand_left_keypoints_2d", "hand_right_keypoints_2d",
                "pose_keypoints_3d"):
        assert first["people"][0][key] == []
    assert json.loads((directory / names[1]).read_text()) == {"version": 1.3, "people": []}
    assert leftovers(tmp_path) == ["keypoints"]


def test_openpose_into_an_existing_empty_directory(tmp_path):
    (tmp_path / "keypoints").mkdir()
    write_all(make_writer("openpose", tmp_path / "keypoints", VIDEO, MODEL, SKELETON), FRAMES[:1])
    assert len(os.listdir(tmp_path / "keypoints")) == 1


@pytest.mark.parametrize("format", WHOLE_FORMATS)
def test_failure_mid_way_leaves_nothing(tmp_path, format):
    path = tmp_path / "out"
    with pytest.raises(RuntimeError, match="tracker crashed"):
        with make_writer(format, path, VIDEO, MODEL, SKELETON) as writer:
            writer.write(FRAMES[0])
            assert leftovers(tmp_path) != []  # the temporary output exists meanwhile
            raise RuntimeError("tracker crashed")
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("format", WHOLE_FORMATS)
def test_failure_keeps_an_earlier_result(tmp_path, format):
    path = tmp_path / "out"
    write_all(make_writer(format, path, VIDEO, MODEL, SKELETON), FRAMES[:1])
    before = leftovers(tmp_path)
    with pytest.raises(RuntimeError):
        with make_writer(format, tmp_path / "out2", VIDEO, MODEL, SKELETON) as writer:
            writer.write(FRAMES[0])
            raise RuntimeError
    assert leftovers(tmp_path) == before


def test_overwrites_an_earlier_file_only_on_success(tmp_path):
    path = tmp_path / "tracks.json"
    path.write_text("earlier result")
    with pytest.raises(RuntimeError):
        with JsonWriter(path, VIDEO, MODEL, SKELETON) as writer:
            writer.write(FRAMES[0])
            raise RuntimeError
    assert path.read_text() == "earlier result"
    write_all(JsonWriter(path, VIDEO, MODEL, SKELETON))
    assert len(json.loads(path.read_text())["frames"]) == 3
    assert oct(path.stat().st_mode & 0o777) != oct(0o600)  # not the temp file's private mode


def test_bad_keypoint_shape_aborts(tmp_path):
    wrong = FrameResult(index=0, time=0.0, people=[Person(1, 0.5, np.zeros((18, 3)))])
    with pytest.raises(ValueError, match=r"\(21, 3\)"):
        write_all(JsonWriter(tmp_path / "t.json", VIDEO, MODEL, SKELETON), [wrong])
    assert leftovers(tmp_path) == []


def test_nan_is_refused_rather_than_written(tmp_path):
    broken = person(1, 0.5, [0])
    broken.keypoints[0, 0] = np.nan
    with pytest.raises(ValueError):
        write_all(JsonWriter(tmp_path / "t.json", VIDEO, MODEL, SKELETON),
                  [FrameResult(index=0, time=0.0, people=[broken])])
    assert leftovers(tmp_path) == []


def test_write_after_close_is_an_error(tmp_path):
    writer = JsonWriter(tmp_path / "t.json", VIDEO, MODEL, SKELETON)
    writer.close()
    with pytest.raises(ValueError):
        writer.write(FRAMES[0])
    assert json.loads((tmp_path / "t.json").read_text())["frames"] == []


def test_unwritable_paths(tmp_path):
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(OutputError, match="not an existing directory"):
        check_writable(tmp_path / "missing" / "tracks.json")
    with pytest.raises(OutputError, match="not an existing directory"):
        check_writable(tmp_path / "a_file" / "tracks.json")
    with pytest.raises(OutputError, match="is a directory"):
        check_writable(tmp_path)
    with pytest.raises(OutputError, match="not a directory"):
        check_writable(tmp_path / "a_file", directory=True)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old.json").write_text("{}")
    with pytest.raises(OutputError, match="not empty"):
        check_writable(tmp_path / "full", directory=True)
    check_writable(tmp_path / "tracks.json")
    assert leftovers(tmp_path) == ["a_file", "full"]  # the probe is gone


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")
def test_unwritable_directory():
    # /proc refuses new files even to root, where chmod would not.
    with pytest.raises(OutputError, match="cannot write"):
        check_writable("/proc/tracks.json")


def test_writers_refuse_unwritable_paths_before_writing(tmp_path):
    for format in FORMATS:
        with pytest.raises(OutputError):
            make_writer(format, tmp_path / "missing" / "out", VIDEO, MODEL, SKELETON)


def test_unknown_format(tmp_path):
    with pytest.raises(ValueError, match="posetrack18"):
        make_writer("csv", tmp_path / "t.csv", VIDEO, MODEL, SKELETON)
