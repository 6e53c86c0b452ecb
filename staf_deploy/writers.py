"""Writing tracks to disk: STAF's own JSON, PoseTrack 2018 JSON, or OpenPose-style per-frame JSON.

Every output appears atomically: it is written to a temporary file (or directory) beside the
target and renamed into place on close(), so a run that fails or is interrupted leaves nothing
behind, not even a half-written file, and never clobbers an earlier result with a partial one.
The exception is JSON Lines, streamed as it goes, a whole line at a time (JsonLinesWriter).
"""

import json
import os
import re
import shutil
import signal
import sys
import tempfile

import numpy as np

from .evaluation import HEAD_BOX_RULE, POSEVAL_SEQUENCE_TYPES, derived_head_box
from .skeletons import POSETRACK17_JOINTS, POSETRACK18_KEYPOINTS, POSETRACK18_SKELETON

FORMATS = ("json", "posetrack18", "openpose")  # written whole or not at all
STREAMED_FORMATS = ("jsonl",)  # written as they go, a whole line at a time

_UMASK = os.umask(0)
os.umask(_UMASK)


class OutputError(Exception):
    """An output cannot be written; the message is one line meant for the user."""


def check_writable(path, directory=False):
    """Raise OutputError unless `path` (a file, or with directory=True a directory) can be created.

    Meant to be called before any work starts, so a bad -o fails in a second, not after an hour.
    """
    path = os.path.abspath(os.fspath(path))
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise OutputError(f"cannot write {path}: {parent} is not an existing directory")
    if directory:
        if os.path.exists(path) and not os.path.isdir(path):
            raise OutputError(f"cannot write {path}: it exists and is not a directory")
        if os.path.isdir(path) and os.listdir(path):
            raise OutputError(f"cannot write {path}: the directory exists and is not empty")
    elif os.path.isdir(path):
        raise OutputError(f"cannot write {path}: it is a directory")
    # Permissions, read-only file systems and the like: only trying tells for sure.
    try:
        fd, probe = tempfile.mkstemp(prefix=".staf-probe.", dir=parent)
    except OSError as error:
        raise OutputError(f"cannot write {path}: {error.strerror}") from None
    os.close(fd)
    os.remove(probe)


class AtomicOutput:
    """A temporary file or directory beside `path` that becomes `path` on commit()."""

    def __init__(self, path, directory=False):
        check_writable(path, directory)
        self.path = os.path.abspath(os.fspath(path))
        self.directory = directory
        parent, name = os.path.split(self.path)
        # The real extension stays last: cv2.VideoWriter picks the container from it.
        suffix = ".partial" + os.path.splitext(name)[1]
        if directory:
            self.temp_path = tempfile.mkdtemp(prefix=f".{name}.", suffix=suffix, dir=parent)
        else:
            fd, self.temp_path = tempfile.mkstemp(prefix=f".{name}.", suffix=suffix, dir=parent)
            os.close(fd)

    def commit(self):
        """Flush to disk and rename into place."""
        try:
            if not self.directory or os.name == "posix":
                _fsync(self.temp_path)
            # mkstemp/mkdtemp make private files; give the result the mode a plain open() would.
            os.chmod(self.temp_path, (0o777 if self.directory else 0o666) & ~_UMASK)
            os.replace(self.temp_path, self.path)
            if os.name == "posix":  # elsewhere a directory cannot be opened to fsync it
                _fsync(os.path.dirname(self.path))
        except OSError as error:
            self.discard()
            raise OutputError(f"cannot write {self.path}: {error.strerror}") from None

    def discard(self):
        if self.directory:
            shutil.rmtree(self.temp_path, ignore_errors=True)
        elif os.path.exists(self.temp_path):
            os.remove(self.temp_path)


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class CommitsOnExit:
    """A context manager that calls close() (commit) on a clean exit and abort() on an error."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback):
        if exc_type is None:
            self.close()
        else:
            self.abort()


class TrackWriter(CommitsOnExit):
    """Base of the writers: write(frame_result) per frame, then close() to commit or abort()."""

    def __init__(self, output):
        self._output = output
        self._open = True

    def write(self, frame_result):
        if not self._open:
            raise ValueError("write() on a closed writer")
        self._write(frame_result)

    def close(self):
        if self._open:
            self._open = False
            try:
                self._finish()
            except BaseException:
                self._release()
                self._output.discard()
                raise
            self._output.commit()

    def abort(self):
        if self._open:
            self._open = False
            self._release()
            self._output.discard()

    def _write(self, frame_result):
        raise NotImplementedError

    def _finish(self):
        """Write what comes after the last frame and close handles."""

    def _release(self):
        """Close handles without finishing."""


class _TextFileWriter(TrackWriter):
    def __init__(self, path):
        super().__init__(AtomicOutput(path))
        self._file = open(self._output.temp_path, "w", encoding="utf-8")

    def _release(self):
        self._file.close()

    def _finish(self):
        self._file.close()


class JsonWriter(_TextFileWriter):
    """STAF's own format: one JSON document, streamed to disk a frame per line."""

    def __init__(self, path, video_info, model_info, skeleton):
        super().__init__(path)
        self._keypoint_count = len(skeleton["keypoints"])
        header = _tracks_header(video_info, model_info, skeleton)
        # The header object, left open ("}" cut off) for the frames array that follows.
        self._file.write(_dumps(header)[:-1] + ', "frames": [')
        self._separator = "\n"

    def _write(self, frame_result):
        frame = _frame_json(frame_result, self._keypoint_count)
        self._file.write(self._separator + _dumps(frame))
        self._separator = ",\n"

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


