"""The procedural sample character: a deterministic, skinned, animated humanoid.

Seventeen joints; a torso, head, arms, legs and feet made of welded tubes (about 5,600
vertices) with smooth skin weights across every joint, so elbows, knees and hips fold;
arms hang beside the body and legs stand close, so parts really shadow each other.
Three clips: ``walk`` (1 s loop), ``wave`` (2 s) and ``crouch`` (2 s), LINEAR keys at
30 per second. Run ``python -m artprt.samples.sample_character OUT.glb`` (or
``artprt sample -o OUT.glb``) to write it; the committed ``sample_character.glb`` is this.
"""

import sys
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from ..exporter.gltf_import import vertex_normals
from ..format.atomic import write_atomic
from .gltf_builder import GltfBuilder

SAMPLE_PATH = Path(__file__).with_name("sample_character.glb")
KEYS_PER_SECOND = 30

# name, parent, offset from the parent in the rest (bind) pose, metres, +Y up, facing +Z
JOINTS = [
    ("hips", None, (0.0, 0.95, 0.0)),
    ("spine", "hips", (0.0, 0.15, 0.0)),
    ("chest", "spine", (0.0, 0.2, 0.0)),
    ("neck", "chest", (0.0, 0.22, 0.0)),
    ("head", "neck", (0.0, 0.1, 0.0)),
    ("upperarm.L", "chest", (0.2, 0.17, 0.0)),
    ("forearm.L", "upperarm.L", (0.04, -0.28, 0.0)),
    ("hand.L", "forearm.L", (0.02, -0.26, 0.0)),
    ("upperarm.R", "chest", (-0.2, 0.17, 0.0)),
    ("forearm.R", "upperarm.R", (-0.04, -0.28, 0.0)),
    ("hand.R", "forearm.R", (-0.02, -0.26, 0.0)),
    ("thigh.L", "hips", (0.09, -0.05, 0.0)),
    ("shin.L", "thigh.L", (0.0, -0.42, 0.0)),
    ("foot.L", "shin.L", (0.0, -0.42, 0.0)),
    ("thigh.R", "hips", (-0.09, -0.05, 0.0)),
    ("shin.R", "thigh.R", (0.0, -0.42, 0.0)),
    ("foot.R", "shin.R", (0.0, -0.42, 0.0)),
]
NAMES = [name for name, _, _ in JOINTS]


def joint_positions():
    """Rest-pose global position of every joint."""
    positions = {}
    for name, parent, offset in JOINTS:
        positions[name] = np.add(positions[parent] if parent else 0.0, offset)
    return positions


# -- geometry -----------------------------------------------------------------------------


