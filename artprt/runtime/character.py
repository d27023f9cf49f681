"""A character loaded from a .prt asset: skeleton, skinned mesh, clips and transfer model,
with no glTF in sight; its frame stages turn the poses and lights of any number of
instances into palettes, block weights and shaded vertices."""

from math import isfinite, isqrt, pi

from pathlib import Path

import numpy as np

from ..format import read_asset
from ..format.container import file_sha256
from ..format.codec import mesh_arrays, renderer_arrays
from .clips import Clip, ClipSet, clips_from_tensors
from .features import PoseFeatures
from .instances import Instances
from .joint_frames import JointLighting, character_to_joint
from .skeleton import Pose, skeleton_from_tensors
from .sh import rotate_sh
from .skinning import SkinnedMesh
from .transfer_model import model_from_tensors
from .transforms import quat_normalize, quat_slerp

UNIT_QUATERNION = 1e-3  # how far from 1 the squared length of a pose's quaternion may be


class Character:
    """A character's immutable data, loaded once and shared by threads and instances:
    ``skeleton``, ``mesh``, ``clips`` (name → :class:`Clip`), the pose ``features``, the
    transfer ``model`` and the asset's ``metadata``; ``albedo`` ``(V, 3)``, and
    ``texcoords`` ``(V, 2)`` and ``material_index`` ``(V,)`` for renderers (None when
    the asset has none).

    Everything that changes per frame lives in :class:`Instances`
    (``new_instances(count)``). A frame is a sequence of stages, each reading some of
    the instances' arrays and writing others, for every instance in the same numpy
    calls:

    ``sample`` (poses) → ``joint_matrices`` (global matrices, palette, character
    frames) → ``pose_features`` → ``light`` (each block's light in its frame) →
    ``block_weights`` → on the CPU only: ``skin`` (positions, normals) and ``shade``
    (radiance), which need nothing of each other. :meth:`evaluate` runs every stage but
    ``sample`` after checking their inputs; :meth:`evaluate_weights` stops at the block
    weights, which with the palette are all that a vertex shader needs. ``transfer(pose)`` gives the per-vertex SH transfer
    itself, for analysis.
    """

    def __init__(self, skeleton, mesh, clips, features, model, metadata, albedo=None, texcoords=None,
                 material_index=None):
        self.skeleton, self.mesh, self.clips, self.features, self.model = skeleton, mesh, clips, features, model
        self.metadata, self.texcoords, self.material_index = metadata, texcoords, material_index
        self.albedo = (np.ones((mesh.vertex_count, 3), np.float32) if albedo is None
                       else np.ascontiguousarray(albedo, dtype=np.float32))
        self.albedo_over_pi = self.albedo / np.float32(pi)  # what transfer · light is multiplied by
        self.clip_set = ClipSet(clips.values(), skeleton.rest)
        self.joint_lighting = None if model is None else JointLighting(model.frames, self.sh_order,
                                                                       mesh.palette_size)

    @classmethod
    def load(cls, path):
        asset = read_asset(path, verify=True)
        doc = asset.metadata
        skeleton = skeleton_from_tensors(asset.tensors, doc["skeleton"]["names"])
        clips = {clip.name: clip for clip in clips_from_tensors(asset.tensors, doc, skeleton.rest)}
        model = model_from_tensors(asset.tensors)
        features = None if model is None else PoseFeatures(skeleton, doc["pose_features"]["kind"])
        return cls(skeleton, SkinnedMesh(**mesh_arrays(asset.tensors)), clips, features, model, doc,
                   **renderer_arrays(asset.tensors))

    @property
    def sh_order(self):
        """The SH order of the model (4, the project's default, for an asset without one)."""
        return self.metadata.get("sh", {}).get("order", 4)

    @property
    def name(self):
        return self.metadata.get("source", {}).get("file", "this asset")

    def new_instances(self, count=1):
        """The per-instance state of ``count`` instances (allocate once, reuse every frame)."""
        return Instances(self, count)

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

    def clip(self, name):
        """The clip called ``name``; the error lists the clips there are."""
        if name in self.clips:
            return self.clips[name]
        raise ValueError(f"{self.name}: no clip named {name!r} (clips: {', '.join(self.clips) or 'none'})")

    def node_index(self, key):
        """The skeleton index of a node name or index, or a ValueError naming it."""
        names = self.skeleton.names
        if isinstance(key, (int, np.integer)) and 0 <= key < len(names):
            return int(key)
        if isinstance(key, str) and key in names:
            return names.index(key)
        raise ValueError(f"{self.name}: no skeleton node {key!r} (nodes: {len(names)})")

    def check_pose(self, pose):
        """A ValueError saying what is wrong with ``pose`` (one, or stacked ``(I, N, ·)``)
        for this skeleton, if anything.

        Every frame checks its poses, so the common case costs a few reductions: finite
        bounds and quaternion lengths within 10⁻³ of one pass; anything else is looked
        at value by value."""
        n = self.skeleton.node_count
        if not isinstance(pose, Pose):
            raise ValueError(f"pose must be a runtime Pose, got {type(pose).__name__}")
        stack = getattr(pose.rotation, "shape", (None,))[:-2]
        for path, width in (("translation", 3), ("rotation", 4), ("scale", 3)):
            values = getattr(pose, path)
            if getattr(values, "shape", None) != stack + (n, width):
                raise ValueError(f"pose.{path} must have shape {stack + (n, width)} (one row per skeleton node), "
                                 f"got {getattr(values, 'shape', type(values).__name__)}")
        lengths = np.einsum("...i,...i->...", pose.rotation, pose.rotation)
        shortest, longest = lengths.min(initial=1.0), lengths.max(initial=1.0)
        bounds = (pose.translation.min(initial=0.0), pose.translation.max(initial=0.0),
                  pose.scale.min(initial=0.0), pose.scale.max(initial=0.0), shortest, longest)
        if not (all(map(isfinite, bounds)) and 1.0 - UNIT_QUATERNION <= shortest and longest <= 1.0 + UNIT_QUATERNION):
            self._check_pose_values(pose)

    def _check_pose_values(self, pose):
        for path in ("translation", "rotation", "scale"):
            if not np.isfinite(getattr(pose, path)).all():
                raise ValueError(f"pose.{path} has a value that is not finite")
        length = np.abs(np.einsum("...i,...i->...", pose.rotation, pose.rotation) - 1.0)
        if length.max(initial=0.0) > UNIT_QUATERNION:
            *instance, node = np.unravel_index(int(length.argmax()), length.shape)
            where = f" of instance {int(instance[0])}" if instance else ""
            raise ValueError(f"pose.rotation of node {int(node)}{where} is not a unit quaternion")

    # the frame's stages --------------------------------------------------------------

    def sample(self, instances, clips, times):
        """Stage 1, poses: ``instances.poses[i]`` = ``clips[i]`` at ``times[i]`` seconds.
        ``clips``: a clip or clip name for every instance, or one per instance (names,
        clips, or indices into ``clips``); ``times``: one time or one per instance. Every
        clip is sampled in the same numpy calls (:class:`~artprt.runtime.clips.ClipSet`)."""
        instances.check_owner(self)  # the clip plan it keeps is this character's
        ids = self._clip_ids(clips, instances.count)
        times = np.asarray(times, dtype=np.float64)
        if times.shape not in ((), (instances.count,)):
            raise ValueError(f"give one time for every instance or one per instance ({instances.count}), "
                             f"got shape {times.shape}")
        times = np.broadcast_to(times, (instances.count,))
        if not np.isfinite(times).all():
            raise ValueError("clip times must be finite")
        if instances.clip_ids is None or not np.array_equal(ids, instances.clip_ids):
            instances.clip_ids, instances.clip_plan = ids, self.clip_set.plan(ids)
        return self.clip_set.sample(instances.clip_plan, times, instances.poses)

    def _clip_ids(self, clips, count):
        """Each instance's index into ``clip_set`` for one clip (name, Clip or index) for
        every instance, or one per instance."""
        chosen = [clips] * count if isinstance(clips, (str, Clip, int, np.integer)) else list(clips)
        if len(chosen) != count:
            raise ValueError(f"give one clip for every instance or one per instance ({count}), got {len(chosen)}")
        return np.array([self._clip_index(clip) for clip in chosen], dtype=np.intp)

    def _clip_index(self, clip):
        if isinstance(clip, (int, np.integer)):
            if not 0 <= clip < len(self.clip_set.clips):
                raise ValueError(f"clip index {clip} is not below the clip count {len(self.clip_set.clips)}")
            return int(clip)
        if isinstance(clip, str):
            if clip not in self.clips:
                raise ValueError(f"{self.name}: no clip {clip!r} (clips: {', '.join(self.clips) or 'none'})")
            clip = self.clips[clip]
        return self.clip_set.clip_index(clip)

    def joint_matrices(self, instances):
        """Stage 2: ``poses`` and ``placements`` → ``global_matrices``, ``palette`` (joint
        matrices) and ``character_frames`` (the root joint's rotation and translation)."""
        self.skeleton.global_matrices(instances.poses, out=instances.global_matrices,
                                      scratch=instances.local_matrices, placements=instances.placements)
        self.mesh.palette_matrices(instances.global_matrices, out=instances.palette)
        root = instances.global_matrices[:, self.skeleton.root_joint]
        for part, matrix, frame in zip(instances.rigid_parts, root, instances.character_frames):
            part.update(matrix, frame)
        return instances.palette

    def pose_features(self, instances):
        """Stage 3: ``poses`` → ``features``, what the transfer model is a linear function of."""
        self._require_model()
        return self.features.compute(instances.poses, out=instances.features, work=instances.feature_work)

    def light(self, instances, lighting):
        """Stage 4: world-frame RGB SH ``lighting`` (a Lighting or ``(n², 3)`` array for
        every instance, or ``(I, n², 3)`` / a list of Lightings, one per instance; other
        orders are truncated or zero-padded) into ``world_lights``, then with ``palette``
        and ``character_frames`` → ``block_lights``, each block's light in its joint's
        frame (or the character frame), and ``character_lights``."""
        self._require_model()
        self._set_world_lights(instances, lighting)
        return self.joint_lighting.update(instances.palette, instances.character_frames, instances.world_lights,
                                          instances.block_lights, instances.character_lights,
                                          instances.lighting_work)

    def block_weights(self, instances):
        """Stage 5: ``features`` and ``block_lights`` → ``weights``, pose and light folded
        into K RGB weights per block."""
        self._require_model()
        return self.model.fold(instances.features, instances.block_lights, instances.weights, instances.model_work)

    def skin(self, instances):
        """Stage 6 (CPU path): ``palette`` → ``positions`` and ``normals`` in scene space."""
        return self.mesh.skin(instances.palette, instances.positions, instances.normals, instances.skinning)

    def shade(self, instances):
        """Stage 7 (CPU path): ``weights`` → ``radiance`` = albedo/π · Σ_k B[v, k] W[b_v, k]."""
        self._require_model()
        rows = instances.radiance.transpose(1, 0, 2)  # (V, I, 3), contiguous
        self.model.radiance(instances.weights, rows, instances.model_work)
        flat = rows.reshape(len(rows), -1)
        np.multiply(flat, instances.albedo_rows, out=flat)
        return instances.radiance

    def evaluate_weights(self, instances, lighting):
        """Check the inputs, then stages 2–5: the palette and the block weights of every
        instance, what the GPU path uploads (no vertex work on the CPU)."""
        self._require_model()
        instances.check(self)
        self.joint_matrices(instances)
        self.pose_features(instances)
        self.light(instances, lighting)
        return self.block_weights(instances)

    def evaluate(self, instances, lighting):
        """Check the inputs, then stages 2–7: every instance skinned and shaded under its
        light (``instances.positions``, ``normals``, ``radiance``)."""
        self.evaluate_weights(instances, lighting)
        self.skin(instances)
        self.shade(instances)
        return instances

    def _set_world_lights(self, instances, lighting):
        coefficients = _coefficients(lighting)
        shape = getattr(coefficients, "shape", None)
        if (shape is None or len(shape) not in (2, 3) or shape[-1] != 3 or shape[-2] < 1
                or isqrt(shape[-2]) ** 2 != shape[-2] or (len(shape) == 3 and shape[0] != instances.count)):
            raise ValueError(f"lighting must be a Lighting or RGB SH coefficients of shape (n², 3), or "
                             f"({instances.count}, n², 3) for one per instance, got {shape}")
        world = instances.world_lights
        count = min(shape[-2], world.shape[1])
        world[:, :count] = coefficients[..., :count, :]
        world[:, count:] = 0.0
        if not (isfinite(world.min()) and isfinite(world.max())):
            raise ValueError("lighting has a coefficient that is not finite")

    def _require_model(self):
        if self.model is None:
            raise ValueError(f"{self.name} has no transfer model")

    def transfer(self, pose, out=None):
        """Transfer ``(V, n²)`` float32 of ``pose``, in the character frame and vertex
        order (an analysis call: it allocates)."""
        self._require_model()
        self.check_pose(pose)
        transfer = self.model.evaluate(self.features.compute(pose), out=out)
        if self.model.frames is None:
            return transfer
        to_character = character_to_joint(self.skeleton, self.mesh, pose).transpose(0, 2, 1)
        transfer[...] = rotate_sh(transfer, to_character[self.model.vertex_frames()], self.sh_order)
        return transfer


