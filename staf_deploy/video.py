"""Reading frames from a video file or from images, and telling when the shot changes."""

import glob
import os
import re
import warnings
from urllib.parse import urlparse

import cv2
import numpy as np

# After this many undecodable frames in a row the stream is taken to be over.
MAX_CONSECUTIVE_BAD_FRAMES = 25
# The clock's rate of frames that come without one: a frame sequence's (folder, pattern, glob)
# unless told otherwise (staf-track --fps), and the tracker's for frames given without times.
ASSUMED_FPS = 25.0
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
PRINTF_FIELD = re.compile(r"%0?\d*d")  # the frame number's field in a pattern: %d, %05d


class VideoError(Exception):
    """The video cannot be read; the message is one line meant for the user."""


class CorruptFrameWarning(UserWarning):
    """Some frames could not be decoded and were skipped."""


class VideoSource:
    """A video file's properties, and its frames (each call to frames() reads the file afresh)."""

    stills = False  # its frames are one video's

    def __init__(self, path, width, height, fps, frame_count):
        self.path = path
        self.width = width
        self.height = height
        self.fps = fps  # frames per second as the container says; 0.0 when unknown
        self.frame_count = frame_count  # as the container says; 0 when unknown

    def info(self):
        """The properties as a plain dictionary, as the output writers take them."""
        return {"path": self.path, "width": self.width, "height": self.height,
                "fps": self.fps, "frame_count": self.frame_count}

    def frames(self, start=0, max_frames=None):
        """Yield (index, time_seconds, bgr_frame) for frames start, start+1, ...

        Frames that fail to decode or come out the wrong size are skipped with a
        CorruptFrameWarning; their indices are simply missing from what is yielded.
        """
        capture = _open_capture(self.path)
        expected_shape = (self.height, self.width, 3)
        index = 0
        yielded = 0
        bad = []  # indices of the current run of undecodable frames
        try:
            while max_frames is None or yielded < max_frames:
                if index < start:
                    # grab() decodes without converting, so the index stays exact where seeking may not.
                    ok, frame = capture.grab(), None
                else:
                    ok, frame = capture.read()
                    if ok and frame.shape != expected_shape:
                        warnings.warn(
                            f"{self.path}: frame {index} is {frame.shape[1]}x{frame.shape[0]}, "
                            f"not {self.width}x{self.height}; skipped", CorruptFrameWarning)
                        index += 1
                        continue
                if not ok:
                    if self.frame_count and index >= self.frame_count:
                        break  # the ordinary end
                    bad.append(index)
                    index += 1
                    if len(bad) >= MAX_CONSECUTIVE_BAD_FRAMES:
                        break
                    continue
                if bad:
                    self._warn_skipped(bad, start)
                    bad = []
                if index >= start:
                    time = index / self.fps if self.fps > 0 else capture.get(cv2.CAP_PROP_POS_MSEC) / 1000
                    yield index, time, frame
                    yielded += 1
                index += 1
            if bad and self.frame_count:
                # Unknown length: a run of failures is just how the stream ends, nothing to report.
                self._warn_stopped(bad, start)
        finally:
            capture.release()

    def _warn_skipped(self, bad, start):
        bad = [i for i in bad if i >= start]
        if bad:
            where = f"frame {bad[0]}" if len(bad) == 1 else f"frames {bad[0]}-{bad[-1]}"
            warnings.warn(f"{self.path}: {where} could not be decoded; skipped", CorruptFrameWarning)

    def _warn_stopped(self, bad, start):
        if bad[-1] + 1 >= self.frame_count:
            self._warn_skipped(bad, start)
        else:
            warnings.warn(
                f"{self.path}: stopped at frame {bad[0]}: {len(bad)} frames in a row could not be "
                f"decoded (the container says it has {self.frame_count})", CorruptFrameWarning)


def open_video(path, fps=None):
    """Open a video file (or URL) and check it decodes; `fps`, where given, is its clock in
    place of the container's."""
    path = os.fspath(path)
    if "://" not in path:  # a URL (http://host/clip.mp4) is not on disk
        if not os.path.exists(path):
            raise VideoError(f"{path}: no such file")
        if os.path.isdir(path):
            raise VideoError(f"{path}: is a directory, not a video")
    capture = _open_capture(path)
    try:
        frame_count = max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
        container_fps = capture.get(cv2.CAP_PROP_FPS)
        ok, frame = capture.read()
    finally:
        capture.release()
    if not ok:
        if frame_count == 0:
            raise VideoError(f"{path}: the video has no frames")
        raise VideoError(f"{path}: the first frame cannot be decoded")
    if fps is None:
        fps = float(container_fps) if container_fps > 0 else 0.0  # also turns NaN into 0
    # The decoded frame, not the container's header, says the size (rotation metadata is applied).
    height, width = frame.shape[:2]
    return VideoSource(path, width, height, fps, frame_count)


