"""Writing tracks to disk: STAF's own JSON, PoseTrack 2018 JSON, or OpenPose-style per-frame JSON.

Every output appears atomically: it is written to a temporary file (or directory) beside the
target and renamed into place on close(), so a run that fails or is interrupted leaves nothing
behind, not even a half-written file, and never clobbers an earlier result with a partial one.
A file that is replaced keeps its mode; a symbolic link is followed, so its target is replaced
and the link kept. Special files (devices, FIFOs, sockets) are refused, never renamed over.
"""

import contextlib
import json
import os
import re
import shutil
import stat
import tempfile

from .skeletons import POSETRACK18_KEYPOINTS, POSETRACK18_SKELETON

FORMATS = ("json", "posetrack18", "openpose")

_UMASK = os.umask(0)
os.umask(_UMASK)

_SPECIAL_FILE_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


class OutputError(Exception):
    """An output cannot be written; the message is one line meant for the user."""


def check_writable(path, directory=False):
    """Raise OutputError unless `path` (a file, or with directory=True a directory) can be created.

    Meant to be called before any work starts, so a bad -o fails in a second, not after an hour.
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
            if is_kind(mode):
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
        self._header = {
            "video": {key: video_info[key] for key in ("path", "width", "height", "fps", "frame_count")},
            "model": {key: model_info[key] for key in ("name", "type", "topology")},
            "keypoints": list(skeleton["keypoints"]),
            "skeleton": [list(limb) for limb in skeleton["limbs"]],
        }
        self._separator = "\n"
        super().__init__(path)

    def _start(self):
        super()._start()
        # The header object, left open ("}" cut off) for the frames array that follows.
        self._file.write(_dumps(self._header)[:-1] + ', "frames": [')

    def _write(self, frame_result):
        frame = {
            "index": int(frame_result.index),
            "time": round(float(frame_result.time), 3),
            "people": [_person_json(person, self._keypoint_count) for person in frame_result.people],
        }
        self._file.write(self._separator + _dumps(frame))
        self._separator = ",\n"

    def _finish(self):
        self._file.write("\n]}\n")
        super()._finish()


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
    """COCO-style PoseTrack 2018 JSON, as the PoseTrack evaluation (poseval) reads it.

    poseval finds the sequence and frame number from each image's file_name, so it is
    "{sequence}/{frame:06d}.jpg" with the sequence named after the video (for PoseTrack data,
    e.g. "000342_mpii_test"). Annotations are streamed to disk; only the small per-frame image
    records are kept until close(), which needs the frame total for their "nframes".
    """

    def __init__(self, path, video_info, skeleton, sequence_name=None):
        self._keypoint_count = len(skeleton["keypoints"])
        self._slot_sources = list(skeleton["posetrack18_map"])
        if len(self._slot_sources) != len(POSETRACK18_KEYPOINTS):
            raise ValueError("skeleton['posetrack18_map'] must have one entry per PoseTrack 2018 slot")
        self._sequence = sequence_name or _sequence_name(video_info["path"])
        number = re.match(r"\d+", self._sequence)
        self._vid_number = int(number.group()) if number else 0
        self._vid_id = number.group() if number else self._sequence
        self._images = []
        self._separator = "\n"
        super().__init__(path)

    def _start(self):
        super()._start()
        self._file.write('{"annotations": [')

    def _write(self, frame_result):
        image_id = self._vid_number * 10000 + int(frame_result.index)
        self._images.append({
            "id": image_id,
            "file_name": f"{self._sequence}/{int(frame_result.index):06d}.jpg",
            "frame_id": image_id,
            "vid_id": self._vid_id,
            "is_labeled": True,
        })
        for number, person in enumerate(frame_result.people):
            annotation = self._annotation(person)
            annotation["image_id"] = image_id
            annotation["id"] = image_id * 100 + number
            self._file.write(self._separator + _dumps(annotation))
            self._separator = ",\n"

    def _annotation(self, person):
        keypoints = _checked_keypoints(person, self._keypoint_count)
        flat, scores = [], []
        for source in self._slot_sources:
            x, y, confidence = keypoints[source] if source >= 0 else (0.0, 0.0, 0.0)
            flat += [round(x, 2), round(y, 2), 1 if confidence > 0 else 0]
            scores.append(round(confidence, 3))
        return {
            "track_id": int(person.id),
            "category_id": 1,
            "keypoints": flat,
            "scores": scores,
            "score": round(float(person.score), 3),
            "bbox": [round(value, 2) for value in person.bbox],
        }

    def _finish(self):
        for image in self._images:
            image["nframes"] = len(self._images)
        category = {"id": 1, "name": "person", "supercategory": "person",
                    "keypoints": POSETRACK18_KEYPOINTS, "skeleton": POSETRACK18_SKELETON}
        images = ",\n".join(_dumps(image) for image in self._images)
        self._file.write(f'\n], "images": [\n{images}\n], "categories": [{_dumps(category)}]}}\n')
        super()._finish()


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


def make_writer(format, path, video_info, model_info, skeleton):
    """The writer for `format` (one of FORMATS); `path` is a file, or a directory for openpose.

    video_info: {"path", "width", "height", "fps", "frame_count"} (VideoSource.info()).
    model_info: {"name", "type", "topology"}. skeleton: a skeleton dict (skeletons.py).
    """
    if format == "json":
        return JsonWriter(path, video_info, model_info, skeleton)
    if format == "posetrack18":
        return PoseTrack18Writer(path, video_info, skeleton)
    if format == "openpose":
        return OpenPoseWriter(path, video_info, skeleton)
    raise ValueError(f"unknown output format {format!r}; expected one of {FORMATS}")