def _frame_json(frame_result, keypoint_count):
    frame = {
        "index": int(frame_result.index),
        "time": round(float(frame_result.time), 3),
        "people": [_person_json(person, keypoint_count) for person in frame_result.people],
    }
    if frame_result.wall_time is not None:
        frame["wall_time"] = round(float(frame_result.wall_time), 3)
    return frame


def _person_json(person, keypoint_count):
    keypoints = _checked_keypoints(person, keypoint_count)
    return {
        "id": int(person.id),
        "score": round(float(person.score), 3),
        "bbox": [round(value, 2) for value in person.bbox],
        "keypoints": [[round(x, 2), round(y, 2), round(c, 3)] for x, y, c in keypoints],
    }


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
    PoseTrack-style, "NNNNNN_mpii_...": a video named so keeps its name, any other is called
    "000000_mpii_{video name}". Images are "images/{sequence}/{frame:06d}.jpg" with poseval's
    numeric ids (frame_id = id = T SSSSSS FFFF: source type, sequence number, frame). Keypoints
    are in PoseTrack's 17 slots with its names in "categories". Every person gets a square
    "bbox_head" derived from its keypoints (evaluation.derived_head_box), flagged with
    "bbox_head_derived"; a person whose keypoints give none (fewer than two distinct PoseTrack
    joints) is left out, and "info" counts them. Annotations are streamed to disk; only the
    small per-frame image records are kept until close(), which needs the frame total.
    """

    def __init__(self, path, video_info, skeleton, sequence_name=None):
        super().__init__(path)
        self._keypoint_count = len(skeleton["keypoints"])
        self._slot_sources = list(skeleton["posetrack18_map"])
        if len(self._slot_sources) != len(POSETRACK18_KEYPOINTS):
            raise ValueError("skeleton['posetrack18_map'] must have one entry per PoseTrack 2018 slot")
        self._sequence = _posetrack_sequence_name(sequence_name or _sequence_name(video_info["path"]))
        number, source = self._sequence.split("_")[:2]
        self._vid_id = number
        self._first_frame_id = (POSEVAL_SEQUENCE_TYPES.index(source) + 1) * 10**10 + int(number) * 10**4
        self._images = []
        self._annotation_count = 0
        self._left_out = 0
        self._file.write('{"annotations": [')
        self._separator = "\n"

    def _write(self, frame_result):
        frame_id = self._first_frame_id + int(frame_result.index)
        self._images.append({
            "id": frame_id,
            "file_name": f"images/{self._sequence}/{int(frame_result.index):06d}.jpg",
            "frame_id": frame_id,
            "vid_id": self._vid_id,
            "is_labeled": True,
        })
        for person in frame_result.people:
            annotation = self._annotation(person)
            if annotation is None:
                self._left_out += 1
                continue
            annotation["image_id"] = frame_id
            annotation["id"] = self._annotation_count
            self._annotation_count += 1
            self._file.write(self._separator + _dumps(annotation))
            self._separator = ",\n"

    def _annotation(self, person):
        keypoints = _checked_keypoints(person, self._keypoint_count)
        flat, scores = [], []
        joints = np.full((len(POSETRACK17_JOINTS), 2), np.nan)
        for name, source in zip(POSETRACK18_KEYPOINTS, self._slot_sources):
            x, y, confidence = keypoints[source] if source >= 0 else (0.0, 0.0, 0.0)
            x, y = round(x, 2), round(y, 2)
            flat += [x, y, 1 if confidence > 0 else 0]
            scores.append(round(confidence, 3))
            if confidence > 0 and name in POSETRACK17_JOINTS:
                joints[POSETRACK17_JOINTS.index(name)] = x, y
        head_box = derived_head_box(joints)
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
        }

    def _finish(self):
        for image in self._images:
            image["nframes"] = len(self._images)
        category = {"id": 1, "name": "person", "supercategory": "person",
                    "keypoints": POSETRACK18_KEYPOINTS, "skeleton": POSETRACK18_SKELETON}
        info = {"description": "STAF tracks (staf-track --format posetrack18)",
                "bbox_head": f"derived from the keypoints: {HEAD_BOX_RULE}",
                "people_left_out_without_head_box": self._left_out}
        images = ",\n".join(_dumps(image) for image in self._images)
        self._file.write(f'\n], "images": [\n{images}\n], "categories": [{_dumps(category)}], '
                         f'"info": {_dumps(info)}}}\n')
        super()._finish()


def _posetrack_sequence_name(name):
    """`name` if it is PoseTrack-style ("NNNNNN_mpii_..."), else "000000_mpii_{name}"."""
    parts = name.split("_")
    if len(parts) > 1 and parts[0].isdigit() and parts[1] in POSEVAL_SEQUENCE_TYPES:
        return name
    return f"000000_mpii_{name}"


def _sequence_name(video_path):
    """The video's name without extension; for an image-sequence pattern, its directory's name."""
    video_path = os.path.abspath(os.fspath(video_path))
    if "%" in os.path.basename(video_path):
        return os.path.basename(os.path.dirname(video_path))
    return os.path.splitext(os.path.basename(video_path))[0]


class OpenPoseWriter(TrackWriter):
    """One JSON file per frame in a directory, as OpenPose's --write_json writes them."""

    def __init__(self, directory, video_info, skeleton):
        super().__init__(AtomicOutput(directory, directory=True))
        self._keypoint_count = len(skeleton["keypoints"])
        self._stem = _sequence_name(video_info["path"])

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
            })
        name = f"{self._stem}_{int(frame_result.index):012d}_keypoints.json"
        with open(os.path.join(self._output.temp_path, name), "w", encoding="utf-8") as file:
            file.write(_dumps({"version": 1.3, "people": people}))
            file.flush()
            os.fsync(file.fileno())