class ImageSource:
    """Image files: the frames of one video (a frame sequence, timed at `fps`, default
    ASSUMED_FPS) or, with stills, photos of their own (each tracked as a first frame:
    TrackOptions.stills).

    info() also lists every image's path ("frame_files"), for the writers that say which
    image a pose is in."""

    def __init__(self, path, names, fps=None, stills=False):
        self.path = path
        self.names = names  # paths of the images, in order
        self.stills = stills
        first = next((image for image in map(cv2.imread, names) if image is not None), None)
        if first is None:
            raise VideoError(
                f"{path}: not an image, or in a format that cannot be read" if len(names) == 1
                else f"{path}: none of its {len(names)} images can be read")
        self.height, self.width = first.shape[:2]  # the first readable image's
        self.fps = 0.0 if stills else fps or ASSUMED_FPS
        self.frame_count = len(names)

    def info(self):
        return {"path": self.path, "width": self.width, "height": self.height, "fps": self.fps,
                "frame_count": self.frame_count,
                "frame_files": list(self.names)}

    def frames(self, start=0, max_frames=None):
        """Yield (index, time, bgr_image). A still that cannot be read is skipped with a
        CorruptFrameWarning; a frame of a sequence that cannot be read, or is not the first's
        size, is a VideoError (a video with a frame missing would carry ids across the gap)."""
        stop = None if max_frames is None else start + max_frames
        for index, name in enumerate(self.names[start:stop], start):
            image = cv2.imread(name)
            if image is None and self.stills:
                warnings.warn(f"{name}: cannot be read as an image; skipped", CorruptFrameWarning)
                continue
            if image is None:
                raise VideoError(f"{name}: frame {index} of {self.path} cannot be read as an "
                                 "image")
            if not self.stills and image.shape[:2] != (self.height, self.width):
                raise VideoError(f"{name}: frame {index} of {self.path} is "
                                 f"{image.shape[1]}x{image.shape[0]}, not {self.width}x"
                                 f"{self.height} as the frames before it")
            yield index, index / self.fps if self.fps else 0.0, image


def is_image_file(path):
    return os.path.isfile(path) and path.lower().endswith(IMAGE_SUFFIXES)


def is_pattern(path):
    """Whether `path` is a printf pattern (frames/%05d.jpg: one number field) or a glob
    (frames/*.jpg) rather than the name of something on disk."""
    return not os.path.exists(path) and (
        _printf_field(os.path.basename(path)) is not None or glob.has_magic(path))


def _printf_field(name):
    """The one printf number field in a file name (%05d in frame%05d.jpg), or None."""
    fields = PRINTF_FIELD.findall(name)
    return fields[0] if len(fields) == 1 else None


def natural_order(name):
    """A sort key for names with numbers in them: frame2 before frame10 (and 007 before 7)."""
    return [(0, int(part), "") if part.isdigit() else (1, 0, part)
            for part in re.split(r"(\d+)", name)], name


def sequence_images(path):
    """The image files of the frame sequence `path` names, in natural order: a folder's
    images, a printf pattern's matches (frames/%05d.jpg) or a glob's (frames/*.jpg); None
    where `path` names no frame sequence (a file or URL, or a missing file)."""
    if os.path.isdir(path):
        names = [os.path.join(path, name) for name in os.listdir(path)]
    elif "://" in path or not is_pattern(path):
        return None
    elif (field := _printf_field(os.path.basename(path))) is not None:
        folder, pattern = os.path.split(path)
        before, after = pattern.split(field)
        numbered = re.compile(re.escape(before) + r"(\d+)" + re.escape(after))
        names = [os.path.join(folder, name) for name in _listed(folder or os.curdir)
                 if (match := numbered.fullmatch(name)) and field % int(match[1]) == match[1]]
    else:
        names = glob.glob(path)
    names = sorted(filter(is_image_file, names), key=natural_order)
    if not names:
        raise VideoError(f"{path}: a folder without images ({', '.join(IMAGE_SUFFIXES)})"
                         if os.path.isdir(path) else f"{path}: matches no image file")
    return names


def _listed(folder):
    try:
        return os.listdir(folder)
    except OSError:
        return []


