"""What many test modules share, imported by name (``from helpers import artprt``): the
third-party characters in ../shared/assets, read in place, and the CLI as a user runs it.

Tests that need a shared character skip when the folder is absent, unless
ARTPRT_REQUIRE_SHARED=1 (set by .ci/run), where a missing asset is a failure.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from artprt.format import asset_bytes, read_asset

ROOT = Path(__file__).resolve().parent.parent
SHARED_ASSETS = ROOT.parent / "shared" / "assets"
# A subprocess's time limit is a hang guard, never a speed check: far above the slowest
# quiet run (the demo, about 40 s), so a loaded CI machine never trips it.
HANG_GUARD_S = 1200


def shared_asset(name):
    path = SHARED_ASSETS / name
    if not path.is_file():
        if os.environ.get("ARTPRT_REQUIRE_SHARED") == "1":
            pytest.fail(f"{path} is required (ARTPRT_REQUIRE_SHARED=1) but missing")
        pytest.skip(f"{path} not found: the shared test characters are not checked out beside the repo")
    return path


def artprt(*args, **kwargs):
    """``artprt ARGS`` in a subprocess: its CompletedProcess, output captured as text."""
    return subprocess.run([sys.executable, "-m", "artprt", *map(str, args)], capture_output=True, text=True,
                          timeout=HANG_GUARD_S, **kwargs)


def assert_one_line(result, *fragments, code=2):
    """The error contract: exit ``code`` and one line holding every fragment, on stderr
    (validate lists its problems on stdout, one a line)."""
    lines = (result.stdout if code == 1 else result.stderr).strip().splitlines()
    assert result.returncode == code and len(lines) == 1, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def rewritten(asset, path, change=None, drop_hash=False):
    """A copy of ``asset`` with ``change(tensors)`` applied and a valid checksum."""
    original = read_asset(asset)
    tensors = {name: np.array(a) for name, a in original.tensors.items()}
    if change:
        change(tensors)
    doc = dict(original.metadata)
    if drop_hash:
        doc["source"] = {"file": doc["source"]["file"]}
    path.write_bytes(asset_bytes(tensors, doc))
    return path
