"""The procedural sample character: a deterministic, smoothly skinned, animated humanoid.

Seventeen joints and one closed surface: blended capsules for a pelvis, belly, chest,
neck, head, arms with mitten hands, legs and feet (``implicit_body``), polygonised by
marching cubes into a few thousand vertices (``GRID_SPACING`` sets how many), with skin
weights that blend across every joint. The bind pose is an A-pose, so no two limbs touch at rest; the clips bring the
arms against the torso, close the legs and squat with the arms round the knees, so
parts really shadow each other.
Four clips, LINEAR keys at 30 per second: ``walk`` (1 s loop), ``wave`` (2 s),
``crouch`` (2 s) and ``reach`` (2 s). Run ``python -m artprt.samples.sample_character
OUT.glb`` (or ``artprt sample -o OUT.glb``) to write it; the committed
``sample_character.glb`` is this. ``SAMPLE_VERSION`` changes whenever the bytes do.
"""

import sys
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from ..format.atomic import write_atomic
from .gltf_builder import GltfBuilder
from .implicit_body import Part, body_mesh, skin_weights, surface_normals

SAMPLE_PATH = Path(__file__).with_name("sample_character.glb")
SAMPLE_VERSION = 2  # 1: rigid tubes; 2: one blended implicit surface, A-pose, four clips
KEYS_PER_SECOND = 30
GRID_SPACING = 0.026  # metres between marching-cubes samples: sets the vertex count
BLEND = 0.03  # metres of fillet where two parts meet
WEIGHT_FALLOFF = 0.015  # metres: how fast a joint's influence fades away from its parts
ARM_SPREAD = 40.0  # degrees between the arms and the vertical in the bind pose


def _arm(side):
    """Unit direction of an arm in the bind pose (``side`` +1 left, -1 right)."""
    a = np.radians(ARM_SPREAD)
    return np.array([side * np.sin(a), -np.cos(a), 0.0])


# name, parent, offset from the parent in the rest (bind) pose, metres, +Y up, facing +Z
JOINTS = [
    ("hips", None, (0.0, 0.95, 0.0)),
    ("spine", "hips", (0.0, 0.12, 0.0)),
    ("chest", "spine", (0.0, 0.18, 0.0)),
    ("neck", "chest", (0.0, 0.22, 0.0)),
    ("head", "neck", (0.0, 0.09, 0.0)),
    ("upperarm.L", "chest", (0.17, 0.16, 0.0)),
    ("forearm.L", "upperarm.L", tuple(0.28 * _arm(1))),
    ("hand.L", "forearm.L", tuple(0.25 * _arm(1))),
    ("upperarm.R", "chest", (-0.17, 0.16, 0.0)),
    ("forearm.R", "upperarm.R", tuple(0.28 * _arm(-1))),
    ("hand.R", "forearm.R", tuple(0.25 * _arm(-1))),
    ("thigh.L", "hips", (0.09, -0.04, 0.0)),
    ("shin.L", "thigh.L", (0.02, -0.41, 0.0)),
    ("foot.L", "shin.L", (0.01, -0.41, 0.0)),
    ("thigh.R", "hips", (-0.09, -0.04, 0.0)),
    ("shin.R", "thigh.R", (-0.02, -0.41, 0.0)),
    ("foot.R", "shin.R", (-0.01, -0.41, 0.0)),
]
NAMES = [name for name, _, _ in JOINTS]


def joint_positions():
    """Rest-pose global position of every joint."""
    positions = {}
    for name, parent, offset in JOINTS:
        positions[name] = np.add(positions[parent] if parent else 0.0, offset)
    return positions


def skeleton_neighbours():
    """Each joint's parent and children (joint indices): the joints a vertex may blend."""
    neighbours = {k: [] for k in range(len(JOINTS))}
    for k, (_, parent, _) in enumerate(JOINTS):
        if parent:
            neighbours[k].append(NAMES.index(parent))
            neighbours[NAMES.index(parent)].append(k)
    return neighbours


