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
