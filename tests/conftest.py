"""Shared fixtures: the third-party characters in ../shared/assets, read in place.

Tests that need them skip when the folder is absent, unless ARTPRT_REQUIRE_SHARED=1
(set by .ci/run), where a missing asset is a failure.
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED_ASSETS = ROOT.parent / "shared" / "assets"
sys.path.insert(0, str(Path(__file__).resolve().parent))


def shared_asset(name):
    path = SHARED_ASSETS / name
    if not path.is_file():
        if os.environ.get("ARTPRT_REQUIRE_SHARED") == "1":
            pytest.fail(f"{path} is required (ARTPRT_REQUIRE_SHARED=1) but missing")
        pytest.skip(f"{path} not found: the shared test characters are not checked out beside the repo")
    return path


@pytest.fixture(params=["Fox.glb", "RobotExpressive.glb", "BrainStem.glb"])
def shared_character_path(request):
    return shared_asset(request.param)
