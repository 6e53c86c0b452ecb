"""The track formats: STAF's own JSON, PoseTrack 2018 JSON, OpenPose-style per-frame JSON, JSON
Lines, COCO keypoint results.

FORMATS maps each --format name to its writer; make_writer makes one. Every format but JSON
Lines is written whole or not at all (atomic.AtomicOutput); JSON Lines is streamed as it goes,
a whole line at a time (atomic.StreamedOutput).

A frame the network did not run on (TrackOptions.stride) has interpolated people: each format
marks them with "interpolated": true (on a person, a PoseTrack annotation, a COCO result) and
the frame with "network_ran": false (on a frame, a PoseTrack image, an OpenPose file); neither
key is written where it would say otherwise.

Frames read from image files (a frame sequence, or photos) keep their files' names: the JSON
and JSON Lines frames' "file_name", PoseTrack's file_name (posetrack.frame_file_name) and
COCO results' file_name. A video file's frames are named by their index.
"""

import contextlib
import json
import os

import numpy as np

from . import coco, posetrack
from .atomic import AtomicOutput, CommitsOnExit, StreamedOutput
from .video import source_name


class TrackWriter(CommitsOnExit):
    """Base of the writers: write(frame_result) per frame, then close() to commit or abort().

    Every writer is made as Writer(path, video_info, model_info, skeleton), as make_writer
    makes them, whether or not its format says which model tracked.
    """

    streamed = False  # True: written as it goes, and kept when aborted; else whole or not at all

    def __init__(self, output):
        self._output = output
        try:
            with output.writing():
                self._start()
        except BaseException:
            self.abort()
            raise

    def write(self, frame_result):
        if self._state != "open":
            raise ValueError("write() on a closed writer")
        with self._output.writing():
            self._write(frame_result)

    def finish(self):
        with self._output.writing():
            super().finish()

    def _start(self):
        """Open handles and write what comes before the first frame."""

    def _write(self, frame_result):
        raise NotImplementedError


class _TextFileWriter(TrackWriter):
    """A JSON file written as it goes: an opening, then the elements of one array, a line each."""

    def __init__(self, path):
        self._file = None
        self._separator = "\n"
        super().__init__(AtomicOutput(path))

    def _start(self):
        self._file = open(self._output.temp_path, "w", encoding="utf-8")

    def _write_element(self, value):
        self._file.write(self._separator + _dumps(value))
        self._separator = ",\n"

    def _release(self):
        # Closing flushes, which fails again on a full disk; the file is closed all the same.
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()

    def _finish(self):
        self._file.close()


class JsonWriter(_TextFileWriter):
    """STAF's own format: one JSON document, streamed to disk a frame per line."""

    def __init__(self, path, video_info, model_info, skeleton):
        self._keypoint_count = len(skeleton["keypoints"])
        self._header = _tracks_header(video_info, model_info, skeleton)
        self._file_names = _source_file_names(video_info)
        super().__init__(path)

    def _start(self):
        super()._start()
        # The header object, left open ("}" cut off) for the frames array that follows.
        self._file.write(_dumps(self._header)[:-1] + ', "frames": [')

    def _write(self, frame_result):
        self._write_element(_frame_json(frame_result, self._keypoint_count, self._file_names))

    def _finish(self):
        self._file.write("\n]}\n")
        super()._finish()


def _tracks_header(video_info, model_info, skeleton):
    """What tracks.json says before its frames (and the first line of JSON Lines)."""
    return {
        "video": {key: video_info[key] for key in ("path", "width", "height", "fps", "frame_count")},
        "model": {key: model_info[key] for key in ("name", "type", "topology")},
        "keypoints": list(skeleton["keypoints"]),
        "skeleton": [list(limb) for limb in skeleton["limbs"]],
    }


def _source_file_names(video_info):
    """Each frame's own file name, by frame index, where the frames are image files; None for
    a video file or stream, whose frames are named by their index."""
    files = video_info.get("frame_files")
    return None if files is None else [os.path.basename(file) for file in files]