# -- geometry -----------------------------------------------------------------------------


def body_parts():
    """The round cones the body is blended from, in the bind pose."""
    j, at = NAMES.index, joint_positions()
    parts = [
        Part(j("hips"), (-0.07, 0.93, 0.0), (0.07, 0.93, 0.0), 0.13, 0.13, depth=0.75),
        Part(j("spine"), (0.0, 0.98, 0.0), (0.0, 1.18, 0.0), 0.125, 0.13, depth=0.72),
        Part(j("chest"), (-0.07, 1.30, 0.0), (0.07, 1.30, 0.0), 0.14, 0.14, depth=0.72),
        Part(j("neck"), (0.0, 1.42, 0.0), (0.0, 1.56, 0.0), 0.05, 0.05),
        Part(j("head"), (0.0, 1.62, 0.01), (0.0, 1.70, 0.01), 0.105, 0.1),
        Part(j("head"), (0.0, 1.60, 0.06), (0.0, 1.62, 0.09), 0.03, 0.025),  # a nose, so the head has a front
    ]
    for side, s in (("L", 1), ("R", -1)):
        shoulder, elbow, wrist = at[f"upperarm.{side}"], at[f"forearm.{side}"], at[f"hand.{side}"]
        parts += [Part(j(f"upperarm.{side}"), tuple(shoulder), tuple(elbow), 0.055, 0.045),
                  Part(j(f"forearm.{side}"), tuple(elbow), tuple(wrist), 0.043, 0.032),
                  Part(j(f"hand.{side}"), tuple(wrist), tuple(wrist + 0.12 * _arm(s)), 0.036, 0.03, depth=0.55)]
        hip, knee, ankle = at[f"thigh.{side}"], at[f"shin.{side}"], at[f"foot.{side}"]
        parts += [Part(j(f"thigh.{side}"), tuple(hip + (0, 0.02, 0)), tuple(knee), 0.09, 0.055),
                  Part(j(f"shin.{side}"), tuple(knee), tuple(ankle), 0.052, 0.036),
                  Part(j(f"foot.{side}"), tuple(ankle + (0, -0.04, -0.03)), tuple(ankle + (0, -0.055, 0.15)),
                       0.045, 0.033)]
    return parts


def body(spacing=GRID_SPACING):
    """Positions, outward triangles, normals, joints and weights of the one body mesh."""
    parts = body_parts()
    positions, triangles = body_mesh(parts, spacing, BLEND)
    normals = surface_normals(parts, positions, BLEND)
    joints, weights = skin_weights(parts, positions, skeleton_neighbours(), WEIGHT_FALLOFF)
    return positions, triangles, normals, joints, weights


# -- animation ------------------------------------------------------------------------


def clips():
    """{clip name: (times, {joint: rotations (K, 4)}, hips translations (K, 3))}."""
    return {"walk": _walk(), "wave": _wave(), "crouch": _crouch(), "reach": _reach()}


def _euler(x=0.0, z=0.0, y=0.0):
    """Quaternions (K, 4) from per-key angles in degrees about X, Z, then Y."""
    x, y, z = np.broadcast_arrays(np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(z))
    return Rotation.from_euler("XZY", np.stack([x, z, y], -1), degrees=True).as_quat()


def _times(duration):
    return np.linspace(0.0, duration, int(round(duration * KEYS_PER_SECOND)) + 1)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


# Arms lowered from the A-pose to hang against the torso, and legs brought together.
ARMS_DOWN = ARM_SPREAD - 10.0
LEGS_CLOSED = 3.0


def _standing(x_left=0.0, x_right=0.0, down_left=ARMS_DOWN, down_right=ARMS_DOWN):
    """Upper-arm rotations of arms hanging at the sides, swung forward by ``x_*`` degrees."""
    return {"upperarm.L": _euler(x=x_left, z=-down_left), "upperarm.R": _euler(x=x_right, z=down_right)}


