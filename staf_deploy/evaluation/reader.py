"""Reading PoseTrack 2017 (annolist) and 2018 (COCO-style) files into Sequences of Frames of Poses."""

import glob
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import posetrack
from .rules import Rules

HEAD_SIZE_FACTOR = 0.6
# poseval's limits: a score it puts in for a missing one, and the track ids it accepts.
POSEVAL_MISSING_SCORE = -9999
POSEVAL_MAX_TRACK_ID = 10000

_JOINT = {name: index for index, name in enumerate(posetrack.JOINTS)}


class EvaluationError(Exception):
    """Input that cannot be evaluated; the message says what and where."""


@dataclass
class Pose:
    track_id: int | None
    joints: np.ndarray  # (15, 2) x, y in pixels; NaN where the joint is absent
    scores: np.ndarray  # (15,) keypoint scores; NaN where absent (always for ground truth)
    head_size: float = float("nan")  # 0.6 * head box diagonal; NaN when there is no head box
    head_box_derived: bool = False  # the file says its head box was derived from keypoints

    @property
    def present(self):
        return ~np.isnan(self.joints[:, 0])


@dataclass
class Frame:
    name: str
    frame_id: int | None
    labelled: bool
    people: list  # list[Pose]
    ignore_regions: list = field(default_factory=list)  # polygons, each (N, 2)
    listed: int = 0  # people listed in the file, with or without points (poseval drops on 0)


@dataclass
class Sequence:
    name: str
    source: str  # the file it was read from
    frames: list  # list[Frame] in file order
    warnings: list = field(default_factory=list)  # what poseval would do differently


def read_sequences(path, predictions=False, rules=Rules.POSEVAL):
    """Sequences from a PoseTrack 2017 or 2018 JSON file, or a folder of them, by file stem.

    With `predictions` every joint must carry a score where `rules.scores_required` (else, as
    poseval does, a missing one is read as -9999 with a warning). Folders are read in poseval's
    order (the directory's own), or sorted by name where `rules.folders_sorted`.
    """
    return read_sequence_files(sequence_files(path, rules), predictions, rules)


def sequence_files(path, rules=Rules.POSEVAL):
    """The JSON files of a folder, in the order read_sequences reads them, or [path] for a file."""
    path = Path(path)
    if path.is_dir():
        files = [Path(name) for name in glob.glob(os.path.join(glob.escape(str(path)), "*.json"))]
        if rules.folders_sorted:
            files.sort()
        if not files:
            raise EvaluationError(f"no .json files in folder {path}")
        return files
    if path.is_file():
        return [path]
    raise EvaluationError(f"no such file or folder: {path}")


def read_sequence_files(files, predictions=False, rules=Rules.POSEVAL):
    """{file stem: Sequence} of these PoseTrack files, as read_sequences reads them."""
    return {file.stem: _read_sequence_file(file, predictions, rules) for file in files}


def _read_sequence_file(path, predictions, rules):
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as error:
        raise EvaluationError(f"cannot read {path}: {error}") from None
    except json.JSONDecodeError as error:
        raise EvaluationError(f"{path} is not valid JSON: {error}") from None
    except RecursionError:
        raise EvaluationError(f"{path} is nested too deeply to be PoseTrack JSON") from None
    if isinstance(data, dict) and "annolist" in data:
        layout, read = "PoseTrack 2017", _read_annolist
    elif isinstance(data, dict) and "images" in data and "annotations" in data:
        layout, read = "PoseTrack 2018", _read_coco_style
    else:
        raise EvaluationError(
            f"{path} is neither PoseTrack 2017 ('annolist') nor PoseTrack 2018 "
            "('images' and 'annotations') JSON")
    sequence = Sequence(path.stem, str(path), [])
    reader = _Reader(predictions, rules)
    try:
        sequence.frames = list(read(data, reader))
    except EvaluationError as error:
        raise EvaluationError(f"{path}: {error}") from None
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, OverflowError) as error:
        raise EvaluationError(
            f"{path} is not valid {layout} JSON ({type(error).__name__}: {error})") from None
    names = [frame.name for frame in sequence.frames]
    if len(set(names)) != len(names):
        twice = next(name for name in names if names.count(name) > 1)
        raise EvaluationError(f"{path}: frame {twice!r} appears twice")
    for frame in sequence.frames:
        _check_unique_track_ids(frame, path)
    sequence.warnings = [f"{path}: {warning}" for warning in reader.warnings]
    return sequence


