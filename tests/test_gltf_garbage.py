"""Garbage that parses: values the spec forbids (normalized indices), JSON numbers past
float32, and rigs whose poses would skin past what float32 holds. Each is refused in
one line naming the file and the JSON path, before anything is posed or baked."""

import json

import numpy as np
import pygltflib
import pytest

from artprt.exporter import GltfError, load_character
from artprt.exporter.gltf_import import REACH
from artprt.samples.gltf_builder import GltfBuilder
from rigs import two_bone_rig, write
from helpers import artprt
from gltf_files import save, triangle_gltf


def refused(path, pattern):
    with pytest.raises(GltfError) as caught:
        load_character(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert pattern in message, message
    return message


def rig_json(tmp_path, change, builder=None):
    """The two-bone rig as a .gltf beside its .bin, its JSON changed by ``change``."""
    b = builder or two_bone_rig()
    b.gltf.buffers = [pygltflib.Buffer(byteLength=len(b.blob), uri="rig.bin")]
    (tmp_path / "rig.bin").write_bytes(bytes(b.blob))
    gltf = json.loads(b.gltf.to_json())
    change(gltf)
    return save(tmp_path, gltf, "rig.gltf")


def test_the_unchanged_rig_loads(tmp_path):
    assert load_character(rig_json(tmp_path, lambda g: None)).mesh.vertex_count == 4


# -- integers the spec forbids to normalize ----------------------------------------------


def _normalized(role):
    def change(gltf):
        primitive = gltf["meshes"][0]["primitives"][0]
        index = primitive["indices"] if role == "indices" else primitive["attributes"][role]
        gltf["accessors"][index]["normalized"] = True
    return change


@pytest.mark.parametrize("role", ["indices", "JOINTS_0"])
def test_normalized_indices_and_joints_are_refused(tmp_path, role):
    refused(rig_json(tmp_path, _normalized(role)), "normalized: must not be true for meshes[0].primitives[0].")


def test_a_second_joint_set_marked_normalized_is_refused(tmp_path):
    def change(gltf):
        attributes = gltf["meshes"][0]["primitives"][0]["attributes"]
        gltf["accessors"].append(dict(gltf["accessors"][attributes["JOINTS_0"]], normalized=True))
        attributes["JOINTS_1"] = len(gltf["accessors"]) - 1
        attributes["WEIGHTS_1"] = attributes["WEIGHTS_0"]
    refused(rig_json(tmp_path, change), "must not be true for meshes[0].primitives[0].attributes.JOINTS_1")


# -- JSON numbers past float32 -------------------------------------------------------------


@pytest.mark.parametrize("where, key, value, path", [
    ("node", "scale", [1.0, 5e38, 1.0], "nodes[0].scale"),
    ("node", "matrix", [1e39] + [0.0] * 4 + [1.0] + [0.0] * 4 + [1.0] + [0.0] * 4 + [1.0], "nodes[0].matrix"),
    ("node", "weights", [4e38], "nodes[0].weights"),
    ("material", "baseColorFactor", [1.0, 1e300, 1.0, 1.0], "materials[0].pbrMetallicRoughness.baseColorFactor"),
])
def test_json_numbers_past_float32_are_refused(tmp_path, where, key, value, path):
    gltf = triangle_gltf()
    if where == "node":
        gltf["nodes"][0][key] = value
    else:
        gltf["materials"] = [{"pbrMetallicRoughness": {key: value}}]
        gltf["meshes"][0]["primitives"][0]["material"] = 0
    refused(save(tmp_path, gltf), f"{path}: holds ")


def test_default_morph_weights_that_sum_past_float32_are_refused(tmp_path):
    gltf = triangle_gltf(np.concatenate([np.eye(3, dtype=np.float32), np.full((3, 3), 2e38, np.float32)]).tobytes())
    gltf["bufferViews"] = [{"buffer": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 36}]
    gltf["accessors"].append({"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"})
    gltf["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": 1}, {"POSITION": 1}]
    gltf["meshes"][0]["weights"] = [1.0, 1.0]
    refused(save(tmp_path, gltf), "meshes[0].primitives[0].targets: puts a vertex as far as 4e+38 m")
    gltf["meshes"][0]["weights"] = [1e-10, 0.0]  # 2e28 m: finite, but past what skinning holds
    refused(save(tmp_path, gltf), "meshes[0].primitives[0].targets: puts a vertex as far as 2e+28 m")


