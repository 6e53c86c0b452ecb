"""Live input: a camera, or an rtsp/rtmp/http(s)/udp/tcp stream, read so that tracking never falls behind.

A reader thread decodes the stream at its own pace and keeps only the newest frame; the tracker
takes that one whenever it is ready for the next, and every frame that was overwritten before it
was taken counts as dropped. Frame indices count every decoded frame, so dropped frames are gaps
in them. When the stream stalls or drops, the reader reopens it with back-off; after
`retry_for` seconds without a frame it gives up, and the run ends with the reason.

    source = open_live("rtsp://camera/stream")
    for index, time, frame in source.frames(duration=60):
        ...                       # time: seconds since capture started; wall: source.wall_start + time
    source.report()               # "250 frames read, 180 dropped (72 %), 0 reconnects"
"""

import os
import threading
import time

import cv2

from .video import VideoError

STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp", "srt")
# Seconds an open or a read may block before OpenCV's FFmpeg backend gives up on it.
IO_TIMEOUT = 5.0
FIRST_RETRY_DELAY = 0.25
MAX_RETRY_DELAY = 4.0


def is_live(source):
    """A camera index ("0") or a stream URL, as opposed to a file."""
    source = str(source)
    return source.isdigit() or source.partition("://")[0].lower() in STREAM_SCHEMES


def _open_capture(source):
    if source.isdigit():
        capture = cv2.VideoCapture(int(source))
    else:
        timeout_ms = int(IO_TIMEOUT * 1000)
        capture = cv2.VideoCapture(source, cv2.CAP_FFMPEG, [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms])
    if capture.isOpened():
        ok, frame = capture.read()
        if ok:
            return capture, frame
    capture.release()
    return None, None


def _open_with_retries(source, retry_for, stop):
    """(capture, first frame, attempts), or (None, None, attempts) after retry_for seconds or
    once the threading.Event `stop` is set."""
    deadline = time.monotonic() + retry_for
    delay, attempts = FIRST_RETRY_DELAY, 0
    while True:
        attempts += 1
        capture, frame = _open_capture(source)
        if capture is not None or time.monotonic() + delay > deadline or stop.wait(delay):
            return capture, frame, attempts
        delay = min(2 * delay, MAX_RETRY_DELAY)


class LiveSource:
    """An open live source: its first frame's size, its nominal fps, and frames() to read it."""

    def __init__(self, source, capture, first_frame, retry_for):
        self.path = source
        self.height, self.width = first_frame.shape[:2]
        fps = capture.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if 0 < fps < 1000 else 0.0  # streams often say nothing, or nonsense
        self.frame_count = 0
        self.retry_for = retry_for
        self.read = 0  # frames decoded
        self.taken = 0  # frames handed to the tracker
        self.wrong_size = 0  # decoded at another size than the first frame (after a reconnect)
        self.reconnects = 0
        self.lost = None  # why the stream ended, once it has: one line
        self.wall_start = None  # time.time() when capture started; a frame's wall time is this + time
        self._capture, self._pending_first = capture, first_frame
        self._newest = None  # (index, time, frame) not yet taken
        self._changed = threading.Condition()
        self._stop = threading.Event()

    def info(self):
        return {"path": self.path, "width": self.width, "height": self.height, "fps": self.fps,
                "frame_count": 0, "live": True}

    @property
    def dropped(self):
        """Frames decoded that the tracker never took (overwritten by a newer one, or left over)."""
        return self.read - self.wrong_size - self.taken

    def report(self):
        share = f" ({100 * self.dropped / self.read:.0f} %)" if self.read else ""
        return (f"{self.read} frames read, {self.dropped} dropped{share}, "
                f"{self.reconnects} reconnect{'s' * (self.reconnects != 1)}")

    def frames(self, max_frames=None, duration=None):
        """Yield (index, seconds since capture started, bgr_frame), always the newest frame.

        Ends after max_frames frames, after duration seconds, or when the stream is lost (then
        `lost` says why). Only one pass: a live source cannot be read twice.
        """
        if self._capture is None:
            raise RuntimeError("a live source can be read only once")
        started = time.monotonic()
        self.wall_start = time.time()
        reader = threading.Thread(target=self._read, args=(started,), daemon=True,
                                  name=f"staf-live-reader {self.path}")
        reader.start()
        try:
            while max_frames is None or self.taken < max_frames:
                timeout = None if duration is None else started + duration - time.monotonic()
                if timeout is not None and timeout <= 0:
                    break
                with self._changed:
                    if not self._changed.wait_for(lambda: self._newest or self.lost, timeout):
                        break  # the duration is up
                    if self._newest is None:
                        break  # lost, and nothing left to take
                    newest, self._newest = self._newest, None
                self.taken += 1
                yield newest
        finally:
            self._stop.set()
            # A read blocks for at most IO_TIMEOUT; the daemon thread is not waited for longer.
            reader.join(timeout=1.0)

    def _read(self, started):
        capture, frame = self._capture, self._pending_first
        self._capture = self._pending_first = None
        expected = frame.shape
        last_frame_at = time.monotonic()
        try:
            while not self._stop.is_set():
                if frame is None:
                    ok, frame = capture.read()
                    if not ok:
                        frame = None
                        capture.release()
                        capture = self._reconnect(last_frame_at)
                        if capture is None:
                            return
                        continue
                now = time.monotonic()
                last_frame_at = now
                with self._changed:
                    index = self.read
                    self.read += 1
                    if frame.shape != expected:
                        self.wrong_size += 1
                    else:
                        self._newest = (index, now - started, frame)
                        self._changed.notify()
                frame = None
        finally:
            if capture is not None:
                capture.release()

    def _reconnect(self, last_frame_at):
        remaining = self.retry_for - (time.monotonic() - last_frame_at)
        capture, first, attempts = _open_with_retries(self.path, max(remaining, 0.0), self._stop)
        if capture is not None:
            self.reconnects += 1
            return _Primed(capture, first)
        with self._changed:
            if not self._stop.is_set():
                self.lost = (f"stream lost: no frame for {time.monotonic() - last_frame_at:.0f} s "
                             f"({attempts} reconnect attempt{'s' * (attempts != 1)} failed)")
            self._changed.notify()
        return None


class _Primed:
    """A reopened capture whose first frame (read to check it works) comes out of read() first."""

    def __init__(self, capture, first_frame):
        self._capture, self._first = capture, first_frame

    def read(self):
        if self._first is not None:
            frame, self._first = self._first, None
            return True, frame
        return self._capture.read()

    def release(self):
        self._capture.release()


def open_live(source, retry_for=10.0):
    """Open a camera index or stream URL, retrying for up to retry_for seconds; VideoError if not."""
    source = str(source)
    _quiet_ffmpeg()
    capture, first_frame, attempts = _open_with_retries(source, retry_for, threading.Event())
    if capture is None:
        what = f"camera {source}" if source.isdigit() else source
        raise VideoError(f"{what}: cannot open, or no frame came ({attempts} attempt"
                         f"{'s' * (attempts != 1)} in {retry_for:g} s)")
    return LiveSource(source, capture, first_frame, retry_for)


def _quiet_ffmpeg():
    """Silence FFmpeg's and OpenCV's per-attempt messages (unless asked for through their variables).

    Every refused or timed-out reconnect would print two lines; the one-line reports say it all.
    """
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
    if "OPENCV_LOG_LEVEL" not in os.environ:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
