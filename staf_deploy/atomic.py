"""Outputs that are written whole or not at all, and streams that are written a whole line at a time.

An atomic output (AtomicOutput) is written to a temporary file (or directory) beside the
target and renamed into place on commit, so a run that fails or is interrupted leaves nothing
behind, not even a half-written file, and never clobbers an earlier result with a partial one.
A file that is replaced keeps its mode; a symbolic link is followed, so its target is replaced
and the link kept. Special files (devices, FIFOs, sockets) are refused, never renamed over.
A streamed output (StreamedOutput) is written in place instead, each line in one write with
the stop signals held off, so that an interrupted run leaves only whole lines.
"""

import contextlib
import os
import shutil
import signal
import stat
import sys
import tempfile

# Each of these stops a run the same way (staf-track discards its outputs, says so in one line
# and exits 128 + signal); a streamed line is written with them held off.
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))

_UMASK = os.umask(0)
os.umask(_UMASK)

_SPECIAL_FILE_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


class OutputError(Exception):
    """An output cannot be written; the message is one line meant for the user."""


class OutputClosed(OutputError):
    """Whoever reads the output (the other end of a pipe) has gone away."""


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


class _Output:
    """What every output has: the name shown to the user, and its OSErrors as OutputError."""

    shown = None

    def error(self, os_error):
        """The OutputError to report an OSError met while writing this output."""
        return OutputError(f"cannot write {self.shown}: {os_error.strerror or os_error}")

    @contextlib.contextmanager
    def writing(self):
        """Turn an OSError while writing the output into OutputError."""
        try:
            yield
        except OSError as error:
            raise self.error(error) from None


class AtomicOutput(_Output):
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


def write_atomically(path, text):
    """Write `text` to the file `path`, whole or not at all; OutputError if it cannot be."""
    with AtomicOutput(path) as temp_path:
        with open(temp_path, "w", encoding="utf-8") as file:
            file.write(text)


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


class StreamedOutput(_Output):
    """A file, FIFO or device written in place, or standard output ("-"), a whole line at a time.

    Each line goes out in one write with the stop signals held off, so an interrupted run
    leaves only whole lines, and they are kept: there is nothing to commit or discard.
    """

    def __init__(self, path):
        self._to_stdout = os.fspath(path) == "-"
        self._owns_fd = not self._to_stdout  # until it is closed
        if self._to_stdout:
            self.shown = "standard output"
            try:
                sys.stdout.flush()  # whatever was printed before comes first
                self._fd = sys.stdout.fileno()
            except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
                raise OutputError("standard output is not a file here; give -o a path") from None
        else:
            check_writable(path, special_ok=True)
            self.shown = os.path.abspath(os.fspath(path))
            try:
                self._fd = os.open(self.shown, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            except OSError as error:
                raise self.error(error) from None

    def write_line(self, text):
        """Write `text` and a newline in one go; OutputClosed if the reader has gone away."""
        data = memoryview((text + "\n").encode())
        held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS) \
            if hasattr(signal, "pthread_sigmask") else None
        try:
            while data:
                data = data[os.write(self._fd, data):]
        except BrokenPipeError:
            raise OutputClosed("the output was closed by its reader") from None
        except OSError as error:
            raise self.error(error) from None
        finally:
            if held is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def close(self):
        """Flush to disk (where the file can be) and close; standard output stays open."""
        if self._owns_fd:
            self._owns_fd = False
            try:
                with contextlib.suppress(OSError):  # a FIFO or a device may not fsync
                    os.fsync(self._fd)
            finally:
                os.close(self._fd)

    def release(self):
        """Close without raising (after a failure)."""
        if self._owns_fd:
            self._owns_fd = False
            with contextlib.suppress(OSError):
                os.close(self._fd)

    def commit(self):
        pass

    def discard(self):
        pass