class _Reader:
    """Field checks shared by both layouts; collects what poseval would do otherwise."""

    def __init__(self, predictions, rules):
        self.predictions = predictions
        self.rules = rules
        self.warnings = []
        self._warned = set()

    def warn(self, message, kind=None):
        """Add a warning, once per message, or once per kind where given."""
        kind = kind or message
        if kind not in self._warned:
            self._warned.add(kind)
            self.warnings.append(message)

    def coordinate(self, value, frame_name):
        number = float(_scalar(value))
        if not np.isfinite(number):
            raise EvaluationError(f"a keypoint or head box in frame {frame_name!r} has coordinate {number}")
        return number

    def score(self, value, frame_name):
        value = _scalar(value) if value is not None and value != [] else None
        if value is None:
            if not self.predictions:
                return np.nan
            if self.rules.scores_required:
                raise EvaluationError(
                    f"a predicted joint in frame {frame_name!r} has no score (PoseTrack 2018: "
                    "'scores' per annotation; 2017: 'score' per point)")
            self.warn(f"predicted joints without a score are ranked last with score "
                      f"{POSEVAL_MISSING_SCORE}, as poseval does")
            return float(POSEVAL_MISSING_SCORE)
        score = float(value)
        if not np.isfinite(score):
            raise EvaluationError(f"a keypoint score in frame {frame_name!r} is {score}")
        return score

    def track_id(self, record):
        track_id = record.get("track_id")
        if track_id is None or track_id == []:
            return None
        track_id = int(_scalar(track_id))
        if track_id >= POSEVAL_MAX_TRACK_ID:
            self.warn(f"track id {track_id} is >= {POSEVAL_MAX_TRACK_ID}, which poseval rejects",
                      kind="track_id")
        return track_id


def _read_annolist(data, reader):
    for entry in data["annolist"]:
        name = _image_name(entry["image"][0]["name"])
        people = []
        rects = entry.get("annorect") or []
        for rect in rects:
            annopoints = rect.get("annopoints") or []
            if not annopoints or "point" not in annopoints[0]:
                continue  # no point list: poseval removes such a person
            joints, scores = _empty_joints()
            for point in annopoints[0]["point"] or []:
                joint = _joint_id(point["id"], name)
                joints[joint] = (reader.coordinate(point["x"], name),
                                 reader.coordinate(point["y"], name))
                scores[joint] = reader.score(point.get("score"), name)
            head_box = [rect.get(key) for key in ("x1", "y1", "x2", "y2")]
            head_size = float("nan")
            if None not in head_box and [] not in head_box:
                x1, y1, x2, y2 = (reader.coordinate(value, name) for value in head_box)
                head_size = box_head_size(x1, y1, x2, y2)
            people.append(Pose(reader.track_id(rect), joints, scores, head_size))
        regions = [
            np.array([[float(_scalar(p["x"])), float(_scalar(p["y"]))] for p in region["point"]])
            for region in entry.get("ignore_regions") or []
        ]
        labelled = bool(_scalar(entry.get("is_labeled", [1])))
        yield Frame(name, None, labelled, people, regions, listed=len(rects))


def _image_name(name):
    if not isinstance(name, str):
        raise EvaluationError(f"an image name is {name!r}, not a string")
    return name


def _joint_id(value, frame_name):
    value = _scalar(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) \
            or not 0 <= value < len(posetrack.JOINTS):
        raise EvaluationError(
            f"a point in frame {frame_name!r} has id {value!r}; PoseTrack 2017 ids are 0 to "
            f"{len(posetrack.JOINTS) - 1}")
    return int(value)