class OutputClosed(OutputError):
    """Whoever reads the output (the other end of a pipe) has gone away."""


# Held off while a line is written, so that an interrupted run never leaves half a line.
_HELD_SIGNALS = {getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                 if hasattr(signal, name)}


class JsonLinesWriter(TrackWriter):
    """JSON Lines, streamed: a header line, then one line per frame, each out as soon as it is made.

    The header is tracks.json's (video, model, keypoints, skeleton) with "live": true for a live
    source; each frame line is one of tracks.json's `frames`, with "wall_time" (Unix seconds at
    capture) for a live source. Unlike the other formats the output is not held back until the
    end, so a pipe or `tail -f` sees every frame as it is tracked: each line goes out in one
    write with SIGINT/SIGTERM/SIGHUP held off, so an interrupted run leaves only whole lines, and
    they are kept (close() and abort() alike). `path` "-" is standard output.
    """

    def __init__(self, path, video_info, model_info, skeleton):
        super().__init__(output=None)
        self._keypoint_count = len(skeleton["keypoints"])
        self._to_stdout = os.fspath(path) == "-"
        if self._to_stdout:
            try:
                sys.stdout.flush()  # whatever was printed before comes first
                self._fd = sys.stdout.fileno()
            except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
                raise OutputError("standard output is not a file here; give -o a path") from None
        else:
            check_writable(path)
            self._path = os.path.abspath(os.fspath(path))
            try:
                self._fd = os.open(self._path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            except OSError as error:
                raise OutputError(f"cannot write {self._path}: {error.strerror}") from None
        header = _tracks_header(video_info, model_info, skeleton)
        if video_info.get("live"):
            header["video"]["live"] = True
        self._write_line(header)

    def _write(self, frame_result):
        self._write_line(_frame_json(frame_result, self._keypoint_count))

    def _write_line(self, value):
        data = memoryview((_dumps(value) + "\n").encode())
        held = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_SIGNALS) \
            if hasattr(signal, "pthread_sigmask") else None
        try:
            while data:
                data = data[os.write(self._fd, data):]
        except BrokenPipeError:
            raise OutputClosed("the output was closed by its reader") from None
        except OSError as error:
            raise OutputError(f"cannot write {self._name()}: {error.strerror}") from None
        finally:
            if held is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def _name(self):
        return "standard output" if self._to_stdout else self._path

    def close(self):
        if self._open:
            self._open = False
            if not self._to_stdout:
                try:
                    os.fsync(self._fd)
                finally:
                    os.close(self._fd)

    def abort(self):
        if self._open:
            self._open = False
            if not self._to_stdout:
                os.close(self._fd)


def make_writer(format, path, video_info, model_info, skeleton):
    """The writer for `format` (one of FORMATS or STREAMED_FORMATS); `path` is a file, or a
    directory for openpose ("-" for standard output with jsonl).

    video_info: {"path", "width", "height", "fps", "frame_count"} (VideoSource.info()).
    model_info: {"name", "type", "topology"}. skeleton: a skeleton dict (skeletons.py).
    """
    if format == "json":
        return JsonWriter(path, video_info, model_info, skeleton)
    if format == "posetrack18":
        return PoseTrack18Writer(path, video_info, skeleton)
    if format == "openpose":
        return OpenPoseWriter(path, video_info, skeleton)
    if format == "jsonl":
        return JsonLinesWriter(path, video_info, model_info, skeleton)
    raise ValueError(f"unknown output format {format!r}; expected one of "
                     f"{FORMATS + STREAMED_FORMATS}")
