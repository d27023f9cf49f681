"""A character loaded from a .prt asset: skeleton, skinned mesh, clips and transfer model,
with no glTF in sight; ``evaluate`` turns a pose and a light into a shaded frame."""

from dataclasses import dataclass
from math import isfinite, isqrt, pi

import numpy as np

from ..format import read_asset
from ..format.quantize import skin_weights
from .clips import CUBICSPLINE, PATHS, Channel, Clip
from .features import PoseFeatures
from .joint_frames import JointLighting, character_to_joint
from .rig import Rig
from .skeleton import Pose, Skeleton
from .sh import ShRotation, rotate_sh
from .skinning import SkinnedMesh
from .transfer_model import model_from_tensors
from .transforms import quat_normalize, quat_slerp

UNIT_QUATERNION = 1e-3  # how far from 1 the squared length of a pose's quaternion may be


@dataclass
class Frame:
    """What :meth:`Character.evaluate` fills, owned by the caller and reused every frame.

    ``positions``, ``normals`` ``(V, 3)`` float32, scene space; ``radiance`` ``(V, 3)``
    float32, outgoing RGB radiance albedo/π · T·L with albedo the material's base colour
    factor (a renderer multiplies in the base colour texture per pixel), stored
    channel-planar (``radiance.T`` is contiguous) because that is the fast product;
    ``character_frame`` ``(4, 4)`` character → scene; ``lighting`` ``(C, 3)`` float32,
    the light turned into the character frame; ``weights`` ``(K, 3)`` float32, pose and
    lighting folded per vertex component (``(B·K, 3)``, K per block, for a model of
    vertex blocks): what a GPU needs, beside the vertex basis.
    """

    positions: np.ndarray
    normals: np.ndarray
    radiance: np.ndarray
    character_frame: np.ndarray
    lighting: np.ndarray
    weights: np.ndarray = None


class Character:
    """``Character.load(path)``; ``clips[name].sample(t)`` gives a pose, ``evaluate(pose,
    lighting, out=frame)`` its skinned, shaded :class:`Frame` and ``transfer(pose)`` its
    per-vertex SH transfer in the character frame. ``texcoords`` ``(V, 2)`` and
    ``material_index`` ``(V,)`` are there for renderers (None when the asset has none)."""

    def __init__(self, rig, clips, features, model, metadata, albedo=None, texcoords=None, material_index=None):
        self.rig, self.clips, self.features, self.model, self.metadata = rig, clips, features, model, metadata
        self.texcoords, self.material_index = texcoords, material_index
        self._features = None if features is None else np.empty(features.count)
        self._squares, self._rotation_lengths = np.empty((rig.skeleton.node_count, 4)), np.empty(rig.skeleton.node_count)
        self.albedo = (np.ones((rig.mesh.vertex_count, 3), np.float32) if albedo is None
                       else np.ascontiguousarray(albedo, dtype=np.float32))
        # albedo / π, what transfer · light is multiplied by; channel-planar, as frames are
        self.albedo_over_pi = np.ascontiguousarray((self.albedo / np.float32(pi)).T).T
        self._rotation = ShRotation(self.sh_order)
        frames = None if model is None else model.frames
        self._joint_lighting = None if frames is None else JointLighting(frames, self.sh_order, rig.mesh.palette_size)
        self._world_lighting = np.zeros((self.sh_order ** 2, 3))
        v, c = rig.mesh.vertex_count, self.sh_order ** 2
        self.frame_shapes = {"positions": (v, 3), "normals": (v, 3), "radiance": (v, 3), "character_frame": (4, 4),
                             "lighting": (c, 3), "weights": None if model is None else model.weight_shape}

    @classmethod
    def load(cls, path):
        asset = read_asset(path, verify=True)
        doc = asset.metadata
        skeleton = _skeleton(asset, doc["skeleton"]["names"])
        rig = Rig(skeleton, _mesh(asset))
        clips = {clip.name: clip for clip in clips_from_asset(asset, skeleton.rest)}
        model = model_from_tensors(asset.tensors)
        features = None if model is None else PoseFeatures(skeleton, doc["pose_features"]["kind"])
        optional = {name: asset[f"mesh/{name}"] if f"mesh/{name}" in asset else None
                    for name in ("texcoords", "material_index")}
        return cls(rig, clips, features, model, doc, vertex_albedo(asset), **optional)

    @property
    def skeleton(self):
        return self.rig.skeleton

    @property
    def mesh(self):
        return self.rig.mesh

    @property
    def sh_order(self):
        """The SH order of the model (4, the project's default, for an asset without one)."""
        return self.metadata.get("sh", {}).get("order", 4)

    @property
    def name(self):
        return self.metadata.get("source", {}).get("file", "this asset")

    def rest_pose(self):
        return self.skeleton.rest_pose()

    def pose(self, rotations=None, translations=None, scales=None, base=None, out=None):
        """A pose from joint values coming from anywhere (IK, ragdoll, a blend): ``base``
        (default the rest pose) with the given entries replaced. Each argument is a dict
        ``{node name or index: value}`` or a full ``(N, 4)`` / ``(N, 3)`` array;
        rotations are unit quaternions x, y, z, w (normalized here)."""
        pose = self.rest_pose() if out is None else out
        pose.assign(self.skeleton.rest if base is None else base)
        for path, values, width in (("rotation", rotations, 4), ("translation", translations, 3),
                                    ("scale", scales, 3)):
            if values is not None:
                self._set_pose_values(getattr(pose, path), path, values, width)
        quat_normalize(pose.rotation, out=pose.rotation)
        self.check_pose(pose)
        return pose

    def _set_pose_values(self, target, path, values, width):
        if not isinstance(values, dict):
            values = np.asarray(values, dtype=np.float64)
            if values.shape != target.shape:
                raise ValueError(f"{path}s must have shape {target.shape}, got {values.shape}")
            target[...] = values
            return
        for key, value in values.items():
            node = self.node_index(key)
            value = np.asarray(value, dtype=np.float64)
            if value.shape != (width,):
                raise ValueError(f"{path} of {key!r} must have {width} numbers, got shape {value.shape}")
            target[node] = value

    def node_index(self, key):
        """The skeleton index of a node name or index, or a ValueError naming it."""
        names = self.skeleton.names
        if isinstance(key, (int, np.integer)) and 0 <= key < len(names):
            return int(key)
        if isinstance(key, str) and key in names:
            return names.index(key)
        raise ValueError(f"{self.name}: no skeleton node {key!r} (nodes: {len(names)})")

    def check_pose(self, pose):
        """A ValueError saying what is wrong with ``pose`` for this skeleton, if anything.

        Every frame checks its pose, so the common case costs a few reductions: finite
        bounds and quaternion lengths within 10⁻³ of one pass; anything else is looked
        at value by value."""
        n = self.skeleton.node_count
        if not isinstance(pose, Pose):
            raise ValueError(f"pose must be a runtime Pose, got {type(pose).__name__}")
        for path, width in (("translation", 3), ("rotation", 4), ("scale", 3)):
            values = getattr(pose, path)
            if getattr(values, "shape", None) != (n, width):
                raise ValueError(f"pose.{path} must have shape ({n}, {width}) (one row per skeleton node), "
                                 f"got {getattr(values, 'shape', type(values).__name__)}")
        np.multiply(pose.rotation, pose.rotation, out=self._squares)
        lengths = np.add.reduce(self._squares, axis=1, out=self._rotation_lengths)
        shortest, longest = lengths.min(initial=1.0), lengths.max(initial=1.0)
        bounds = (pose.translation.min(initial=0.0), pose.translation.max(initial=0.0),
                  pose.scale.min(initial=0.0), pose.scale.max(initial=0.0), shortest, longest)
        if not (all(map(isfinite, bounds)) and 1.0 - UNIT_QUATERNION <= shortest and longest <= 1.0 + UNIT_QUATERNION):
            self._check_pose_values(pose)

    def _check_pose_values(self, pose):
        for path in ("translation", "rotation", "scale"):
            if not np.isfinite(getattr(pose, path)).all():
                raise ValueError(f"pose.{path} has a value that is not finite")
        length = np.einsum("ij,ij->i", pose.rotation, pose.rotation)
        if np.abs(length - 1.0).max(initial=0.0) > UNIT_QUATERNION:
            raise ValueError(f"pose.rotation of node {int(np.abs(length - 1.0).argmax())} is not a unit quaternion")

    def new_frame(self):
        """A :class:`Frame` for :meth:`evaluate` (allocate once, reuse every frame)."""
        arrays = {name: None if shape is None else np.zeros(shape, np.float32)
                  for name, shape in self.frame_shapes.items()}
        arrays["character_frame"] = np.eye(4)
        arrays["radiance"] = np.zeros(self.frame_shapes["radiance"][::-1], np.float32).T  # channel-planar
        return Frame(**arrays)

    def evaluate(self, pose, lighting, out=None):
        """Skin ``pose`` and shade it under world-frame RGB SH ``lighting`` (a Lighting or
        an ``(n², 3)`` array; other orders are truncated or zero-padded) into ``out``.

        The light is turned into the character frame, then folded with the pose into
        one RGB weight per vertex component before it is expanded over the vertices.
        """
        self._require_model()
        frame = self.new_frame() if out is None else out
        self._check_frame(frame)
        self.check_pose(pose)
        self._set_world_lighting(lighting)
        self.rig.pose(pose, frame.positions, frame.normals, out_frame=frame.character_frame)
        features = self.pose_features(pose)
        self.model.irradiance(features, self._lighting(frame), out=frame.radiance)
        frame.weights[...] = self.model.weights
        np.multiply(frame.radiance, self.albedo_over_pi, out=frame.radiance)
        return frame

    def _lighting(self, frame):
        """The light the model takes: in the character frame (which ``frame.lighting``
        receives either way), or in each block's joint frame."""
        if self._joint_lighting is None:
            # L_char(ω) = L_world(Rω): the world light turned by Rᵀ
            return self._rotation.rotate(self._world_lighting, frame.character_frame[:3, :3].T, out=frame.lighting)
        return self._joint_lighting.update(self.rig.joint_matrices, frame.character_frame, self._world_lighting,
                                           frame.lighting)

    def _set_world_lighting(self, lighting):
        coefficients = getattr(lighting, "coefficients", lighting)
        shape = getattr(coefficients, "shape", None)
        if (shape is None or len(shape) != 2 or shape[1] != 3 or shape[0] < 1
                or isqrt(shape[0]) ** 2 != shape[0]):
            raise ValueError(f"lighting must be a Lighting or RGB SH coefficients of shape (n², 3), got {shape}")
        count = min(shape[0], len(self._world_lighting))
        self._world_lighting[:count] = coefficients[:count]
        self._world_lighting[count:] = 0.0
        if not (isfinite(self._world_lighting.min()) and isfinite(self._world_lighting.max())):
            raise ValueError("lighting has a coefficient that is not finite")

    def _check_frame(self, frame):
        for name, shape in self.frame_shapes.items():
            got = getattr(getattr(frame, name, None), "shape", None)
            if got != shape:
                raise ValueError(f"frame.{name} must have shape {shape} for {self.name}, got {got} "
                                 "(make frames with character.new_frame())")

    def _require_model(self):
        if self.model is None:
            raise ValueError(f"{self.name} has no transfer model")

    def pose_features(self, pose):
        return self.features.compute(pose, out=self._features)

    def transfer(self, pose, out=None):
        """Transfer ``(V, n²)`` float32 of ``pose``, in the character frame and vertex order."""
        self._require_model()
        transfer = self.model.evaluate(self.pose_features(pose), out=out)
        if self.model.frames is None:
            return transfer
        to_character = character_to_joint(self.rig, pose).transpose(0, 2, 1)[self.model.vertex_frames()]
        transfer[...] = rotate_sh(transfer, to_character, self.sh_order)  # vertex by vertex: not a per-frame path
        return transfer


def blend_poses(a, b, weight, out=None):
    """The pose ``weight`` of the way from ``a`` to ``b``: rotations slerped, translations
    and scales interpolated linearly (blending two clips, or a clip into a ragdoll).
    ``out`` may be ``a`` but not ``b``."""
    if out is b:
        raise ValueError("blend_poses writes out before it has read b: pass out=a or a third pose")
    out = a.copy() if out is None else out
    quat_slerp(a.rotation, b.rotation, np.full(len(a.rotation), float(weight)), out=out.rotation)
    np.multiply(a.translation, 1.0 - weight, out=out.translation)
    out.translation += weight * b.translation
    np.multiply(a.scale, 1.0 - weight, out=out.scale)
    out.scale += weight * b.scale
    return out


def vertex_albedo(asset):
    """Linear RGB base colour factor ``(V, 3)`` of each vertex's material (1 where none)."""
    count = len(asset["mesh/positions"])
    if "mesh/base_color_factor" not in asset or "mesh/material_index" not in asset:
        return np.ones((count, 3), np.float32)
    factors = np.vstack([asset["mesh/base_color_factor"][:, :3], np.ones((1, 3), np.float32)])
    return factors[asset["mesh/material_index"]]  # index −1 picks the last row: the default white


def _skeleton(asset, names):
    rest = Pose(asset["skeleton/rest_translation"].astype(np.float64),
                asset["skeleton/rest_rotation"].astype(np.float64),
                asset["skeleton/rest_scale"].astype(np.float64))
    node_ids = asset["skeleton/node_ids"] if "skeleton/node_ids" in asset else np.arange(len(names))
    return Skeleton(list(names), asset["skeleton/parents"].astype(np.int64), rest,
                    asset["skeleton/joints"].astype(np.int64), np.asarray(node_ids, dtype=np.int64))


def _mesh(asset):
    return SkinnedMesh(asset["mesh/positions"], asset["mesh/normals"], asset["mesh/triangles"],
                       asset["skin/joints"], skin_weights(asset["skin/weights"]), asset["skin/palette_nodes"],
                       asset["skin/inverse_binds"])


def clips_from_asset(asset, rest):
    """The runtime clips of an asset's ``clips/`` tensors (those it stores)."""
    return [_clip(asset, i, entry["name"], rest) for i, entry in enumerate(asset.metadata.get("animation", []))
            if any(name.startswith(f"clips/{i}/") for name in asset.tensors)]


def _clip(asset, index, name, rest):
    channels = []
    for path in PATHS:
        prefix = f"clips/{index}/{path}"
        if f"{prefix}/nodes" not in asset:
            continue
        offsets = asset[f"{prefix}/key_offsets"]
        tangents = f"{prefix}/in_tangents" in asset
        for c, (node, kind) in enumerate(zip(asset[f"{prefix}/nodes"], asset[f"{prefix}/interpolation"])):
            keys = slice(int(offsets[c]), int(offsets[c + 1]))
            cubic = tangents and kind == CUBICSPLINE
            channels.append(Channel(int(node), path, int(kind), asset[f"{prefix}/times"][keys],
                                    asset[f"{prefix}/values"][keys],
                                    asset[f"{prefix}/in_tangents"][keys] if cubic else None,
                                    asset[f"{prefix}/out_tangents"][keys] if cubic else None))
    return Clip(name, channels, rest)