def _read_coco_style(data, reader):
    slot_joints = _slot_joints(data.get("categories"), reader)
    frames = {}
    for image in data["images"]:
        name = _image_name(image.get("file_name") or str(image["frame_id"]))
        frame_id = image.get("frame_id")
        regions = [
            np.column_stack([np.asarray(xs, float), np.asarray(ys, float)])
            for xs, ys in zip(image.get("ignore_regions_x") or [], image.get("ignore_regions_y") or [])
        ]
        labelled = bool(_scalar(image.get("is_labeled", True)))
        if image["id"] in frames:
            raise EvaluationError(f"image id {image['id']!r} appears twice")
        frames[image["id"]] = Frame(name, None if frame_id is None else int(frame_id), labelled,
                                    [], regions)
        if not reader.rules.any_file_names and image.get("file_name") \
                and not _poseval_reads_name(name):
            reader.warn(f"poseval cannot read this file: file_name {name!r} is not PoseTrack-style "
                        "('NNNNNN_mpii_.../NNNNNN.jpg')", kind="file_name")
    for annotation in data["annotations"]:
        if annotation["image_id"] not in frames:
            raise EvaluationError(
                f"annotation refers to image_id {annotation['image_id']!r}, which no image has")
        frame = frames[annotation["image_id"]]
        frame.listed += 1
        keypoints = np.asarray(annotation.get("keypoints") or np.zeros(3 * len(slot_joints)), float)
        keypoints = keypoints.reshape(len(slot_joints), 3)
        given_scores = annotation.get("scores") or None
        joints, scores = _empty_joints()
        for slot, joint in enumerate(slot_joints):
            x, y, visibility = keypoints[slot]
            if joint is None or (x == 0 and y == 0 and visibility == 0):
                continue
            joints[joint] = reader.coordinate(x, frame.name), reader.coordinate(y, frame.name)
            score = given_scores[slot] if given_scores is not None else None
            scores[joint] = reader.score(score, frame.name)
        head_size = float("nan")
        if annotation.get("bbox_head"):
            x, y, width, height = (reader.coordinate(value, frame.name) for value in annotation["bbox_head"])
            head_size = box_head_size(x, y, x + width, y + height)
        frame.people.append(Pose(reader.track_id(annotation), joints, scores, head_size,
                                 bool(annotation.get("bbox_head_derived"))))
    yield from frames.values()


def _slot_joints(categories, reader):
    """The joint index of each keypoint slot (None for the ears and unknown names)."""
    names = None
    if isinstance(categories, list) and categories and isinstance(categories[0], dict):
        names = categories[0].get("keypoints")
    if not names:
        reader.warn("no keypoint names in 'categories', which poseval needs: slots read in "
                    "PoseTrack's 17-slot order")
        names = posetrack.KEYPOINTS
    if not all(isinstance(name, str) for name in names):
        raise EvaluationError("the keypoint names in 'categories' are not all strings")
    missing = [name for name in posetrack.JOINTS if name not in names]
    if missing:
        reader.warn(f"poseval rejects this file: 'categories' lacks {', '.join(missing)} "
                    "(COCO keypoint names?); read by name, those joints are absent")
    return [_JOINT.get(name) for name in names]


def _poseval_reads_name(file_name):
    return (posetrack.is_sequence_name(os.path.basename(os.path.dirname(file_name)))
            and posetrack.frame_number(file_name) is not None)


def box_head_size(x1, y1, x2, y2):
    """The head size of a head box from (x1, y1) to (x2, y2): 0.6 times its diagonal."""
    return HEAD_SIZE_FACTOR * float(np.linalg.norm(np.subtract([x2, y2], [x1, y1])))


def _empty_joints():
    return np.full((len(posetrack.JOINTS), 2), np.nan), np.full(len(posetrack.JOINTS), np.nan)


def _scalar(value):
    """PoseTrack 2017 wraps single values in one-element lists; accept either."""
    return value[0] if isinstance(value, list) else value


def _check_unique_track_ids(frame, path):
    track_ids = [person.track_id for person in frame.people if person.track_id is not None]
    for track_id in set(track_ids):
        if track_ids.count(track_id) > 1:
            raise EvaluationError(f"{path}: track id {track_id} appears twice in frame {frame.name!r}")
