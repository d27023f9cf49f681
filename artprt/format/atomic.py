"""Atomic file replacement, shared by every writer in artprt."""

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .files import WriteError, check_writable


@contextmanager
def atomic_path(path):
    """A temporary path beside ``path`` that becomes ``path`` only when the block ends
    without error (for a writer that wants a name, such as ffmpeg): flushed to disk,
    then renamed over it, so a crash, a full disk or an error never leaves a
    half-written file where a good one was, nor a temporary file behind. ``path`` must
    not be an input of the running command nor anything but a regular file
    (``files.check_writable``); an OSError of the writing comes out as
    :class:`WriteError` naming ``path``."""
    path = Path(path)
    check_writable(path)
    with naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    try:
        with naming(path):
            os.chmod(tmp, _new_file_mode())
            yield Path(tmp)
            _sync(tmp)
        publish(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def atomic_file(path):
    """A binary handle that becomes ``path`` only when the block ends without error
    (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        yield handle


def write_atomic(path, data):
    """Write bytes to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_file(path) as handle:
        handle.write(data)


def publish(tmp, path):
    """Rename a finished temporary file over ``path``, checked again at the last moment
    (an input may have been read since the write began)."""
    check_writable(path)
    with naming(path):
        os.replace(tmp, path)


@contextmanager
def naming(path):
    """OSErrors of writing ``path`` as :class:`WriteError` (``FILE: cannot write file:
    No space left on device``), not an errno and a temporary name."""
    try:
        yield
    except WriteError:
        raise
    except OSError as exc:
        raise WriteError(path, f"cannot write file: {exc.strerror or exc}", exc.errno) from None


def _sync(tmp):
    fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_BINARY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _new_file_mode():
    """The mode an ordinary new file gets (mkstemp makes its files private)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask
