"""Shared fixtures: the third-party characters and the sample character's quick exports.
Helpers that test modules import by name are in ``helpers.py`` (tests/ is on pytest's
``pythonpath``)."""

import pytest
from helpers import shared_asset


@pytest.fixture(params=["Fox.glb", "RobotExpressive.glb", "BrainStem.glb"])
def shared_character_path(request):
    return shared_asset(request.param)


@pytest.fixture(scope="session")
def sample_asset(tmp_path_factory):
    """The sample character exported quickly (32 rays, PCA (8, 32), no augmentation) with its bake cache:
    ``(asset path, cache folder)``."""
    from artprt.exporter.bake_cache import BakeCache
    from artprt.exporter.export import ExportOptions, export
    from artprt.exporter.frames import parse_clip_list
    from artprt.samples.sample_character import SAMPLE_PATH

    folder = tmp_path_factory.mktemp("sample_asset")
    options = ExportOptions(train=parse_clip_list("walk,wave,crouch@0%:50%"), rays=32, pca=(8, 32), augment=0)
    export(SAMPLE_PATH, folder / "sample.prt", options, jobs=2, cache=BakeCache(folder / "cache"), progress=False)
    return folder / "sample.prt", folder / "cache"


@pytest.fixture(scope="session")
def sample_blocks_asset(sample_asset):
    """The sample character exported with the default model search (vertex blocks in
    joint frames), from the same cached bakes; without augmentation, which only doubles
    the bake here."""
    from artprt.exporter.bake_cache import BakeCache
    from artprt.exporter.export import ExportOptions, export
    from artprt.exporter.frames import parse_clip_list
    from artprt.samples.sample_character import SAMPLE_PATH

    path = sample_asset[0].with_name("sample_blocks.prt")
    options = ExportOptions(train=parse_clip_list("walk,wave,crouch@0%:50%"), rays=32, budget_mb=0.4, augment=0)
    export(SAMPLE_PATH, path, options, jobs=2, cache=BakeCache(sample_asset[1]), progress=False)
    return path


@pytest.fixture(scope="session")
def sample_plain_asset(sample_asset):
    """The sample asset's export without the capsule prior (``--prior none``: the model
    alone), from the same cached bakes."""
    from artprt.exporter.bake_cache import BakeCache
    from artprt.exporter.export import ExportOptions, export
    from artprt.exporter.frames import parse_clip_list
    from artprt.samples.sample_character import SAMPLE_PATH

    path = sample_asset[0].with_name("sample_plain.prt")
    options = ExportOptions(train=parse_clip_list("walk,wave,crouch@0%:50%"), rays=32, pca=(8, 32), augment=0,
                            prior="none")
    export(SAMPLE_PATH, path, options, jobs=2, cache=BakeCache(sample_asset[1]), progress=False)
    return path


@pytest.fixture(scope="module")
def plain_character(sample_plain_asset):
    """The sample asset without a capsule prior, loaded by the runtime."""
    from artprt.runtime import Character

    return Character.load(sample_plain_asset)


@pytest.fixture(scope="module")
def character(sample_asset):
    """The sample asset (global basis) loaded by the runtime."""
    from artprt.runtime import Character

    return Character.load(sample_asset[0])


@pytest.fixture(scope="module")
def blocks_character(sample_blocks_asset):
    """The sample asset with joint blocks, loaded by the runtime."""
    from artprt.runtime import Character

    return Character.load(sample_blocks_asset)
