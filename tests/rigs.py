"""Hand-made glTF rigs for tests, written with pygltflib through the sample builder."""

import numpy as np
import pygltflib

from artprt.samples.gltf_builder import GltfBuilder

# Two bones along +Y: joint 0 at the origin, joint 1 at (0, 1, 0).
TWO_BONE_POSITIONS = np.array(
    [[0.0, 0.5, 0.0], [0.0, 1.5, 0.0], [0.2, 1.0, 0.0], [0.0, 1.0, 0.3]], dtype=np.float32)
TWO_BONE_JOINTS = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 1, 0, 0]], dtype=np.uint16)
TWO_BONE_WEIGHTS = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [0.5, 0.5, 0, 0], [0.25, 0.75, 0, 0]],
                            dtype=np.float32)

TWO_BONE_TRIANGLES = np.array([[0, 1, 2], [1, 2, 3]])
# area-weighted normals of the two triangles (given as NORMAL, so the vertices stay shared)
_FACES = np.cross(*(TWO_BONE_POSITIONS[TWO_BONE_TRIANGLES[:, k]] - TWO_BONE_POSITIONS[TWO_BONE_TRIANGLES[:, 0]]
                    for k in (1, 2)))
TWO_BONE_NORMALS = np.array([_FACES[[t for t in range(2) if v in TWO_BONE_TRIANGLES[t]]].sum(axis=0)
                             for v in range(4)], dtype=np.float32)
TWO_BONE_NORMALS /= np.linalg.norm(TWO_BONE_NORMALS, axis=1, keepdims=True)


def two_bone_rig(times=(0.0, 1.0), angles_deg=(0.0, 90.0), interpolation="LINEAR",
                 tangents=None, mesh_translation=(5.0, 0.0, 0.0)):
    """A two-bone skinned rig; one clip 'bend' turns joint 1 about +Z through
    ``angles_deg`` at ``times``. The skinned mesh node is moved by ``mesh_translation``,
    which glTF says must be ignored. Returns a :class:`GltfBuilder`."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="root", children=[1]))
    b.add("nodes", pygltflib.Node(name="tip", translation=[0.0, 1.0, 0.0]))
    ibm = np.array([np.eye(4), np.linalg.inv(_translate(0, 1, 0))], dtype=np.float32)
    skin = b.add("skins", pygltflib.Skin(joints=[0, 1], inverseBindMatrices=b.accessor(ibm)))
    primitive = pygltflib.Primitive(
        attributes=pygltflib.Attributes(
            POSITION=b.accessor(TWO_BONE_POSITIONS, bounds=True), NORMAL=b.accessor(TWO_BONE_NORMALS),
            JOINTS_0=b.accessor(TWO_BONE_JOINTS), WEIGHTS_0=b.accessor(TWO_BONE_WEIGHTS)),
        indices=b.accessor(np.array([[0], [1], [2], [1], [2], [3]], dtype=np.uint16)))
    mesh = b.add("meshes", pygltflib.Mesh(primitives=[primitive]))
    b.add("nodes", pygltflib.Node(name="skinned", mesh=mesh, skin=skin,
                                  translation=list(mesh_translation)))
    b.add("scenes", pygltflib.Scene(nodes=[0, 2]))
    b.gltf.scene = 0
    angles = np.radians(angles_deg)
    quats = np.stack([np.zeros_like(angles), np.zeros_like(angles), np.sin(angles / 2), np.cos(angles / 2)], -1)
    values = quats if tangents is None else np.concatenate(
        [np.stack([t_in, q, t_out]) for t_in, q, t_out in zip(tangents[0], quats, tangents[1])])
    sampler = pygltflib.AnimationSampler(
        input=b.accessor(np.array(times, np.float32).reshape(-1, 1), bounds=True),
        output=b.accessor(np.asarray(values, np.float32)), interpolation=interpolation)
    channel = pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=1, path="rotation"))
    b.add("animations", pygltflib.Animation(name="bend", samplers=[sampler], channels=[channel]))
    return b


def write(tmp_path, builder, name="rig.glb"):
    path = tmp_path / name
    path.write_bytes(builder.glb_bytes())
    return path


def _translate(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


STRIP_ROWS = np.linspace(0.0, 2.0, 5)


def strip_triangles():
    """Unindexed corners ``(3F, 3)`` of a two-triangle-wide strip in the z = 0 plane, facing +Z."""
    corners = []
    for y0, y1 in zip(STRIP_ROWS[:-1], STRIP_ROWS[1:]):
        a, b, c, d = (0, y0, 0), (0.3, y0, 0), (0.3, y1, 0), (0, y1, 0)
        corners += [a, b, c, a, c, d]
    return np.array(corners, dtype=np.float32)


def bend_rig(tmp_path):
    """Two bones along +Y (joint 1 at y = 1, bent 90° about +X by clip 'bend', out of the strip's plane), one mesh
    of two NORMAL-less primitives: an indexed quad, then the unindexed strip."""
    b = GltfBuilder()
    b.add("nodes", pygltflib.Node(name="root", children=[1]))
    b.add("nodes", pygltflib.Node(name="tip", translation=[0.0, 1.0, 0.0]))
    ibm = np.array([np.eye(4), np.linalg.inv(np.array([[1, 0, 0, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1.0]]))],
                   dtype=np.float32)
    skin = b.add("skins", pygltflib.Skin(joints=[0, 1], inverseBindMatrices=b.accessor(ibm)))
    quad = np.array([[0, 0.5, 0.5], [0, 1.5, 0.5], [0.3, 1.5, 0.5], [0.3, 0.5, 0.5]], np.float32)
    strip = strip_triangles()
    primitives = [pygltflib.Primitive(attributes=_skinned(b, quad),
                                      indices=b.accessor(np.array([[0], [3], [2], [0], [2], [1]], np.uint16))),
                  pygltflib.Primitive(attributes=_skinned(b, strip))]
    mesh = b.add("meshes", pygltflib.Mesh(primitives=primitives))
    b.add("nodes", pygltflib.Node(name="skinned", mesh=mesh, skin=skin))
    b.add("scenes", pygltflib.Scene(nodes=[0, 2]))
    b.gltf.scene = 0
    angles = np.radians([0.0, 90.0])
    quats = np.stack([np.sin(angles / 2), 0 * angles, 0 * angles, np.cos(angles / 2)], -1).astype(np.float32)
    sampler = pygltflib.AnimationSampler(input=b.accessor(np.float32([[0], [1]]), bounds=True),
                                         output=b.accessor(quats), interpolation="LINEAR")
    channel = pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=1, path="rotation"))
    b.add("animations", pygltflib.Animation(name="bend", samplers=[sampler], channels=[channel]))
    path = tmp_path / "bend.glb"
    path.write_bytes(b.glb_bytes())
    return path


def _skinned(b, positions):
    """POSITION, JOINTS_0 and WEIGHTS_0 (joint 1's weight rising from y = 0.5 to 1.5)."""
    tip = np.clip(positions[:, 1] - 0.5, 0.0, 1.0)
    joints = np.tile(np.uint16([0, 1, 0, 0]), (len(positions), 1))
    weights = np.stack([1 - tip, tip, 0 * tip, 0 * tip], axis=1).astype(np.float32)
    return pygltflib.Attributes(POSITION=b.accessor(positions, bounds=True), JOINTS_0=b.accessor(joints),
                                WEIGHTS_0=b.accessor(weights))