def _frame_json(frame_result, keypoint_count, file_names=None):
    frame = {"index": int(frame_result.index)}
    if file_names is not None:
        frame["file_name"] = file_names[frame_result.index]
    frame |= {
        "time": round(float(frame_result.time), 3),
        "people": [_person_json(person, keypoint_count) for person in frame_result.people],
    }
    if frame_result.wall_time is not None:
        frame["wall_time"] = round(float(frame_result.wall_time), 3)
    return frame | _not_run(frame_result)


def _person_json(person, keypoint_count):
    keypoints = _checked_keypoints(person, keypoint_count)
    return {
        "id": int(person.id),
        "score": round(float(person.score), 3),
        "bbox": [round(value, 2) for value in person.bbox],
        "keypoints": [[round(x, 2), round(y, 2), round(c, 3)] for x, y, c in keypoints],
    } | _interpolated(person)


def _not_run(frame_result):
    """{"network_ran": False} for a frame the network did not run on (--stride), else nothing."""
    return {} if frame_result.network_ran else {"network_ran": False}


def _interpolated(person):
    """{"interpolated": True} for a person interpolated between processed frames (--stride),
    else nothing: the key is there only where it is true."""
    return {"interpolated": True} if person.interpolated else {}


def _checked_keypoints(person, keypoint_count):
    """The person's keypoints as a list of [x, y, c] Python floats."""
    keypoints = person.keypoints.tolist()
    if len(keypoints) != keypoint_count or any(len(point) != 3 for point in keypoints):
        raise ValueError(f"person {person.id} has keypoints of shape {person.keypoints.shape}, "
                         f"the skeleton wants ({keypoint_count}, 3)")
    return keypoints


def _dumps(value):
    # NaN or infinity would make the file unreadable to strict JSON parsers: fail loudly instead.
    return json.dumps(value, allow_nan=False)