def _walk():
    t = _times(1.0)
    w = 2 * np.pi * t
    swing, knee = 28 * np.sin(w), 25 * (1 - np.cos(w))
    rotations = {
        **_standing(x_left=0.8 * swing, x_right=-0.8 * swing),
        "thigh.L": _euler(x=-swing, z=-LEGS_CLOSED), "thigh.R": _euler(x=swing, z=LEGS_CLOSED),
        "shin.L": _euler(x=np.maximum(0, knee * np.sin(w + 1.2)) + 5),
        "shin.R": _euler(x=np.maximum(0, knee * np.sin(w + 1.2 + np.pi)) + 5),
        "forearm.L": _euler(x=-20 - 10 * np.sin(w)), "forearm.R": _euler(x=-20 + 10 * np.sin(w)),
        "spine": _euler(y=6 * np.sin(w)), "chest": _euler(y=-8 * np.sin(w)),
    }
    hips = np.stack([np.zeros_like(t), 0.95 + 0.02 * np.cos(2 * w), np.zeros_like(t)], -1)
    return t, rotations, hips


def _wave():
    t = _times(2.0)
    up = _smoothstep(t / 0.5) * (1 - _smoothstep((t - 1.5) / 0.5))
    wave = 30 * np.sin(2 * np.pi * 2 * t) * _smoothstep((t - 0.4) / 0.2) * (1 - _smoothstep((t - 1.4) / 0.2))
    rotations = {
        **_standing(),
        "upperarm.R": _euler(z=ARMS_DOWN * (1 - up) - 110 * up, x=-15 * up),
        "forearm.R": _euler(z=-wave - 35 * up),
        "hand.R": _euler(z=-0.5 * wave),
        "chest": _euler(z=4 * up), "head": _euler(y=-15 * up),
        "thigh.L": _euler(z=-LEGS_CLOSED), "thigh.R": _euler(z=LEGS_CLOSED),
    }
    hips = np.tile([0.0, 0.95, 0.0], (len(t), 1))
    return t, rotations, hips


def _crouch():
    t = _times(2.0)
    depth = np.sin(np.pi * t / 2.0) ** 2  # 0 → 1 → 0: down into a deep squat, arms round the knees, and up
    rotations = {
        "thigh.L": _euler(x=-125 * depth, z=-LEGS_CLOSED + 12 * depth),
        "thigh.R": _euler(x=-125 * depth, z=LEGS_CLOSED - 12 * depth),
        "shin.L": _euler(x=145 * depth), "shin.R": _euler(x=145 * depth),
        "foot.L": _euler(x=-20 * depth), "foot.R": _euler(x=-20 * depth),
        "spine": _euler(x=35 * depth), "chest": _euler(x=25 * depth), "head": _euler(x=-40 * depth),
        "upperarm.L": _euler(x=-65 * depth, z=-ARMS_DOWN - 2 * depth),
        "upperarm.R": _euler(x=-65 * depth, z=ARMS_DOWN + 2 * depth),
        "forearm.L": _euler(x=-50 * depth, z=-60 * depth), "forearm.R": _euler(x=-50 * depth, z=60 * depth),
    }
    hips = np.stack([np.zeros_like(t), 0.95 - 0.52 * depth, -0.16 * depth], -1)
    return t, rotations, hips


def _reach():
    t = _times(2.0)
    out = np.sin(np.pi * t / 2.0) ** 2  # 0 → 1 → 0
    rotations = {
        **_standing(),
        "upperarm.R": _euler(x=-115 * out, z=ARMS_DOWN * (1 - out) + 30 * out),
        "forearm.R": _euler(x=-25 * (1 - out)),
        "spine": _euler(x=12 * out, y=-8 * out), "chest": _euler(x=8 * out, y=-8 * out),
        "head": _euler(x=-10 * out, y=20 * out),
        "thigh.L": _euler(x=-25 * out, z=-LEGS_CLOSED), "shin.L": _euler(x=35 * out),
        "thigh.R": _euler(x=10 * out, z=LEGS_CLOSED), "shin.R": _euler(x=8 * out),
    }
    hips = np.stack([np.zeros_like(t), 0.95 - 0.05 * out, 0.04 * out], -1)
    return t, rotations, hips


