"""Finished frames of a bake on disk, so reruns and interrupted bakes never trace twice.

A frame is keyed by a hash of everything its transfer depends on: the baker version,
the settings, the triangles and the posed positions and normals (character frame).
Each frame is one ``.npy`` written to a temporary name and renamed, so a frame is
either complete or absent, whatever stops the bake.
"""

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..format.atomic import atomic_file

BAKER_VERSION = 1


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


def frame_key(bake_digest, positions, normals):
    """The hex key of one posed frame."""
    h = hashlib.sha256(bake_digest)
    h.update(np.ascontiguousarray(positions, dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(normals, dtype=np.float32).tobytes())
    return h.hexdigest()


class BakeCache:
    """A folder of finished frames: ``has(key)``, ``load(key, shape)`` and ``store(key, transfer)``."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def _path(self, key):
        return self.folder / f"{key}.npy"

    def has(self, key):
        """Whether a frame of this key is stored (``load`` still checks what it holds)."""
        return self._path(key).is_file()

    def load(self, key, shape):
        """The stored transfer, or None when absent or not what was stored (recomputed)."""
        try:
            transfer = np.load(self._path(key), allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None
        if transfer.shape != tuple(shape) or transfer.dtype != np.float32:
            return None
        return transfer

    def store(self, key, transfer):
        with atomic_file(self._path(key)) as handle:
            np.save(handle, np.ascontiguousarray(transfer, dtype=np.float32), allow_pickle=False)