def open_source(path, stills=False, fps=None):
    """What `path` names, opened. A frame sequence (a folder of images, a printf pattern or a
    glob: sequence_images) is one video's frames, timed at `fps`, or with `stills` photos of
    their own (ImageSource); an image file is a photo; anything else is a video file or URL
    (VideoSource, timed at `fps` where given)."""
    path = os.fspath(path)
    if is_image_file(path):
        return ImageSource(path, [path], stills=True)
    names = sequence_images(path)
    if names is None:
        return open_video(path, fps)
    return ImageSource(path, names, fps=fps, stills=stills)


def source_name(path):
    """The name of what `path` names: a video file's without its extension, a folder's, a
    pattern's or glob's folder's, a URL's last part."""
    path = (urlparse(path).path if "://" in path else os.path.abspath(path)).rstrip("/")
    if is_pattern(path):
        path = os.path.dirname(path)
    return os.path.basename(path) if os.path.isdir(path) else \
        os.path.splitext(os.path.basename(path))[0]


def _open_capture(path):
    capture = cv2.VideoCapture(path)
    if not capture.isOpened():
        capture.release()
        raise VideoError(f"{path}: not a video, or in a format that cannot be read")
    return capture


THUMBNAIL = 32  # cells per side of the thumbnail the shot detector compares
MAX_SHIFT = 2  # cells the picture may move between two frames of one shot


class ShotChangeDetector:
    """Says when a frame starts a new shot, so the tracker can drop its recurrent state.

    The idea of PySceneDetect's AdaptiveDetector, made causal and robust to light: each frame
    becomes a 32 x 32 thumbnail of log colour, and its change from the previous frame
    is the median over cells of the largest per-channel change, after the median change of each
    channel is taken out. Taking the median change out makes a gain step or an exposure ramp
    cost nothing (in log space it is the same shift everywhere); the median over cells ignores
    anything covering less than half the frame (a flare, a person close to the lens); trying
    shifts of up to MAX_SHIFT cells and keeping the smallest change absorbs shake and pans.
    A frame is a cut when its change is at least `min_change` and at least
    `adaptive_ratio` times the mean change of the `window` frames before it, so that a fast pan,
    whose every frame changes a lot, is not a run of cuts. The figures behind the defaults:
    bench/experiments/shot_detection.py.
    """

    def __init__(self, min_change=0.19, adaptive_ratio=2.0, window=8):
        self.min_change = min_change
        self.adaptive_ratio = adaptive_ratio
        self.window = window
        self.distance = 0.0  # the last frame's change from the one before, for diagnostics
        self.reset()

    def update(self, frame_bgr):
        """Feed the next frame; True when it starts a new shot."""
        thumbnail = _log_colour_thumbnail(frame_bgr)
        previous, self._previous = self._previous, thumbnail
        if previous is None:
            self.distance = 0.0
            return False
        self.distance = change_between(previous, thumbnail)
        recent = self._recent
        baseline = sum(recent) / len(recent) if recent else 0.0
        is_cut = self.distance >= self.min_change and \
            self.distance >= self.adaptive_ratio * baseline
        if is_cut:
            self._recent = []  # the new shot's changes start a new average
        else:
            self._recent = (recent + [self.distance])[-self.window:]
        return is_cut

    def reset(self):
        self._previous = None
        self._recent = []
        self.distance = 0.0


def _log_colour_thumbnail(frame_bgr):
    # A cheap box filter: point-sampled 128 x 128, then averaged down to 32 x 32. No further
    # blur: it would spread a flare over more than half the cells.
    small = cv2.resize(frame_bgr, (128, 128), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    return np.log(cv2.resize(small, (THUMBNAIL, THUMBNAIL), interpolation=cv2.INTER_AREA) + 8.0)


def change_between(before, after):
    """The light-invariant content change between two log-colour thumbnails: the smallest over
    shifts of up to MAX_SHIFT cells (camera shake and pans move the picture, cuts replace it)."""
    size, m = THUMBNAIL, MAX_SHIFT
    centre = after[m:size - m, m:size - m]
    # Every shifted view of `before` at once: (shifts, cells, 3).
    windows = np.lib.stride_tricks.sliding_window_view(before, centre.shape, axis=(0, 1, 2))
    shifted = windows.reshape(-1, *centre.shape)
    difference = (centre[None] - shifted).reshape(len(shifted), -1, 3)
    difference -= np.median(difference, axis=1, keepdims=True)
    return float(np.median(np.abs(difference).max(axis=2), axis=1).min())