class PoseTrack18Writer(_TextFileWriter):
    """COCO-style PoseTrack 2018 JSON that the official evaluator (poseval) reads unchanged.

    poseval takes the sequence from the folder of each image's file_name, which must be
    PoseTrack-style, "NNNNNN_mpii_...": a video or folder of frames named so keeps its name,
    any other is called "000000_mpii_{name}". A frame read from an image file keeps that
    file's name (posetrack.frame_file_name: images/val/SEQ/000001.jpg stays so); a video's
    frames are "images/{sequence}/{index:06d}.jpg". Ids are poseval's (frame_id = id =
    T SSSSSS FFFF: source type, sequence number, frame), the frame being the number in the
    file names where every one is a number below 10^4 (as poseval reads it), else the index. Keypoints
    are in PoseTrack's 17 slots with its names in "categories". Every person gets a square
    "bbox_head" derived from its keypoints (posetrack.derived_head_box), flagged with
    "bbox_head_derived"; a person whose keypoints give none (fewer than two distinct PoseTrack
    joints) is left out, and "info" counts them. Annotations are streamed to disk; only the
    small per-frame image records are kept until close(), which needs the frame total.
    """

    def __init__(self, path, video_info, model_info, skeleton, sequence_name=None):
        self._keypoint_count = len(skeleton["keypoints"])
        self._slot_sources = list(skeleton["posetrack18_map"])
        if len(self._slot_sources) != len(posetrack.KEYPOINTS):
            raise ValueError("skeleton['posetrack18_map'] must have one entry per PoseTrack 2018 slot")
        self._sequence = _posetrack_sequence_name(sequence_name or source_name(video_info["path"]))
        self._vid_id = self._sequence.split("_")[0]
        self._first_frame_id = posetrack.first_frame_id(self._sequence)
        files = video_info.get("frame_files")
        self._file_names = None if files is None else \
            [posetrack.frame_file_name(file, self._sequence) for file in files]
        numbers = None if files is None else [posetrack.frame_number(file) for file in files]
        self._frame_numbers = None if numbers is None or None in numbers else numbers
        self._images = []
        self._annotation_count = 0
        self._left_out = 0
        super().__init__(path)

    def _start(self):
        super()._start()
        self._file.write('{"annotations": [')

    def _write(self, frame_result):
        index = int(frame_result.index)
        frame_id = self._first_frame_id + (
            index if self._frame_numbers is None else self._frame_numbers[index])
        self._images.append({
            "id": frame_id,
            "file_name": f"images/{self._sequence}/{index:06d}.jpg"
            if self._file_names is None else self._file_names[index],
            "frame_id": frame_id,
            "vid_id": self._vid_id,
            "is_labeled": True,
        } | _not_run(frame_result))
        for person in frame_result.people:
            annotation = self._annotation(person)
            if annotation is None:
                self._left_out += 1
                continue
            annotation["image_id"] = frame_id
            annotation["id"] = self._annotation_count
            self._annotation_count += 1
            self._write_element(annotation)

    def _annotation(self, person):
        keypoints = _checked_keypoints(person, self._keypoint_count)
        flat, scores = [], []
        joints = np.full((len(posetrack.JOINTS), 2), np.nan)
        for name, source in zip(posetrack.KEYPOINTS, self._slot_sources):
            x, y, confidence = keypoints[source] if source >= 0 else (0.0, 0.0, 0.0)
            x, y = round(x, 2), round(y, 2)
            flat += [x, y, 1 if confidence > 0 else 0]
            scores.append(round(confidence, 3))
            if confidence > 0 and name in posetrack.JOINTS:
                joints[posetrack.JOINTS.index(name)] = x, y
        head_box = posetrack.derived_head_box(joints)
        if head_box is None:
            return None
        return {
            "track_id": int(person.id),
            "category_id": 1,
            "keypoints": flat,
            "scores": scores,
            "score": round(float(person.score), 3),
            "bbox": [round(value, 2) for value in person.bbox],
            "bbox_head": [round(value, 2) for value in head_box],
            "bbox_head_derived": True,
        } | _interpolated(person)

    def _finish(self):
        for image in self._images:
            image["nframes"] = len(self._images)
        category = {"id": 1, "name": "person", "supercategory": "person",
                    "keypoints": posetrack.KEYPOINTS, "skeleton": posetrack.SKELETON}
        info = {"description": "STAF tracks (staf-track --format posetrack18)",
                "bbox_head": f"derived from the keypoints: {posetrack.HEAD_BOX_RULE}",
                "people_left_out_without_head_box": self._left_out}
        images = ",\n".join(_dumps(image) for image in self._images)
        self._file.write(f'\n], "images": [\n{images}\n], "categories": [{_dumps(category)}], '
                         f'"info": {_dumps(info)}}}\n')
        super()._finish()


def _posetrack_sequence_name(name):
    """`name` if it is PoseTrack-style ("NNNNNN_mpii_..."), else "000000_mpii_{name}"."""
    if posetrack.is_sequence_name(name):
        return name
    return f"000000_mpii_{name}"


class OpenPoseWriter(TrackWriter):
    """One JSON file per frame in a directory, as OpenPose's --write_json writes them."""

    def __init__(self, directory, video_info, model_info, skeleton):
        self._keypoint_count = len(skeleton["keypoints"])
        self._stem = source_name(video_info["path"])
        super().__init__(AtomicOutput(directory, directory=True))

    def _write(self, frame_result):
        people = []
        for person in frame_result.people:
            keypoints = _checked_keypoints(person, self._keypoint_count)
            people.append({
                "person_id": [int(person.id)],
                "pose_keypoints_2d": [value for x, y, c in keypoints
                                      for value in (round(x, 2), round(y, 2), round(c, 3))],
                "face_keypoints_2d": [], "hand_left_keypoints_2d": [], "hand_right_keypoints_2d": [],
                "pose_keypoints_3d": [], "face_keypoints_3d": [],
                "hand_left_keypoints_3d": [], "hand_right_keypoints_3d": [],
            } | _interpolated(person))
        name = f"{self._stem}_{int(frame_result.index):012d}_keypoints.json"
        with open(os.path.join(self._output.temp_path, name), "w", encoding="utf-8") as file:
            file.write(_dumps({"version": 1.3, "people": people} | _not_run(frame_result)))
            file.flush()
            os.fsync(file.fileno())


