"""Linear blend skinning by the glTF rules, on rigs whose answer is computed by hand."""

import numpy as np
import pygltflib
import pytest

from artprt.exporter import load_character
from rigs import TWO_BONE_POSITIONS, two_bone_rig, write


def test_two_bone_rig_by_hand(tmp_path):
    c = load_character(write(tmp_path, two_bone_rig(times=(0, 1), angles_deg=(0, 90))))
    rest, _ = c.rig.skin(c.skeleton.rest_pose())
    # The skinned node's translation (5, 0, 0) is ignored, as glTF requires.
    assert np.allclose(rest, TWO_BONE_POSITIONS, atol=1e-6)
    bent, normals = c.rig.skin(c.clip("bend").sample(1.0))
    expected = [
        [0.0, 0.5, 0.0],      # joint 0 only: unmoved
        [-0.5, 1.0, 0.0],     # joint 1 only: (0, 0.5, 0) about the pivot, turned 90° about Z
        [0.1, 1.1, 0.0],      # half (0.2, 1, 0) and half (0, 1.2, 0)
        [0.0, 1.0, 0.3],      # on the axis of rotation
    ]
    assert np.allclose(bent, expected, atol=1e-6)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)


def test_normals_use_the_inverse_transpose_under_nonuniform_scale(tmp_path):
    b = two_bone_rig()
    b.gltf.nodes[0].scale = [4.0, 1.0, 1.0]
    c = load_character(write(tmp_path, b))
    _, normals = c.rig.skin(c.skeleton.rest_pose())
    bind = c.mesh.normals
    expected = bind / np.array([4.0, 1.0, 1.0])
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.allclose(normals[[0, 1]], expected[[0, 1]], atol=1e-6)  # single-joint vertices


def test_mirrored_joint_keeps_normals_outward(tmp_path):
    b = two_bone_rig()
    b.gltf.nodes[0].scale = [-1.0, 1.0, 1.0]
    c = load_character(write(tmp_path, b))
    _, normals = c.rig.skin(c.skeleton.rest_pose())
    expected = c.mesh.normals * [-1, 1, 1]
    assert np.allclose(normals[[0, 1]], expected[[0, 1]], atol=1e-6)


def test_rigid_mesh_under_a_joint_follows_it(tmp_path):
    b = two_bone_rig(times=(0, 1), angles_deg=(0, 90))
    prop = pygltflib.Primitive(attributes=pygltflib.Attributes(
        POSITION=b.accessor(np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32))))
    mesh = b.add("meshes", pygltflib.Mesh(primitives=[prop]))
    node = b.add("nodes", pygltflib.Node(name="prop", mesh=mesh, translation=[0.0, 0.5, 0.0]))
    b.gltf.nodes[1].children = [node]
    c = load_character(write(tmp_path, b))
    assert [(p.node, p.skinned) for p in c.parts] == [(2, True), (3, False)]  # by node index
    positions, _ = c.rig.skin(c.clip("bend").sample(1.0))
    prop_vertices = positions[c.parts[1].first_vertex:c.parts[1].first_vertex + 3]
    # tip at (0, 1, 0) turned 90° about Z; the prop sits 0.5 up the tip.
    turn = lambda v: np.array([-v[1], v[0], v[2]])
    expected = [np.array([0, 1, 0]) + turn(np.add(v, [0, 0.5, 0])) for v in ([1, 0, 0], [0, 1, 0], [0, 0, 1])]
    assert np.allclose(prop_vertices, expected, atol=1e-6)