def tube(points, radii, bones, rings, segments, depth=1.0):
    """A welded tube along a polyline with end caps, and its skin weights.

    ``points`` (n+1, 3) and ``radii`` (n+1,) describe n segments; segment k is bound to
    ``bones[k]``; weights blend smoothly across each interior point, so the tube folds.
    ``depth`` flattens the cross-section front to back. Returns positions, triangles,
    joint indices (V, 2) and weights (V, 2).
    """
    points, radii = np.asarray(points, float), np.asarray(radii, float)
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    s = np.linspace(0.0, arc[-1], rings)
    centre = np.stack([np.interp(s, arc, points[:, k]) for k in range(3)], axis=1)
    radius = np.interp(s, arc, radii)
    u = np.interp(s, arc, np.arange(len(points)))  # position in segment units
    axis = np.gradient(centre, axis=0)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    fallback = np.linalg.norm(side, axis=1) < 1e-6
    side[fallback] = np.cross(axis[fallback], [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    front = np.cross(side, axis)
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = (np.cos(angle)[None, :, None] * side[:, None] +
            depth * np.sin(angle)[None, :, None] * front[:, None])
    body = centre[:, None] + radius[:, None, None] * ring
    # Round the ends: pull the first and last rings in towards the poles.
    positions = np.vstack([body.reshape(-1, 3), centre[0] - axis[0] * radius[0] * 0.5,
                           centre[-1] + axis[-1] * radius[-1] * 0.5])
    body_u = np.repeat(u, segments)
    triangles = _tube_triangles(rings, segments)
    joints, weights = _chain_weights(np.concatenate([body_u, [u[0], u[-1]]]), bones)
    return positions, triangles, joints, weights


def _tube_triangles(rings, segments):
    r, k = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    a = r * segments + k
    b = r * segments + (k + 1) % segments
    c, d = a + segments, b + segments
    sides = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    bottom, top = rings * segments, rings * segments + 1
    k = np.arange(segments)
    last = (rings - 1) * segments
    caps_bottom = np.stack([np.full(segments, bottom), (k + 1) % segments, k], -1)
    caps_top = np.stack([np.full(segments, top), last + k, last + (k + 1) % segments], -1)
    return np.concatenate([sides, caps_bottom, caps_top])[:, ::-1].astype(np.uint32)  # outward


def _chain_weights(u, bones, blend=0.3):
    """Partition-of-unity weights over the bones of a chain at segment coordinate ``u``:
    a smoothstep ramp of half-width ``blend`` segments at every interior point."""
    n = len(bones)
    ramps = [_smoothstep((u - k + blend) / (2 * blend)) for k in range(1, n)]
    ones, zeros = np.ones_like(u), np.zeros_like(u)
    raw = np.stack([(ramps[b - 1] if b else ones) - (ramps[b] if b < n - 1 else zeros)
                    for b in range(n)], axis=1)
    order = np.argsort(-raw, axis=1, kind="stable")[:, :2]
    weights = np.take_along_axis(raw, order, axis=1)
    weights /= weights.sum(axis=1, keepdims=True)
    return np.asarray(bones)[order], weights


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def sphere(centre, radius, rings, segments, bone):
    """A welded UV sphere bound rigidly to one bone."""
    theta = np.linspace(0.0, np.pi, rings + 2)[1:-1]
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    positions = np.vstack([body, [[0, 1, 0]], [[0, -1, 0]]]) * radius + centre
    triangles = _tube_triangles(rings, segments)[:, ::-1]  # latitude runs downwards
    count = len(positions)
    return positions, triangles, np.full((count, 2), bone), np.tile([1.0, 0.0], (count, 1))


def body_parts():
    """(name, material, positions, triangles, joints, weights) of each part."""
    j, at = NAMES.index, joint_positions()
    parts = [("torso", 0) + tube(
        [at["hips"] - (0, 0.08, 0), at["spine"], at["chest"], at["neck"], at["head"]],
        [0.15, 0.13, 0.17, 0.07, 0.06], [j("hips"), j("spine"), j("chest"), j("neck")],
        rings=48, segments=32, depth=0.7)]
    parts.append(("head", 1) + sphere(at["head"] + (0, 0.11, 0.01), 0.12, 20, 32, j("head")))
    for side in "LR":
        arm = [at[f"upperarm.{side}"], at[f"forearm.{side}"], at[f"hand.{side}"],
               at[f"hand.{side}"] + (0, -0.12, 0.0)]
        parts.append((f"arm.{side}", 0) + tube(
            arm, [0.055, 0.045, 0.035, 0.03],
            [j(f"upperarm.{side}"), j(f"forearm.{side}"), j(f"hand.{side}")], rings=40, segments=16))
        leg = [at[f"thigh.{side}"] + (0, 0.06, 0), at[f"shin.{side}"], at[f"foot.{side}"]]
        parts.append((f"leg.{side}", 0) + tube(
            leg, [0.085, 0.06, 0.045], [j(f"thigh.{side}"), j(f"shin.{side}")], rings=44, segments=20))
        foot = [at[f"foot.{side}"] - (0, 0.04, 0.03), at[f"foot.{side}"] + (0, -0.06, 0.16)]
        parts.append((f"foot.{side}", 1) + tube(
            foot, [0.045, 0.035], [j(f"foot.{side}")], rings=12, segments=12, depth=0.6))
    return parts


# -- animation ------------------------------------------------------------------------


def clips():
    """{clip name: (times, {joint: rotations (K, 4)}, hips translations (K, 3))}."""
    return {"walk": _walk(), "wave": _wave(), "crouch": _crouch()}


def _euler(x=0.0, z=0.0, y=0.0):
    """Quaternions (K, 4) from per-key angles in degrees about X, Z, then Y."""
    x, y, z = np.broadcast_arrays(np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(z))
    return Rotation.from_euler("XZY", np.stack([x, z, y], -1), degrees=True).as_quat()


def _times(duration):
    return np.linspace(0.0, duration, int(round(duration * KEYS_PER_SECOND)) + 1)


def _walk():
    t = _times(1.0)
    w = 2 * np.pi * t
    swing, knee = 28 * np.sin(w), 25 * (1 - np.cos(w))
    rotations = {
        "thigh.L": _euler(x=-swing), "thigh.R": _euler(x=swing),
        "shin.L": _euler(x=np.maximum(0, knee * np.sin(w + 1.2)) + 5),
        "shin.R": _euler(x=np.maximum(0, knee * np.sin(w + 1.2 + np.pi)) + 5),
        "upperarm.L": _euler(x=0.8 * swing, z=8), "upperarm.R": _euler(x=-0.8 * swing, z=-8),
        "forearm.L": _euler(x=-20 - 10 * np.sin(w)), "forearm.R": _euler(x=-20 + 10 * np.sin(w)),
        "spine": _euler(y=6 * np.sin(w)), "chest": _euler(y=-8 * np.sin(w)),
    }
    hips = np.stack([np.zeros_like(t), 0.95 + 0.02 * np.cos(2 * w), np.zeros_like(t)], -1)
    return t, rotations, hips


def _wave():
    t = _times(2.0)
    raise_arm = 150 * _smoothstep(t / 0.5) * (1 - _smoothstep((t - 1.5) / 0.5))
    wave = 30 * np.sin(2 * np.pi * 2 * t) * _smoothstep((t - 0.4) / 0.2) * (1 - _smoothstep((t - 1.4) / 0.2))
    rotations = {
        "upperarm.R": _euler(z=-raise_arm, x=-10 * raise_arm / 150),
        "forearm.R": _euler(z=-wave - 20 * raise_arm / 150),
        "hand.R": _euler(z=-0.5 * wave),
        "chest": _euler(z=4 * raise_arm / 150), "head": _euler(y=-15 * raise_arm / 150),
        "upperarm.L": _euler(z=5),
    }
    hips = np.tile([0.0, 0.95, 0.0], (len(t), 1))
    return t, rotations, hips


def _crouch():
    t = _times(2.0)
    depth = np.sin(np.pi * t / 2.0) ** 2  # 0 → 1 → 0
    rotations = {
        "thigh.L": _euler(x=-95 * depth, z=-10 * depth), "thigh.R": _euler(x=-95 * depth, z=10 * depth),
        "shin.L": _euler(x=125 * depth), "shin.R": _euler(x=125 * depth),
        "foot.L": _euler(x=-30 * depth), "foot.R": _euler(x=-30 * depth),
        "spine": _euler(x=25 * depth), "chest": _euler(x=15 * depth), "head": _euler(x=-25 * depth),
        "upperarm.L": _euler(x=-50 * depth, z=5), "upperarm.R": _euler(x=-50 * depth, z=-5),
        "forearm.L": _euler(x=-40 * depth), "forearm.R": _euler(x=-40 * depth),
    }
    hips = np.stack([np.zeros_like(t), 0.95 - 0.36 * depth, -0.12 * depth], -1)
    return t, rotations, hips


# -- the file ---------------------------------------------------------------------------


def build_sample_character():
    """The sample character as GLB bytes (identical bytes on every run)."""
    b = GltfBuilder()
    g = b.gltf
    at = joint_positions()
    for name, parent, offset in JOINTS:
        b.add("nodes", pygltflib.Node(name=name, translation=[float(x) for x in offset]))
    for k, (name, parent, _) in enumerate(JOINTS):
        if parent:
            g.nodes[NAMES.index(parent)].children.append(k)
    inverse_binds = np.array([np.linalg.inv(_translation(at[n])) for n in NAMES], dtype=np.float32)
    skin = b.add("skins", pygltflib.Skin(joints=list(range(len(NAMES))), skeleton=0,
                                         inverseBindMatrices=b.accessor(inverse_binds)))
    b.add("materials", _material("skin", [0.8, 0.62, 0.5, 1.0]))
    b.add("materials", _material("cloth", [0.25, 0.35, 0.6, 1.0]))
    primitives = []
    for name, material, positions, triangles, joints, weights in body_parts():
        primitives.append(pygltflib.Primitive(
            attributes=pygltflib.Attributes(
                POSITION=b.accessor(positions.astype(np.float32), target=pygltflib.ARRAY_BUFFER, bounds=True),
                NORMAL=b.accessor(_unit(vertex_normals(positions, triangles.astype(np.int64))),
                                  target=pygltflib.ARRAY_BUFFER),
                JOINTS_0=b.accessor(_pad4(joints).astype(np.uint16), target=pygltflib.ARRAY_BUFFER),
                WEIGHTS_0=b.accessor(_pad4(weights).astype(np.float32), target=pygltflib.ARRAY_BUFFER)),
            indices=b.accessor(triangles.reshape(-1, 1), target=pygltflib.ELEMENT_ARRAY_BUFFER),
            material=material))
    mesh = b.add("meshes", pygltflib.Mesh(name="body", primitives=primitives))
    body = b.add("nodes", pygltflib.Node(name="body", mesh=mesh, skin=skin))
    b.add("scenes", pygltflib.Scene(nodes=[0, body]))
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


def _unit(v):
    return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)


def _pad4(a):
    return np.pad(a, ((0, 0), (0, 4 - a.shape[1])))


def write_sample_character(path=SAMPLE_PATH):
    """Write the sample character to ``path`` (atomically)."""
    write_atomic(path, build_sample_character())
    return Path(path)


if __name__ == "__main__":
    print(write_sample_character(sys.argv[1] if len(sys.argv) > 1 else SAMPLE_PATH))
