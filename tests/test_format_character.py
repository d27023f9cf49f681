"""Real characters through the exporter-side builder: every field back as imported, and
clips a runtime can play without the glTF."""

import numpy as np
import pytest
from helpers import shared_asset
from prt_assets import model_arrays

from artprt.exporter import load_character
from artprt.exporter.asset_content import character_metadata, write_character_asset
from artprt.format import read_asset, validate_asset
from artprt.runtime.clips import clips_from_tensors
from artprt.samples.sample_character import SAMPLE_PATH

ROBOT = {"F": 126, "A": 15, "K": 500, "order": 4}  # the paper's (15, 500) reduction


def assert_character_round_trips(character, asset):
    mesh, skeleton = character.mesh, character.skeleton
    np.testing.assert_array_equal(asset["mesh/positions"], mesh.positions)
    np.testing.assert_array_equal(asset["mesh/normals"], mesh.normals)
    np.testing.assert_array_equal(asset["mesh/triangles"], mesh.triangles)
    np.testing.assert_array_equal(asset["skin/joints"], mesh.joints)
    weights = asset["skin/weights"].astype(np.float64) / 65535
    assert np.abs(weights - mesh.weights).max() < 1 / 65535
    assert np.all(asset["skin/weights"].sum(axis=1, dtype=np.int64) == 65535)
    np.testing.assert_array_equal(asset["skin/palette_nodes"], mesh.palette_nodes)
    np.testing.assert_allclose(asset["skin/inverse_binds"], mesh.inverse_binds, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(asset["skeleton/parents"], skeleton.parents)
    np.testing.assert_array_equal(asset["skeleton/joints"], skeleton.joints)
    np.testing.assert_array_equal(asset["skeleton/node_ids"], skeleton.node_ids)
    np.testing.assert_allclose(asset["skeleton/rest_rotation"], skeleton.rest.rotation, atol=1e-7)
    assert asset.metadata["skeleton"]["names"] == list(skeleton.names)
    assert asset.metadata["character_frame"]["root_node"] == skeleton.root_joint
    if character.texcoords is not None:
        np.testing.assert_array_equal(asset["mesh/texcoords"], character.texcoords)
    np.testing.assert_array_equal(asset["mesh/material_index"], character.material_index)
    for original, rebuilt in zip(character.clips.values(), clips_from_tensors(asset.tensors, asset.metadata, character.skeleton.rest), strict=True):
        assert rebuilt.name == original.name and rebuilt.duration == pytest.approx(original.duration)
        for t in np.linspace(0, original.duration, 7):
            a, b = original.sample(t), rebuilt.sample(t)
            np.testing.assert_allclose(b.translation, a.translation, atol=1e-5)
            np.testing.assert_allclose(np.abs(np.sum(b.rotation * a.rotation, axis=1)), 1, atol=1e-5)


def test_the_sample_character_round_trips(tmp_path):
    character = load_character(SAMPLE_PATH)
    path = tmp_path / "sample.prt"
    write_character_asset(character, path)
    asset = read_asset(path)
    assert_character_round_trips(character, asset)
    assert asset.metadata["source"]["file"] == "sample_character.glb"
    assert validate_asset(path) == []


def test_robot_expressive_with_a_realistic_model(tmp_path):
    character = load_character(shared_asset("RobotExpressive.glb"))
    v = character.mesh.vertex_count
    c = ROBOT["order"] ** 2
    model = model_arrays(np.random.default_rng(4), v, ROBOT["F"], ROBOT["A"], ROBOT["K"], c,
                         {"model/vertex_basis": "I8", "model/coefficients": "F16"})
    path = tmp_path / "robot.prt"
    doc = character_metadata(character, ROBOT["order"])
    write_character_asset(character, path, model, {"sh": doc["sh"],
                                                   "pose_features": {"kind": "matrix", "count": ROBOT["F"]}})
    asset = read_asset(path)
    assert v == 7214
    assert_character_round_trips(character, asset)
    assert asset["model/vertex_basis"].shape == (v, ROBOT["K"])
    assert asset["model/coefficients"].shape == (ROBOT["K"], c, ROBOT["A"] + 1)
    assert asset.group_bytes()["model"] < path.stat().st_size < 5 * 2**20
    assert validate_asset(path) == []


def test_a_cubic_clip_plays_the_same_from_the_asset(tmp_path):
    from rigs import two_bone_rig, write

    rig = two_bone_rig(times=(0.0, 0.5, 1.0), angles_deg=(0.0, 60.0, 90.0), interpolation="CUBICSPLINE",
                       tangents=(np.full((3, 4), 0.2), np.full((3, 4), -0.3)))
    character = load_character(write(tmp_path, rig))
    write_character_asset(character, tmp_path / "rig.prt")
    asset = read_asset(tmp_path / "rig.prt")
    (rebuilt,) = clips_from_tensors(asset.tensors, asset.metadata, character.skeleton.rest)
    for t in np.linspace(0, 1, 9):
        np.testing.assert_allclose(rebuilt.sample(t).rotation, character.clip("bend").sample(t).rotation, atol=1e-6)
