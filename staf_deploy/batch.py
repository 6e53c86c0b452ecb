"""Many videos: which inputs, where each one's output goes, and one video's work (a staf-batch task).

Nothing here needs Ray: staf-batch (cli/batch.py) runs `track_one` as one Ray task per video.
Each output appears whole under its final name or not at all (written under a hidden temporary
name in the same folder, then renamed), so "the output exists" means "that video is done".
"""

import glob
import hashlib
import json
import os
import shutil
import time
from urllib.parse import urlparse

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv",
                    ".flv", ".ts", ".mts")
LIST_EXTENSIONS = (".txt", ".list")
OUTPUT_EXTENSIONS = {"json": ".json", "posetrack18": ".json", "jsonl": ".jsonl", "openpose": ""}


class BatchInputError(Exception):
    """An input argument names nothing to track; one line meant for the user."""


def is_url(name):
    return "://" in name


def collect_inputs(arguments):
    """The videos named by folders (their video files, recursively), globs, list files
    (.txt/.list: a path or URL per line, # comments) and plain paths or URLs, each once, in order.
    """
    found = []
    for argument in arguments:
        argument = os.fspath(argument)
        if is_url(argument):
            found.append(argument)
        elif os.path.isdir(argument):
            videos = sorted(path for path in glob.glob(os.path.join(argument, "**", "*"), recursive=True)
                            if path.lower().endswith(VIDEO_EXTENSIONS) and os.path.isfile(path))
            if not videos:
                raise BatchInputError(f"{argument}: no video files in this folder")
            found += videos
        elif argument.lower().endswith(LIST_EXTENSIONS) and os.path.isfile(argument):
            found += _read_list(argument)
        elif glob.has_magic(argument):
            matches = sorted(path for path in glob.glob(argument, recursive=True) if os.path.isfile(path))
            if not matches:
                raise BatchInputError(f"{argument}: matches no file")
            found += matches
        else:
            found.append(argument)  # a missing file is reported as that video's failure
    unique = {}
    for name in found:
        unique.setdefault(name if is_url(name) else os.path.abspath(name), None)
    return list(unique)


def _read_list(path):
    try:
        with open(path, encoding="utf-8") as file:
            lines = [line.strip() for line in file]
    except (OSError, UnicodeDecodeError) as error:
        raise BatchInputError(f"{path}: cannot read the list ({error})") from None
    base = os.path.dirname(os.path.abspath(path))
    return [line if is_url(line) else os.path.join(base, line)
            for line in lines if line and not line.startswith("#")]


def output_names(inputs, output_format):
    """{input: output file (or folder) name}: the input's name without extension, made unique
    with a short hash of the full path where two inputs share a name."""
    stems = {name: _stem(name) for name in inputs}
    counts = {}
    for stem in stems.values():
        counts[stem] = counts.get(stem, 0) + 1
    extension = OUTPUT_EXTENSIONS[output_format]
    names = {}
    for name, stem in stems.items():
        if counts[stem] > 1:
            stem += "-" + hashlib.sha1(name.encode()).hexdigest()[:8]
        names[name] = stem + extension
    return names


def _stem(name):
    path = urlparse(name).path if is_url(name) else name
    return os.path.splitext(os.path.basename(path.rstrip("/")))[0] or "stream"


def track_one(video, output, output_format, options):
    """Track one video into `output` in `output_format` with a staf_deploy.pipeline.TrackOptions;
    a result record for the summary, never an exception."""
    started = time.perf_counter()
    record = {"input": video, "output": output, "status": "failed", "frames": 0,
              "seconds": 0.0, "fps": None, "error": None}
    try:
        record["frames"] = _track_to(video, output, output_format, options)
        record["status"] = "done"
    except Exception as error:  # noqa: BLE001 -- one video's failure must not stop the others
        record["error"] = _one_line(error)
    record["seconds"] = round(time.perf_counter() - started, 2)
    if record["frames"]:
        record["fps"] = round(record["frames"] / record["seconds"], 2)
    return record


def _one_line(error):
    from .step import ModelError
    from .video import VideoError
    from .atomic import OutputError

    text = str(error).strip().splitlines()[0] if str(error).strip() else ""
    if isinstance(error, (ModelError, VideoError, OutputError)):
        return text
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _track_to(video, output, output_format, options):
    from .atomic import AtomicOutput
    from .formats import FORMATS, make_writer
    from .pipeline import Tracker
    from .video import VideoError, open_video

    source = open_video(video)
    tracker = Tracker(options)
    card = tracker.card
    parent, name = os.path.split(os.path.abspath(output))
    _remove_stale_partials(parent, name)
    # Whole or not at all: every writer is so but one written as it goes (JSON Lines), which
    # writes to a temporary file here.
    whole = AtomicOutput(output) if FORMATS[output_format].streamed else None
    frames = 0
    try:
        with make_writer(output_format, output if whole is None else whole.temp_path,
                         source.info(), card.model_info, card.raw["skeleton"]) as writer:
            for result in tracker.track(source.frames(), source.fps):
                writer.write(result)
                frames += 1
            if frames == 0:
                raise VideoError(f"{video}: no frame could be read")
    except BaseException:
        if whole is not None:
            whole.discard()
        raise
    if whole is not None:
        whole.commit()
    return frames


def _remove_stale_partials(parent, name):
    """What a killed earlier run left of this output."""
    for leftover in glob.glob(os.path.join(parent, glob.escape(f".{name}.") + "*")):
        _remove(leftover)


def _remove(path):
    if os.path.isdir(path):
        shutil.rmtree(path, ignore_errors=True)
    elif os.path.lexists(path):
        os.remove(path)


def read_summary(path):
    """{input: record} from an earlier run's summary; empty when there is none (or it is unreadable)."""
    try:
        with open(path, encoding="utf-8") as file:
            return {record["input"]: record for record in json.load(file)["videos"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def write_summary(path, records):
    """The summary JSON, atomically (else OutputError): totals, then one record per input."""
    from .atomic import write_atomically

    totals = {status: sum(r["status"] == status for r in records)
              for status in ("done", "skipped", "failed")}
    totals["frames"] = sum(r["frames"] or 0 for r in records)
    write_atomically(path, json.dumps({"totals": totals, "videos": records}, indent=1) + "\n")
    return totals
