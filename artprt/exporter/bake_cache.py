"""Finished frames of a bake on disk, so reruns and interrupted bakes never trace twice.

A frame is keyed by a hash of everything its transfer depends on: the baker version,
the settings, the triangles and the posed positions and normals (character frame).
Each frame is one file written to a temporary name and renamed, so a frame is either
complete or absent, whatever stops the bake.

An entry is trusted no more than any other input: it is read only if it is a regular
file of exactly the size its frame needs (``format.files``), and used only if its
SHA-256 of the key, the shape and the values matches and every value is finite. An
entry that fails is recomputed, with a warning naming it; so an entry overwritten,
truncated, copied from another key, or a FIFO where one belongs, changes nothing in
what the bake gives. (The checksum catches damage and mix-ups; someone who can write
the folder can write a matching one, as they could edit the glTF.)
"""

import hashlib
import json
import os
import warnings
from pathlib import Path

import numpy as np

from ..format.atomic import atomic_file
from ..format.files import describe, read_regular

BAKER_VERSION = 1
MAGIC = b"artprt-bake-entry-1\n"  # then the 32-byte digest, then the float32 values
DIGEST_BYTES = 32
SUFFIX = ".bake"


class CacheWarning(UserWarning):
    """A cache entry that could not be used and is recomputed."""


def default_cache_folder():
    """``$ARTPRT_CACHE`` or the user's cache folder (``$XDG_CACHE_HOME``, ``~/.cache``)."""
    if os.environ.get("ARTPRT_CACHE"):
        return Path(os.environ["ARTPRT_CACHE"]) / "bake"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "artprt" / "bake"


def settings_digest(settings, triangles):
    """The part of every frame key that is the same for the whole bake."""
    h = hashlib.sha256()
    h.update(json.dumps({"baker": BAKER_VERSION, **settings.as_dict()}, sort_keys=True).encode())
    h.update(np.ascontiguousarray(triangles, dtype=np.int32).tobytes())
    return h.digest()


def sample_key(bake_digest, positions, normals):
    """The hex key of one posed frame."""
    h = hashlib.sha256(bake_digest)
    h.update(np.ascontiguousarray(positions, dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(normals, dtype=np.float32).tobytes())
    return h.hexdigest()


def entry_digest(key, values):
    """What an entry's checksum covers: its key, its shape and its float32 values."""
    h = hashlib.sha256(MAGIC)
    h.update(key.encode("ascii"))
    h.update(json.dumps(list(values.shape)).encode())
    h.update(values.tobytes())
    return h.digest()


class BakeCache:
    """A folder of finished frames: ``has(key)``, ``load(key, shape)`` and ``store(key, transfer)``."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def _path(self, key):
        return self.folder / f"{key}{SUFFIX}"

    def has(self, key):
        """Whether a frame of this key is stored (``load`` still checks what it holds)."""
        return self._path(key).is_file()

    def load(self, key, shape):
        """The stored transfer ``shape`` float32, or None when absent; an entry that is not
        what was stored is None too, with a :class:`CacheWarning` (it is recomputed)."""
        path = self._path(key)
        size = len(MAGIC) + DIGEST_BYTES + 4 * int(np.prod(shape))
        try:
            data = read_regular(path, size, whole=True, guarded=False)
        except FileNotFoundError:
            return None
        except OSError as exc:
            return _refused(path, describe(exc))
        if len(data) != size or not data.startswith(MAGIC):
            return _refused(path, f"holds {len(data)} bytes, not a {size}-byte entry of shape {tuple(shape)}")
        start = len(MAGIC) + DIGEST_BYTES
        values = np.frombuffer(data, dtype="<f4", offset=start).reshape(shape).astype(np.float32)
        if data[len(MAGIC):start] != entry_digest(key, values):
            return _refused(path, "checksum mismatch: not the entry stored under this key")
        if not np.isfinite(values).all():
            return _refused(path, "holds NaN or infinite values")
        return values

    def store(self, key, transfer):
        """Write an entry, in place of whatever was there (a FIFO included: the folder is the cache's)."""
        values = np.ascontiguousarray(transfer, dtype="<f4")
        path = self._path(key)
        if path.is_dir():  # not ours to delete: the frame goes unstored
            warnings.warn(f"{path}: is a folder; the frame is not stored", CacheWarning, stacklevel=2)
            return
        if path.exists() and not path.is_file():
            path.unlink()
        with atomic_file(path) as handle:
            handle.write(MAGIC + entry_digest(key, values) + values.tobytes())


def _refused(path, problem):
    warnings.warn(f"{path}: {problem}; recomputed", CacheWarning, stacklevel=3)
    return None
