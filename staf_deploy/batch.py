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
from dataclasses import replace

from .video import IMAGE_SUFFIXES, is_image_file, source_name

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv",
                    ".flv", ".ts", ".mts")
LIST_EXTENSIONS = (".txt", ".list")
OUTPUT_EXTENSIONS = {"json": ".json", "posetrack18": ".json", "jsonl": ".jsonl", "openpose": ""}


class BatchInputError(Exception):
    """An input argument names nothing to track; one line meant for the user."""


def is_url(name):
    return "://" in name


def collect_inputs(arguments):
    """The videos named by folders (their video files and folders of frames, recursively),
    globs, list files (.txt/.list: a path or URL per line, # comments) and plain paths or
    URLs, each once, in order. What staf-track reads as one video is one: a folder holding
    images, a glob matching images, a printf pattern (frames/%05d.jpg).
    """
    found = []
    for argument in arguments:
        argument = os.fspath(argument)
        if is_url(argument):
            found.append(argument)
        elif os.path.isdir(argument):
            videos = _videos_in(argument)
            if not videos:
                raise BatchInputError(f"{argument}: no video files or folders of frames in "
                                      "this folder")
            found += videos
        elif argument.lower().endswith(LIST_EXTENSIONS) and os.path.isfile(argument):
            found += _read_list(argument)
        elif glob.has_magic(argument):
            matches = sorted(glob.glob(argument, recursive=True))
            if not matches:
                raise BatchInputError(f"{argument}: matches no file")
            if any(map(is_image_file, matches)):
                found.append(argument)  # one frame sequence
            else:
                found += [video for match in matches for video in
                          (_videos_in(match) if os.path.isdir(match) else [match])]
        else:
            found.append(argument)  # a missing file is reported as that video's failure
    unique = {}
    for name in found:
        unique.setdefault(name if is_url(name) else os.path.abspath(name), None)
    return list(unique)


def _videos_in(folder):
    """The video files below `folder` and the folders of frames (any folder holding images,
    `folder` itself included), in name order. An empty folder (hidden files aside) beside a
    folder of frames is a sequence of a split whose frames are missing: it is listed too, and
    fails in one line when tracked."""
    found, frame_folders, bare_folders = [], [], []
    for parent, subfolders, names in os.walk(folder):
        videos = [os.path.join(parent, name) for name in names
                  if name.lower().endswith(VIDEO_EXTENSIONS)]
        if any(name.lower().endswith(IMAGE_SUFFIXES) for name in names):
            frame_folders.append(parent)
        elif not subfolders and all(name.startswith(".") for name in names):
            bare_folders.append(parent)
        found += videos
    splits = {os.path.dirname(frames) for frames in frame_folders}
    found += frame_folders + [bare for bare in bare_folders if os.path.dirname(bare) in splits]
    return sorted(found)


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
    return source_name(name) or "stream"


def track_one(video, output, output_format, options, fps=None):
    """Track one video (or frame sequence, or image) into `output` in `output_format` with a
    staf_deploy.pipeline.TrackOptions, a frame sequence timed at `fps` (staf-track's --fps);
    a result record for the summary, never an exception.

    "seconds" is the whole task; "fps" the frames over the frame loop's seconds, with
    "load_seconds" (opening the input, loading the model) and "compile_seconds" (Numba
    compiling the decoder's kernels, on a worker's first video without a cache) left out."""
    started = time.perf_counter()
    record = {"input": video, "output": output, "status": "failed", "frames": 0,
              "seconds": 0.0, "fps": None, "load_seconds": None, "compile_seconds": None,
              "error": None}
    times = {}
    try:
        record["frames"] = _track_to(video, output, output_format, options, fps, times)
        record["status"] = "done"
    except Exception as error:  # noqa: BLE001 -- one video's failure must not stop the others
        record["error"] = _one_line(error)
    record["seconds"] = round(time.perf_counter() - started, 2)
    for name in ("load_seconds", "compile_seconds"):
        if name in times:
            record[name] = round(times[name], 2)
    if record["frames"] and times.get("loop_seconds"):
        record["fps"] = round(record["frames"] / times["loop_seconds"], 2)
    return record


def _one_line(error):
    from .step import ModelError
    from .video import VideoError
    from .atomic import OutputError

    text = str(error).strip().splitlines()[0] if str(error).strip() else ""
    if isinstance(error, (ModelError, VideoError, OutputError)):
        return text
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _track_to(video, output, output_format, options, fps, times):
    """The frames tracked; `times` gets load_seconds, compile_seconds and loop_seconds (the
    frame loop's, compiling left out) as they are known."""
    from .atomic import AtomicOutput
    from .formats import FORMATS, make_writer
    from .kernels import compile_seconds
    from .pipeline import Tracker
    from .video import VideoError, open_source

    started = time.perf_counter()
    source = open_source(video, fps=fps)
    tracker = Tracker(replace(options, stills=source.stills))
    times["load_seconds"] = time.perf_counter() - started
    card = tracker.card
    parent, name = os.path.split(os.path.abspath(output))
    _remove_stale_partials(parent, name)
    # Whole or not at all: every writer is so but one written as it goes (JSON Lines), which
    # writes to a temporary file here.
    whole = AtomicOutput(output) if FORMATS[output_format].streamed else None
    frames = 0
    loop_started = time.perf_counter()
    try:
        with compile_seconds() as compiling, \
                make_writer(output_format, output if whole is None else whole.temp_path,
                            source.info(), card.model_info, card.raw["skeleton"]) as writer:
            for result in tracker.track(source.frames(), source.fps):
                writer.write(result)
                frames += 1
            if frames == 0:
                raise VideoError(f"{video}: no frame could be read")
            times["compile_seconds"] = compiling()
            times["loop_seconds"] = time.perf_counter() - loop_started - compiling()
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
    """The summary JSON, atomically (else OutputError): totals, what the fps figures leave out,
    then one record per input."""
    from .atomic import write_atomically
    from .kernels import FPS_LEAVES_OUT

    totals = {status: sum(r["status"] == status for r in records)
              for status in ("done", "skipped", "failed")}
    totals["frames"] = sum(r["frames"] or 0 for r in records)
    write_atomically(path, json.dumps({
        "totals": totals,
        "fps": f"frames over the seconds of each video's frame loop, {FPS_LEAVES_OUT} "
               "(load_seconds: opening the input and loading the model; compile_seconds)",
        "videos": records}, indent=1) + "\n")
    return totals