def test_several_skins_share_joints_in_one_character(tmp_path):
    b = two_bone_rig(times=(0, 1), angles_deg=(0, 90))
    # A second skin over the same joints whose mesh is given 1 lower: its inverse binds
    # are the first skin's times a lift by 1, so both meshes must pose to the same place.
    lift = np.eye(4)
    lift[1, 3] = 1.0
    first_ibm = np.array([np.eye(4), np.linalg.inv(lift)])
    ibm = (first_ibm @ lift).astype(np.float32)
    skin = b.add("skins", pygltflib.Skin(joints=[0, 1], inverseBindMatrices=b.accessor(ibm)))
    first = b.gltf.meshes[0].primitives[0]
    moved = b.accessor(TWO_BONE_POSITIONS - np.float32([0, 1, 0]))
    second = pygltflib.Primitive(attributes=pygltflib.Attributes(
        POSITION=moved, NORMAL=first.attributes.NORMAL, JOINTS_0=first.attributes.JOINTS_0, WEIGHTS_0=first.attributes.WEIGHTS_0),
        indices=first.indices)
    mesh = b.add("meshes", pygltflib.Mesh(primitives=[second]))
    node = b.add("nodes", pygltflib.Node(mesh=mesh, skin=skin))
    b.gltf.scenes[0].nodes.append(node)
    c = load_character(write(tmp_path, b))
    assert c.joint_count() == 2 and c.mesh.palette_size == 4
    positions, _ = c.rig.skin(c.clip("bend").sample(1.0))
    assert np.allclose(positions[:4], positions[4:], atol=1e-6)


def test_more_than_four_influences_and_renormalized_weights(tmp_path):
    b = two_bone_rig(times=(0, 1), angles_deg=(0, 90))
    attributes = b.gltf.meshes[0].primitives[0].attributes
    attributes.JOINTS_1 = b.accessor(np.array([[1, 0, 0, 0]] * 4, dtype=np.uint16))
    attributes.WEIGHTS_1 = b.accessor(np.array([[1, 0, 0, 0]] * 4, dtype=np.float32))  # sums to 2
    c = load_character(write(tmp_path, b))
    assert c.mesh.joints.shape[1] == 8
    assert np.allclose(c.mesh.weights.sum(axis=1), 1.0)
    positions, _ = c.rig.skin(c.clip("bend").sample(1.0))
    # vertex 0: half joint 0 at (0, 0.5, 0), half joint 1: (0, -0.5, 0) turned → (0.5, 1, 0)
    assert np.allclose(positions[0], [0.25, 0.75, 0.0], atol=1e-6)


@pytest.mark.parametrize("clip_time", [0.0, 0.37, 1.0])
def test_skinning_writes_into_caller_buffers(tmp_path, clip_time):
    c = load_character(write(tmp_path, two_bone_rig()))
    positions, normals = c.rig.empty_vertices(), c.rig.empty_vertices()
    got = c.rig.skin(c.clip("bend").sample(clip_time), positions, normals)
    assert got[0] is positions and got[1] is normals
    fresh, _ = c.rig.clone().skin(c.clip("bend").sample(clip_time))
    assert np.array_equal(positions, fresh)


def test_blended_normals_are_the_inverse_transpose_of_the_blended_matrix():
    from artprt.samples.sample_character import SAMPLE_PATH

    c = load_character(SAMPLE_PATH)
    pose = c.clip("crouch").sample(1.0)
    pose.scale[c.skeleton.root_joint] = (1.3, 0.7, 1.0)  # non-uniform, so rotation alone is wrong
    positions, normals = c.rig.skin(pose)
    palette = c.mesh.palette_matrices(c.rig.global_matrices(pose))
    blended = np.einsum("vk,vkij->vij", c.mesh.weights, palette[c.mesh.joints])
    expected_positions = np.einsum("vij,vj->vi", blended[:, :3, :3], c.mesh.positions) + blended[:, :3, 3]
    expected = np.einsum("vji,vj->vi", np.linalg.inv(blended[:, :3, :3]), c.mesh.normals)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    assert (np.count_nonzero(c.mesh.weights, axis=1) > 1).sum() > 500
    assert np.allclose(positions, expected_positions, atol=1e-5)
    assert np.allclose(normals, expected, atol=1e-4)