class JsonLinesWriter(TrackWriter):
    """JSON Lines, streamed: a header line, then one line per frame, each out as soon as it is made.

    The header is tracks.json's (video, model, keypoints, skeleton) with "live": true for a live
    source; each frame line is one of tracks.json's `frames`, with "wall_time" (Unix seconds at
    capture) for a live source. Unlike the other formats the output is not held back until the
    end, so a pipe or `tail -f` sees every frame as it is tracked: each line goes out in one
    write with SIGINT/SIGTERM/SIGHUP held off, so an interrupted run leaves only whole lines, and
    they are kept (close() and abort() alike). `path` "-" is standard output.
    """

    streamed = True

    def __init__(self, path, video_info, model_info, skeleton):
        self._keypoint_count = len(skeleton["keypoints"])
        # Written in place, so a FIFO or a device can be written to as well.
        output = StreamedOutput(path)
        self._header = _tracks_header(video_info, model_info, skeleton)
        if video_info.get("live"):
            self._header["video"]["live"] = True
        self._file_names = _source_file_names(video_info)
        super().__init__(output)

    def _start(self):
        self._write_line(self._header)

    def _write(self, frame_result):
        self._write_line(_frame_json(frame_result, self._keypoint_count, self._file_names))

    def _write_line(self, value):
        self._output.write_line(_dumps(value))

    def _finish(self):
        self._output.close()

    def _release(self):
        self._output.release()


class CocoWriter(_TextFileWriter):
    """COCO keypoint results, the list that pycocotools and `staf-eval --coco` score: every
    decoded person of every frame (FrameResult.detections, tracked or not), its keypoints mapped
    to COCO-17 by name, with its score. image_id is the frame's index; for images it is the
    file name's number where the name is one (COCO's 000000000785.jpg is 785), and each result
    also gives the image's file_name, which staf-eval --coco matches by."""

    def __init__(self, path, video_info, model_info, skeleton):
        self._slots = coco.slots_of(skeleton["keypoints"])
        names = _source_file_names(video_info)
        self._images = None if names is None else [_coco_image(n, i) for i, n in enumerate(names)]
        super().__init__(path)

    def _start(self):
        super()._start()
        self._file.write("[")

    def _write(self, frame_result):
        image = {"image_id": int(frame_result.index)} if self._images is None else \
            self._images[frame_result.index]
        detections = frame_result.detections
        # A frame the network did not run on (--stride) has its interpolated people for these.
        interpolated = {} if frame_result.network_ran else {"interpolated": True}
        for keypoints, score in zip(coco.to_coco17(detections.keypoints, self._slots),
                                    detections.scores):
            keypoints = [round(float(v), 2) for v in keypoints.ravel()]
            self._write_element(image | {"category_id": 1, "keypoints": keypoints,
                                         "score": round(float(score), 4)} | interpolated)

    def _finish(self):
        self._file.write("\n]\n")
        super()._finish()


def _coco_image(name, index):
    """An image's id, its file name's number where the name is one, and its file name."""
    stem = os.path.splitext(name)[0]
    return {"image_id": int(stem) if stem.isdigit() else index, "file_name": name}


FORMATS = {"json": JsonWriter, "posetrack18": PoseTrack18Writer, "openpose": OpenPoseWriter,
           "jsonl": JsonLinesWriter, "coco": CocoWriter}


def make_writer(format, path, video_info, model_info, skeleton):
    """The writer for `format` (a name in FORMATS); `path` is a file, or a directory for
    openpose ("-" for standard output with jsonl).

    video_info: {"path", "width", "height", "fps", "frame_count"} (VideoSource.info()).
    model_info: {"name", "type", "topology"}. skeleton: a skeleton dict (skeletons.py).
    """
    if format not in FORMATS:
        raise ValueError(f"unknown output format {format!r}; expected one of {tuple(FORMATS)}")
    return FORMATS[format](path, video_info, model_info, skeleton)