# -- the file ---------------------------------------------------------------------------


def build_sample_character(spacing=GRID_SPACING):
    """The sample character as GLB bytes (identical bytes on every run); a finer
    ``spacing`` makes the same character of more vertices (benchmarks/scale.py)."""
    b = GltfBuilder()
    g = b.gltf
    g.asset.extras = {"sample_character_version": SAMPLE_VERSION}
    at = joint_positions()
    for name, parent, offset in JOINTS:
        b.add("nodes", pygltflib.Node(name=name, translation=[float(x) for x in offset]))
    for k, (name, parent, _) in enumerate(JOINTS):
        if parent:
            g.nodes[NAMES.index(parent)].children.append(k)
    inverse_binds = np.array([np.linalg.inv(_translation(at[n])) for n in NAMES], dtype=np.float32)
    skin = b.add("skins", pygltflib.Skin(joints=list(range(len(NAMES))), skeleton=0,
                                         inverseBindMatrices=b.accessor(inverse_binds)))
    material = b.add("materials", _material("clay", [0.8, 0.7, 0.6, 1.0]))
    positions, triangles, normals, joints, weights = body(spacing)
    primitive = pygltflib.Primitive(
        attributes=pygltflib.Attributes(
            POSITION=b.accessor(positions.astype(np.float32), target=pygltflib.ARRAY_BUFFER, bounds=True),
            NORMAL=b.accessor(normals.astype(np.float32), target=pygltflib.ARRAY_BUFFER),
            JOINTS_0=b.accessor(joints.astype(np.uint16), target=pygltflib.ARRAY_BUFFER),
            WEIGHTS_0=b.accessor(weights.astype(np.float32), target=pygltflib.ARRAY_BUFFER)),
        indices=b.accessor(triangles.astype(np.uint32).reshape(-1, 1), target=pygltflib.ELEMENT_ARRAY_BUFFER),
        material=material)
    mesh = b.add("meshes", pygltflib.Mesh(name="body", primitives=[primitive]))
    body_node = b.add("nodes", pygltflib.Node(name="body", mesh=mesh, skin=skin))
    b.add("scenes", pygltflib.Scene(nodes=[0, body_node]))
    g.scene = 0
    for name, (times, rotations, hips) in clips().items():
        _add_clip(b, name, times, rotations, hips)
    return b.glb_bytes()


def _add_clip(b, name, times, rotations, hips):
    time_accessor = b.accessor(times.astype(np.float32).reshape(-1, 1), bounds=True)
    samplers, channels = [], []
    tracks = [(NAMES.index(j), "rotation", q) for j, q in rotations.items()]
    tracks.append((0, "translation", hips))
    for node, path, values in tracks:
        values = np.broadcast_to(values, (len(times), values.shape[-1]))
        channels.append(pygltflib.AnimationChannel(
            sampler=len(samplers), target=pygltflib.AnimationChannelTarget(node=node, path=path)))
        samplers.append(pygltflib.AnimationSampler(
            input=time_accessor, output=b.accessor(values.astype(np.float32)), interpolation="LINEAR"))
    b.add("animations", pygltflib.Animation(name=name, samplers=samplers, channels=channels))


def _material(name, colour):
    return pygltflib.Material(name=name, pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=colour, metallicFactor=0.0, roughnessFactor=0.8))


def _translation(t):
    m = np.eye(4)
    m[:3, 3] = t
    return m


def write_sample_character(path=SAMPLE_PATH):
    """Write the sample character to ``path`` (atomically)."""
    write_atomic(path, build_sample_character())
    return Path(path)


if __name__ == "__main__":
    print(write_sample_character(sys.argv[1] if len(sys.argv) > 1 else SAMPLE_PATH))
