"""Writing tracks to disk: STAF's own JSON, PoseTrack 2018 JSON, or OpenPose-style per-frame JSON.

Every output appears atomically: it is written to a temporary file (or directory) beside the
target and renamed into place on close(), so a run that fails or is interrupted leaves nothing
behind, not even a half-written file, and never clobbers an earlier result with a partial one.
A file that is replaced keeps its mode; a symbolic link is followed, so its target is replaced
and the link kept. Special files (devices, FIFOs, sockets) are refused, never renamed over.
The exception is JSON Lines, streamed as it goes, a whole line at a time (JsonLinesWriter).
"""

import contextlib
import json
import os
import re
import shutil
import signal
import stat
import sys
import tempfile

import numpy as np

from .evaluation import HEAD_BOX_RULE, POSEVAL_SEQUENCE_TYPES, derived_head_box
from .skeletons import POSETRACK17_JOINTS, POSETRACK18_KEYPOINTS, POSETRACK18_SKELETON

FORMATS = ("json", "posetrack18", "openpose")  # written whole or not at all
STREAMED_FORMATS = ("jsonl",)  # written as they go, a whole line at a time

_UMASK = os.umask(0)
os.umask(_UMASK)

_SPECIAL_FILE_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


class OutputError(Exception):
    """An output cannot be written; the message is one line meant for the user."""


def check_writable(path, directory=False, special_ok=False):
    """Raise OutputError unless `path` (a file, or with directory=True a directory) can be created.

    Meant to be called before any work starts, so a bad -o fails in a second, not after an hour.
    special_ok: a device or FIFO may be the target (for outputs written in place, not renamed).
    """
    shown = os.fspath(path)
    if not directory and shown.endswith(("/", os.sep)):
        raise OutputError(f"cannot write {shown}: a name ending in '{shown[-1]}' is a directory; "
                          "give a file name")
    path = os.path.realpath(shown)
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise OutputError(f"cannot write {shown}: {parent} is not an existing directory")
    if os.path.exists(path):
        mode = os.stat(path).st_mode
        if directory and not stat.S_ISDIR(mode):
            raise OutputError(f"cannot write {shown}: it exists and is not a directory")
        if directory and os.listdir(path):
            raise OutputError(f"cannot write {shown}: the directory exists and is not empty")
        if not directory and stat.S_ISDIR(mode):
            raise OutputError(f"cannot write {shown}: it is a directory")
        for is_kind, kind in _SPECIAL_FILE_KINDS:
            if is_kind(mode) and not special_ok:
                raise OutputError(f"cannot write {shown}: it is {kind}, not a regular file "
                                  "(outputs are written beside it and renamed into place)")
    # Permissions, read-only file systems and the like: only trying tells for sure.
    try:
        fd, probe = tempfile.mkstemp(prefix=".staf-probe.", dir=parent)
    except OSError as error:
        raise OutputError(f"cannot write {shown}: {error.strerror}") from None
    os.close(fd)
    os.remove(probe)


def check_distinct(outputs, inputs):
    """Raise OutputError if an output is the same file as an input or as another output.

    outputs, inputs: (what, path) pairs such as ("--render", "overlay.mp4"), ("the model", path).
    Files that exist are compared with os.path.samefile (which sees hard links too), the others
    by their resolved paths.
    """
    for number, (what, path) in enumerate(outputs):
        for input_what, input_path in inputs:
            if _same_file(path, input_path):
                raise OutputError(f"cannot write {os.fspath(path)}: it is {input_what}")
        for other_what, other in outputs[:number]:
            if _same_file(path, other):
                raise OutputError(f"cannot write {os.fspath(path)}: {other_what} and {what} "
                                  "name the same file")


def _same_file(a, b):
    if os.path.exists(a) and os.path.exists(b):
        return os.path.samefile(a, b)
    return os.path.realpath(a) == os.path.realpath(b)


