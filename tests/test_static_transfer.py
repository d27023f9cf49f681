"""Legal rigs with no pose feature to fit (a prop on one bone, a skin that names one node
over and over, rigid meshes under animated nodes, clips that move only the root): the
export stores their static transfer, the mean of the training frames, and says so."""

import numpy as np
import pygltflib
import pytest

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.export import ExportOptions, export
from artprt.exporter.frames import select_samples
from artprt.format import validate_asset
from artprt.runtime.character import Character
from artprt.samples.gltf_builder import GltfBuilder
from helpers import artprt

RAYS = 16


def box(centre, size):
    """A closed box: corners ``(8, 3)`` float32 and outward triangles ``(12, 3)``."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    triangles = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return (np.float32(centre) + 0.5 * np.float32(size) * corners).astype(np.float32), np.array(triangles, np.uint16)


def turning(b, node, axis, name="turn"):
    """A clip that turns ``node`` 80° about ``axis`` and back over two seconds."""
    angles = np.radians([0.0, 80.0, 0.0])
    quats = np.zeros((3, 4), np.float32)
    quats[:, axis], quats[:, 3] = np.sin(angles / 2), np.cos(angles / 2)
    sampler = pygltflib.AnimationSampler(input=b.accessor(np.float32([[0], [1], [2]]), bounds=True),
                                         output=b.accessor(quats))
    channel = pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=node, path="rotation"))
    b.add("animations", pygltflib.Animation(name=name, samplers=[sampler], channels=[channel]))


def add_mesh(b, parts, skin_joints=None):
    """One mesh of the boxes ``parts`` (each ``(positions, triangles)``); with
    ``skin_joints`` (a joint per part), JOINTS_0 and WEIGHTS_0 binding part k to it."""
    positions = np.vstack([p for p, _ in parts])
    triangles = np.vstack([t + 8 * k for k, (_, t) in enumerate(parts)]).astype(np.uint16)
    attributes = pygltflib.Attributes(POSITION=b.accessor(positions, bounds=True))
    if skin_joints is not None:
        joints = np.zeros((len(positions), 4), np.uint8)
        joints[:, 0] = np.repeat(skin_joints, 8)
        weights = np.zeros((len(positions), 4), np.float32)
        weights[:, 0] = 1
        attributes.JOINTS_0, attributes.WEIGHTS_0 = b.accessor(joints), b.accessor(weights)
    primitive = pygltflib.Primitive(attributes=attributes, indices=b.accessor(triangles.reshape(-1, 1)))
    return b.add("meshes", pygltflib.Mesh(primitives=[primitive]))


def write(tmp_path, b, name):
    b.add("scenes", pygltflib.Scene(nodes=[0]))
    b.gltf.scene = 0
    path = tmp_path / f"{name}.glb"
    path.write_bytes(b.glb_bytes())
    return path


def prop_on_a_forearm(tmp_path):
    """A shield (two boxes, one shading the other) skinned to one joint, the forearm,
    under an animated upper arm that no skin names."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="upper_arm", children=[1]))
    b.add("nodes", pygltflib.Node(name="forearm", translation=[0.0, 1.0, 0.0], children=[2]))
    skin = b.add("skins", pygltflib.Skin(joints=[1], inverseBindMatrices=b.accessor(
        np.array([np.linalg.inv(_translation(0, 1, 0))], np.float32))))
    mesh = add_mesh(b, [box((0, 1, 0), (1, 0.1, 1)), box((0, 1.3, 0), (0.3, 0.3, 0.3))], skin_joints=[0, 0])
    b.add("nodes", pygltflib.Node(name="shield", mesh=mesh, skin=skin))
    turning(b, 0, axis=2)
    return write(tmp_path, b, "forearm_prop")


def one_node_named_three_times(tmp_path):
    """``skin.joints`` names the hand three times, with three inverse binds that agree
    where the vertices are: one joint, three palette entries."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="arm", children=[1]))
    b.add("nodes", pygltflib.Node(name="hand", translation=[0.5, 0.0, 0.0], rotation=[0, 0, 0.3826834, 0.9238795]))
    inverse = np.linalg.inv(_translation(0.5, 0, 0) @ _turn_z(45))
    skin = b.add("skins", pygltflib.Skin(joints=[1, 1, 1], inverseBindMatrices=b.accessor(
        np.array([inverse] * 3, np.float32))))
    parts = [box((0.5, 0, 0), (0.2, 0.2, 0.2)), box((0.5, 0.3, 0), (0.6, 0.05, 0.6)), box((0.5, -0.3, 0), (0.1, 0.3, 0.1))]
    mesh = add_mesh(b, parts, skin_joints=[0, 1, 2])
    b.add("nodes", pygltflib.Node(name="gauntlet", mesh=mesh, skin=skin))
    b.gltf.nodes[0].children.append(2)
    turning(b, 0, axis=0)
    return write(tmp_path, b, "named_three_times")


def rigid_lamp_on_a_turning_post(tmp_path):
    """No skin at all: a lamp (shade over bulb) is a mesh node under a node a clip turns."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="post", children=[1]))
    mesh = add_mesh(b, [box((0, 2, 0), (1, 0.1, 1)), box((0, 1.7, 0), (0.2, 0.2, 0.2))])
    b.add("nodes", pygltflib.Node(name="lamp", mesh=mesh, translation=[0.3, 0.0, 0.0]))
    turning(b, 0, axis=0)
    return write(tmp_path, b, "rigid_lamp")