def _coefficients(lighting):
    """The SH array of a Lighting, an array, or a list of Lightings (stacked)."""
    if isinstance(lighting, (list, tuple)) and lighting and hasattr(lighting[0], "coefficients"):
        return np.stack([light.coefficients for light in lighting])
    return getattr(lighting, "coefficients", lighting)


def blend_poses(a, b, weight, out=None):
    """The pose ``weight`` of the way from ``a`` to ``b``: rotations slerped, translations
    and scales interpolated linearly (blending two clips, or a clip into a ragdoll).
    ``out`` may be ``a`` but not ``b``."""
    if out is b:
        raise ValueError("blend_poses writes out before it has read b: pass out=a or a third pose")
    out = a.copy() if out is None else out
    quat_slerp(a.rotation, b.rotation, np.full(a.rotation.shape[:-1], float(weight)), out=out.rotation)
    np.multiply(a.translation, 1.0 - weight, out=out.translation)
    out.translation += weight * b.translation
    np.multiply(a.scale, 1.0 - weight, out=out.scale)
    out.scale += weight * b.scale
    return out


def open_exported(source, asset, error=ValueError):
    """The runtime character of ``asset``, which must hold a model and have been exported
    from the glTF ``source`` (checked by its SHA-256); ``error`` is raised, with one
    line naming the file, when it is not."""
    try:
        character = Character.load(asset)
    except (OSError, ValueError) as exc:
        message = str(exc)
        raise error(message if message.startswith(str(asset)) else f"{asset}: {message}") from None
    if character.model is None:
        raise error(f"{asset}: has no transfer model (export it with artprt export)")
    try:
        digest = file_sha256(source)
    except OSError as exc:
        raise error(f"{source}: cannot read file ({exc.strerror or exc})") from None
    recorded = character.metadata.get("source", {}).get("sha256")
    if recorded and recorded != digest:
        raise error(f"{source}: is not the file {Path(asset).name} was exported from "
                    f"({character.metadata['source'].get('file')}, sha256 differs)")
    return character