class AtomicOutput:
    """A temporary file or directory beside `path` that becomes `path` on commit().

    As a context manager it gives the temporary path, commits on a clean exit and discards on
    an error; an OSError inside (a full disk, say) comes out as OutputError.
    """

    def __init__(self, path, directory=False):
        check_writable(path, directory)
        self.shown = os.fspath(path)
        self.path = os.path.realpath(self.shown)
        self.directory = directory
        parent, name = os.path.split(self.path)
        # The real extension stays last: cv2.VideoWriter picks the container from it.
        suffix = ".partial" + os.path.splitext(name)[1]
        if directory:
            self.temp_path = tempfile.mkdtemp(prefix=f".{name}.", suffix=suffix, dir=parent)
        else:
            fd, self.temp_path = tempfile.mkstemp(prefix=f".{name}.", suffix=suffix, dir=parent)
            os.close(fd)

    def __enter__(self):
        return self.temp_path

    def __exit__(self, exc_type, exc, traceback):
        if exc_type is not None:
            self.discard()
            if issubclass(exc_type, OSError):
                raise self.error(exc) from None
            return
        self.commit()

    def error(self, os_error):
        """The OutputError to report an OSError met while writing this output."""
        return OutputError(f"cannot write {self.shown}: {os_error.strerror or os_error}")

    @contextlib.contextmanager
    def writing(self):
        """Turn an OSError while writing the temporary output into OutputError."""
        try:
            yield
        except OSError as error:
            raise self.error(error) from None

    def commit(self):
        """Flush to disk and rename into place."""
        try:
            if not self.directory or os.name == "posix":
                _fsync(self.temp_path)
            # mkstemp/mkdtemp make private files: give the result the mode of the file it
            # replaces, or else the mode a plain open() would.
            os.chmod(self.temp_path, self._final_mode())
            os.replace(self.temp_path, self.path)
            if os.name == "posix":  # elsewhere a directory cannot be opened to fsync it
                _fsync(os.path.dirname(self.path))
        except OSError as error:
            self.discard()
            raise self.error(error) from None

    def _final_mode(self):
        try:
            return stat.S_IMODE(os.stat(self.path).st_mode)
        except FileNotFoundError:
            return (0o777 if self.directory else 0o666) & ~_UMASK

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
    """An output in three steps: finish() writes its end, close() also puts it in place (commit),
    abort() throws it away. As a context manager: close() on a clean exit, abort() on an error.

    Several outputs of one run are all finished before any is committed, so that a late
    failure (a full disk) leaves none of them behind.
    """

    _state = "open"

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback):
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def finish(self):
        if self._state == "open":
            try:
                self._finish()
            except BaseException:
                self.abort()
                raise
            self._state = "finished"

    def close(self):
        self.finish()
        if self._state == "finished":
            self._state = "closed"
            self._output.commit()

    def abort(self):
        if self._state != "closed":
            self._state = "closed"
            try:
                self._release()
            finally:
                self._output.discard()

    def _finish(self):
        """Write what comes after the last frame and close handles."""

    def _release(self):
        """Close handles without finishing."""


class TrackWriter(CommitsOnExit):
    """Base of the writers: write(frame_result) per frame, then close() to commit or abort()."""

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
    def __init__(self, path):
        self._file = None
        super().__init__(AtomicOutput(path))

    def _start(self):
        self._file = open(self._output.temp_path, "w", encoding="utf-8")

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
        self._separator = "\n"
        super().__init__(path)

    def _start(self):
        super()._start()
        # The header object, left open ("}" cut off) for the frames array that follows.
        self._file.write(_dumps(self._header)[:-1] + ', "frames": [')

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
        self._separator = "\n"
        super().__init__(path)

    def _start(self):
        super()._start()
        self._file.write('{"annotations": [')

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
    # A pattern holds a printf integer field such as %06d; a name like x_100%.mp4 is a file.
    if re.search(r"%\d*d", os.path.basename(video_path)):
        return os.path.basename(os.path.dirname(video_path))
    return os.path.splitext(os.path.basename(video_path))[0]


class OpenPoseWriter(TrackWriter):
    """One JSON file per frame in a directory, as OpenPose's --write_json writes them."""

    def __init__(self, directory, video_info, skeleton):
        self._keypoint_count = len(skeleton["keypoints"])
        self._stem = _sequence_name(video_info["path"])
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
        self._keypoint_count = len(skeleton["keypoints"])
        self._to_stdout = os.fspath(path) == "-"
        self._owns_fd = not self._to_stdout  # until it is closed
        if self._to_stdout:
            try:
                sys.stdout.flush()  # whatever was printed before comes first
                self._fd = sys.stdout.fileno()
            except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
                raise OutputError("standard output is not a file here; give -o a path") from None
        else:
            # Written in place, so a FIFO or a device can be written to as well.
            check_writable(path, special_ok=True)
            self._path = os.path.abspath(os.fspath(path))
            try:
                self._fd = os.open(self._path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            except OSError as error:
                raise OutputError(f"cannot write {self._path}: {error.strerror}") from None
        self._header = _tracks_header(video_info, model_info, skeleton)
        if video_info.get("live"):
            self._header["video"]["live"] = True
        super().__init__(_StreamedOutput(self._name()))

    def _start(self):
        self._write_line(self._header)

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

    def _finish(self):
        if self._owns_fd:
            self._owns_fd = False
            try:
                with contextlib.suppress(OSError):  # a FIFO or a device may not fsync
                    os.fsync(self._fd)
            finally:
                os.close(self._fd)

    def _release(self):
        if self._owns_fd:
            self._owns_fd = False
            with contextlib.suppress(OSError):
                os.close(self._fd)


class _StreamedOutput:
    """What a streamed writer writes through: in place, so nothing to commit or discard."""

    def __init__(self, shown):
        self.shown = shown

    error = AtomicOutput.error
    writing = AtomicOutput.writing

    def commit(self):
        pass

    def discard(self):
        pass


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