def test_a_position_past_reach_is_refused_at_its_accessor(tmp_path):
    gltf = triangle_gltf(np.float32([[0, 0, 0], [3e10, 0, 0], [0, 1, 0]]).tobytes())
    refused(save(tmp_path, gltf), "meshes[0].primitives[0].attributes.POSITION: puts a vertex as far as 3e+10 m")


# -- poses that would skin past float32 ------------------------------------------------------


def test_scales_that_compound_down_a_chain_are_refused_at_the_node_that_overflows(tmp_path):
    gltf = triangle_gltf()
    chain = [{"children": [k + 1], "scale": [1e3, 1e3, 1e3]} for k in range(6)]
    gltf["nodes"] = chain + [{"mesh": 0}]
    message = refused(save(tmp_path, gltf), "nodes[3]: moves node 3 as far as 1e+12 m")
    assert f"{REACH:.0e}" in message


def test_a_translation_key_within_float32_that_skins_too_far_names_its_clip(tmp_path):
    b = two_bone_rig()
    sampler = pygltflib.AnimationSampler(input=b.accessor(np.float32([[0], [1]]), bounds=True),
                                         output=b.accessor(np.float32([[0, 1, 0], [0, 3e37, 0]])))
    channel = pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=1, path="translation"))
    b.add("animations", pygltflib.Animation(name="fling", samplers=[sampler], channels=[channel]))
    refused(write(tmp_path, b), "animations[1]: moves node 1 as far as 3e+37 m")


def test_a_cubic_tangent_that_overshoots_is_counted(tmp_path):
    b = two_bone_rig()
    keys = np.float32([[0, 0, 0], [0, 1, 0], [0, 4e9, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0]])  # in, value, out
    sampler = pygltflib.AnimationSampler(input=b.accessor(np.float32([[0], [1]]), bounds=True),
                                         output=b.accessor(keys), interpolation="CUBICSPLINE")
    channel = pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=1, path="translation"))
    b.add("animations", pygltflib.Animation(name="whip", samplers=[sampler], channels=[channel]))
    refused(write(tmp_path, b), "animations[1]: moves node 1")


def test_an_inverse_bind_matrix_that_skins_too_far_is_refused(tmp_path):
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="joint"))
    skin = b.add("skins", pygltflib.Skin(joints=[0], inverseBindMatrices=b.accessor(
        np.array([np.diag([1e10, 1e10, 1e10, 1.0])], np.float32))))
    attributes = pygltflib.Attributes(POSITION=b.accessor(np.eye(3, dtype=np.float32), bounds=True),
                                      JOINTS_0=b.accessor(np.zeros((3, 4), np.uint8)),
                                      WEIGHTS_0=b.accessor(np.tile(np.float32([1, 0, 0, 0]), (3, 1))))
    mesh = b.add("meshes", pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=attributes)]))
    b.add("nodes", pygltflib.Node(mesh=mesh, skin=skin))
    b.add("scenes", pygltflib.Scene(nodes=[0, 1]))
    refused(write(tmp_path, b), "skins[0].inverseBindMatrices: skins the vertices of node 0")


def test_a_rig_far_out_but_within_reach_loads(tmp_path):
    gltf = triangle_gltf()
    gltf["nodes"][0]["translation"] = [REACH / 4, 0.0, 0.0]
    positions, _ = load_character(save(tmp_path, gltf)).rig.skin(load_character(save(tmp_path, gltf)).skeleton.rest)
    assert np.all(np.isfinite(positions)) and positions[0, 0] == pytest.approx(REACH / 4)


def test_the_cli_refuses_in_one_line(tmp_path):
    path = rig_json(tmp_path, _normalized("JOINTS_0"))
    result = artprt("inspect", path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"artprt: error: {path}: accessors[")
