"""Atomic file replacement, shared by every writer in artprt."""

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_file(path):
    """A binary handle that becomes ``path`` only when the block ends without error:
    the bytes go to a temporary file beside it, are flushed and fsynced, then renamed
    over it, so a crash or an error never leaves a half-written file where a good one
    was, nor a temporary file behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, _new_file_mode())
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_atomic(path, data):
    """Write bytes to ``path`` atomically (see :func:`atomic_file`)."""
    with atomic_file(path) as handle:
        handle.write(data)


def _new_file_mode():
    """The mode an ordinary new file gets (mkstemp makes its files private)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask
