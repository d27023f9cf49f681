"""Small files that describe a lot: a primitive instanced by many nodes is read once per
skin and morph weights, and every instance still gets its own vertices, palette entry and
part (the time: ``python benchmarks/small_files.py``)."""

import json

import numpy as np
import pygltflib

from artprt.exporter import load_character
from artprt.samples.gltf_builder import GltfBuilder
from gltf_files import TRIANGLE, save, triangle_gltf


def test_every_instance_of_a_rigid_primitive_moves_with_its_own_node(tmp_path):
    gltf = triangle_gltf()
    offsets = np.stack([np.arange(300.0), np.zeros(300), -np.arange(300.0) / 3], axis=1)
    gltf["nodes"] = [{"children": list(range(1, 301))}] + [{"mesh": 0, "translation": list(o)} for o in offsets]
    character = load_character(save(tmp_path, gltf))
    assert character.mesh.vertex_count == 900 and character.mesh.palette_size == 300
    assert [p.first_vertex for p in character.parts] == list(range(0, 900, 3))
    positions, _ = character.rig.skin(character.skeleton.rest)
    np.testing.assert_allclose(positions.reshape(300, 3, 3), TRIANGLE[None] + offsets[:, None], atol=1e-4)


def test_instances_with_other_morph_weights_or_skins_are_read_for_each(tmp_path):
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="a", children=[1]))
    b.add("nodes", pygltflib.Node(name="b", translation=[0.0, 2.0, 0.0]))
    skins = [b.add("skins", pygltflib.Skin(joints=[j])) for j in (0, 1)]
    attributes = pygltflib.Attributes(POSITION=b.accessor(TRIANGLE, bounds=True),
                                      JOINTS_0=b.accessor(np.zeros((3, 4), np.uint8)),
                                      WEIGHTS_0=b.accessor(np.tile(np.float32([1, 0, 0, 0]), (3, 1))))
    target = pygltflib.Attributes(POSITION=b.accessor(np.full((3, 3), 1.0, np.float32)))
    mesh = b.add("meshes", pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=attributes, targets=[target])]))
    for skin in (0, 0, 1, 1):
        b.add("nodes", pygltflib.Node(mesh=mesh, skin=skins[skin]))
    b.add("scenes", pygltflib.Scene(nodes=[0, 2, 3, 4, 5]))
    b.gltf.buffers = [pygltflib.Buffer(byteLength=len(b.blob), uri="instances.bin")]
    (tmp_path / "instances.bin").write_bytes(bytes(b.blob))
    gltf = json.loads(b.gltf.to_json())
    for node, weight in zip(gltf["nodes"][2:], (0.0, 0.5, 0.5, 0.5)):
        node["weights"] = [weight]
    character = load_character(save(tmp_path, gltf, "instances.gltf"))
    positions, _ = character.rig.skin(character.skeleton.rest)
    lift = np.float32([0, 2, 0])
    expected = [TRIANGLE, TRIANGLE + 0.5, TRIANGLE + 0.5 + lift, TRIANGLE + 0.5 + lift]
    np.testing.assert_allclose(positions.reshape(4, 3, 3), expected, atol=1e-6)


def test_fifty_thousand_mesh_nodes_under_a_megabyte_import(tmp_path):
    count = 50_000
    gltf = triangle_gltf()
    gltf["nodes"] = [{"children": list(range(1, count + 1))}] + [{"mesh": 0}] * count
    path = save(tmp_path, gltf)
    assert path.stat().st_size < 2**20
    character = load_character(path)
    assert character.mesh.vertex_count == 3 * count and len(character.parts) == count
