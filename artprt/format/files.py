"""Input files read boundedly, and outputs kept off them: the rules every reader and
writer of artprt shares.

A reader opens only regular files (a FIFO would block forever, ``/dev/zero`` never
ends, a folder is no file), opened without blocking and then checked, so nothing can
swap the file in between; it reads no more than it asks for, and asks for no more than
the file holds. While a command runs inside :func:`inputs_guarded`, every file opened
so is remembered, and :func:`check_writable` refuses to replace one of them, by
whatever name (a texture a ``.gltf`` names, a buffer, a light, the asset), or a device
node, FIFO or folder.
"""

import errno
import os
import stat
from contextlib import contextmanager
from pathlib import Path

NOT_REGULAR = "not a regular file"
_guarded = None  # (device, inode) -> the path read, while inputs_guarded() runs


class WriteError(OSError):
    """An output that cannot be (or must not be) written; ``str`` is ``FILE: problem``."""

    def __init__(self, file, problem, code=None):
        super().__init__(code, problem)
        self.file, self.problem = str(file), problem

    def __str__(self):
        return f"{self.file}: {self.problem}"


class TooLarge(OSError):
    """A regular file larger than its kind may be."""

    def __init__(self, size, limit):
        super().__init__(errno.EFBIG, f"holds {size:,} bytes, more than the {limit:,} such a file may hold")


def open_regular(path, guarded=True):
    """A read-only file descriptor of a regular file, or an OSError (EINVAL for a FIFO, a
    device, a folder: reading one can block forever or never end). Opened without
    blocking, then checked, so nothing can swap the file in between; remembered as an
    input while :func:`inputs_guarded` runs, unless ``guarded`` is False (a cache entry,
    which its reader rewrites when it is bad)."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise OSError(errno.EINVAL, NOT_REGULAR)
    if guarded and _guarded is not None:
        _guarded.setdefault((info.st_dev, info.st_ino), str(path))
    return fd


def read_regular(path, limit=None, whole=False, guarded=True):
    """Up to ``limit`` bytes (all by default) of a regular file. No more than the file
    holds is asked for, since a read allocates what it is asked for; with ``whole``, a
    file longer than ``limit`` is refused (:class:`TooLarge`) instead of cut.
    ``guarded`` as for :func:`open_regular`."""
    fd = open_regular(path, guarded)
    with os.fdopen(fd, "rb") as stream:
        size = os.fstat(fd).st_size
        if whole and limit is not None and size > limit:
            raise TooLarge(size, limit)
        return stream.read(size if limit is None else min(limit, size))


def describe(exc):
    """The problem of an OSError from these readers, for a ``FILE: problem`` line."""
    if exc.strerror == NOT_REGULAR:
        return f"is {NOT_REGULAR}"
    if isinstance(exc, TooLarge):
        return exc.strerror
    return f"cannot read file: {exc.strerror or exc}"


@contextmanager
def inputs_guarded():
    """Within the block, no write replaces a file that was read (see the module)."""
    global _guarded
    outer, _guarded = _guarded, {} if _guarded is None else _guarded
    try:
        yield
    finally:
        _guarded = outer


def check_writable(path):
    """Refuse to replace ``path`` when it is something other than a regular file, or an
    input of the running command (whatever path named it when it was read)."""
    try:
        info = os.stat(path)
    except OSError:
        return  # absent (or unreachable: the write itself will say so)
    if not stat.S_ISREG(info.st_mode):
        raise WriteError(path, f"is {NOT_REGULAR} (a device, FIFO or folder): write to a file", errno.EINVAL)
    read_as = (_guarded or {}).get((info.st_dev, info.st_ino))
    if read_as is not None:
        same = "" if Path(read_as) == Path(path) else f" (read as {read_as})"
        raise WriteError(path, f"is an input of this command{same}; write to another file", errno.EEXIST)


__all__ = ["NOT_REGULAR", "TooLarge", "WriteError", "check_writable", "describe", "inputs_guarded",
           "open_regular", "read_regular"]