def root_motion_only(tmp_path):
    """Two joints, and the only clip turns the root: the child's rotation, the one
    pose feature, never changes."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="hips", children=[1]))
    b.add("nodes", pygltflib.Node(name="spine", translation=[0.0, 1.0, 0.0]))
    skin = b.add("skins", pygltflib.Skin(joints=[0, 1], inverseBindMatrices=b.accessor(
        np.array([np.eye(4), np.linalg.inv(_translation(0, 1, 0))], np.float32))))
    mesh = add_mesh(b, [box((0, 0.5, 0), (0.5, 1, 0.5)), box((0, 1.5, 0), (1.5, 0.2, 0.3))], skin_joints=[0, 1])
    b.add("nodes", pygltflib.Node(name="body", mesh=mesh, skin=skin))
    b.gltf.nodes[0].children.append(2)
    turning(b, 0, axis=1)
    return write(tmp_path, b, "root_motion")


def _translation(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def _turn_z(degrees):
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


NO_FEATURES = "no joint but its root"
NOTHING_VARIES = "no pose feature varies"


@pytest.mark.parametrize("make, reason", [(prop_on_a_forearm, NO_FEATURES), (one_node_named_three_times, NO_FEATURES),
                                          (rigid_lamp_on_a_turning_post, NO_FEATURES),
                                          (root_motion_only, NOTHING_VARIES)])
def test_a_rig_without_pose_features_exports_its_static_transfer(tmp_path, make, reason):
    source = make(tmp_path)
    options = ExportOptions(rays=RAYS, augment=0)
    report = export(source, tmp_path / "static.prt", options, progress=False)
    assert reason in report["static_transfer"]
    assert report["pose_components"] == 0
    assert validate_asset(tmp_path / "static.prt") == []
    character = Character.load(tmp_path / "static.prt")
    clip = next(iter(character.clips.values()))
    transfers = [character.transfer(clip.sample(t)) for t in (0.0, 0.7, 1.4)]
    np.testing.assert_array_equal(transfers[0], transfers[1])
    np.testing.assert_array_equal(transfers[0], transfers[2])
    # the stored transfer is the mean of the training bake
    imported = load_character(source)
    frames = select_samples(imported, None, options.fps)
    baked = bake(imported, frames, BakeSettings(order=options.order, rays=RAYS), progress=False)
    np.testing.assert_allclose(transfers[0], baked.transfer.mean(axis=0), atol=1e-5)


def test_a_mesh_without_a_skin_moves_the_character_frame_with_its_node(tmp_path):
    """Without skins the mesh nodes are the joints, so a rigid part's transfer, stored in
    the character frame, is the same in every pose: static is exact, not an average."""
    character = load_character(rigid_lamp_on_a_turning_post(tmp_path))
    lamp = list(character.skeleton.names).index("lamp")
    assert list(character.skeleton.joints) == [lamp] and character.skeleton.root_joint == lamp
    pose = character.clip("turn").sample(1.0)
    frame = character.skeleton.character_frame(character.skeleton.global_matrices(pose))
    np.testing.assert_allclose(frame, character.skeleton.global_matrices(pose)[lamp], atol=1e-12)


def test_two_rigid_parts_moving_apart_are_fitted_not_static(tmp_path):
    """Rigid meshes on two nodes that a clip turns against each other: the lower mesh
    node is the root, the upper one a joint with a feature, so there is something to fit."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="base", mesh=add_mesh(b, [box((0, 0, 0), (2, 0.1, 2))]), children=[1]))
    b.add("nodes", pygltflib.Node(name="lid", mesh=add_mesh(b, [box((0, 0.4, 0), (1.5, 0.1, 1.5))])))
    turning(b, 1, axis=0)
    report = export(write(tmp_path, b, "hinged"), tmp_path / "hinged.prt",
                    ExportOptions(rays=RAYS, augment=0, pca="none"), progress=False)
    assert "static_transfer" not in report and report["pose_components"] >= 1


def test_the_cli_says_the_transfer_is_static(tmp_path):
    result = artprt("export", prop_on_a_forearm(tmp_path), "-o", tmp_path / "prop.prt", "--rays", str(RAYS),
                    "--augment", "0", "--cache", tmp_path / "cache")
    assert result.returncode == 0, result.stderr
    assert "static transfer" in result.stdout and NO_FEATURES in result.stdout
    assert artprt("validate", tmp_path / "prop.prt").returncode == 0
