"""A character loaded from a .prt asset: skeleton, skinned mesh, clips and transfer model,
with no glTF in sight; its frame stages turn the poses and lights of any number of
instances into palettes, block weights and shaded vertices."""

from math import isfinite, isqrt, pi

from pathlib import Path

import numpy as np

from ..format import read_asset
from ..format.container import file_sha256
from ..format.codec import mesh_arrays, prior_arrays, renderer_arrays
from ..format.schema import UNIT_QUATERNION
from .clips import WRAP_MODES, Clip, ClipSet, clips_from_tensors, wrap_times
from .features import PoseFeatures
from .frozen import Frozen, freeze, frozen_document
from .instances import Instances
from .joint_frames import JointLighting, character_to_joint
from .prior import CapsulePrior
from .skeleton import Pose, skeleton_from_tensors
from .sh import rotate_sh
from .skinning import SkinnedMesh
from .transfer_model import model_from_tensors
from .threads import runtime_threads, staged
from .transforms import quat_normalize, quat_slerp

JOINT_MATRIX_LIMIT = 1e9  # larger entries skin to normals beyond float32 (their cofactors squared)
NO_ROTATION = 1e-6  # a quaternion shorter than this has no direction to normalize to


class Character(Frozen):
    """A character's immutable data, loaded once and shared by threads and instances:
    ``skeleton``, ``mesh``, ``clips`` (name → :class:`Clip`, a read-only mapping), the
    pose ``features``, the transfer ``model``, its capsule ``prior`` (``prior.py``; None
    when the asset has none) and the asset's ``metadata``; ``albedo``
    ``(V, 3)``, and ``texcoords`` ``(V, 2)`` and ``material_index`` ``(V,)`` for renderers
    (None when the asset has none). Every array is read-only, no attribute can be
    rebound (``frozen.py``): threads may evaluate instances of one character at once.

    Everything that changes per frame lives in :class:`Instances`
    (``new_instances(count)``). A frame is a sequence of stages, each reading some of
    the instances' arrays and writing others, for every instance in the same numpy
    calls:

    ``sample`` (poses; ``blend`` towards a second clip or pose) → ``joint_matrices``
    (global matrices, palette, character frames) → ``pose_features`` → ``light`` (each
    block's light in its frame) → ``block_weights`` → on the CPU only: ``skin``
    (positions, normals) and ``shade`` (radiance; after ``skin`` when there is a prior,
    which is evaluated from the skinned vertices).
    Each stage checks what it reads, and those that multiply matrices run under the
    runtime's BLAS thread policy (``threads.py``; sampling and blending use no BLAS). :meth:`evaluate` runs every stage but ``sample`` after one check
    of their inputs; :meth:`evaluate_weights` stops at the block weights, which with
    the palette are all that a vertex shader needs. ``transfer(pose)`` gives the
    per-vertex SH transfer itself, for analysis.
    """

    def __init__(self, skeleton, mesh, clips, features, model, metadata, albedo=None, texcoords=None,
                 material_index=None, prior=None):
        self.skeleton, self.mesh, self.clips, self.features, self.model = skeleton, mesh, dict(clips), features, model
        self.prior = prior  # a CapsulePrior under the model, or None
        self.metadata, self.texcoords, self.material_index = frozen_document(metadata), texcoords, material_index
        self.albedo = (np.ones((mesh.vertex_count, 3), np.float32) if albedo is None
                       else np.array(albedo, dtype=np.float32))
        self.albedo_over_pi = self.albedo / np.float32(pi)  # what transfer · light is multiplied by
        self.clip_set = ClipSet(self.clips.values(), skeleton.rest)
        self.joint_lighting = None if model is None else JointLighting(model.frames, self.sh_order,
                                                                       mesh.palette_size)
        freeze(self)

    @classmethod
    def load(cls, path):
        asset = read_asset(path, verify=True)
        doc = asset.metadata
        skeleton = skeleton_from_tensors(asset.tensors, doc["skeleton"]["names"])
        clips = {clip.name: clip for clip in clips_from_tensors(asset.tensors, doc, skeleton.rest)}
        model = model_from_tensors(asset.tensors)
        features = None if model is None else PoseFeatures(skeleton, doc["pose_features"]["kind"])
        mesh = SkinnedMesh(**mesh_arrays(asset.tensors))
        return cls(skeleton, mesh, clips, features, model, doc, **renderer_arrays(asset.tensors),
                   prior=CapsulePrior.from_arrays(prior_arrays(asset.tensors), mesh))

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
        rotations are quaternions x, y, z, w, normalized here (a zero one is refused)."""
        pose = self.rest_pose() if out is None else out
        pose.assign(self.skeleton.rest if base is None else base)
        for name, path, values, width in (("rotations", "rotation", rotations, 4),
                                          ("translations", "translation", translations, 3),
                                          ("scales", "scale", scales, 3)):
            if values is not None:
                self._set_pose_values(getattr(pose, path), name, values, width)
        lengths = np.sqrt(np.einsum("ni,ni->n", pose.rotation, pose.rotation))
        if lengths.min(initial=1.0) < NO_ROTATION:
            node = int(lengths.argmin())
            raise ValueError(f"rotations[{self._node_label(node)}]: {pose.rotation[node].tolist()} is no rotation "
                             f"(a quaternion of length {lengths[node]:.3g}; the identity is [0, 0, 0, 1])")
        quat_normalize(pose.rotation, out=pose.rotation)
        self.check_pose(pose)
        return pose

    def _set_pose_values(self, target, name, values, width):
        if not isinstance(values, dict):
            values = np.asarray(values, dtype=np.float64)
            if values.shape != target.shape:
                raise ValueError(f"{name}: must have shape {target.shape} (one row per skeleton node), "
                                 f"got {values.shape}")
            if not np.isfinite(values).all():
                node = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
                raise ValueError(f"{name}[{self._node_label(node)}]: has a value that is not finite")
            target[...] = values
            return
        for key, value in values.items():
            node = self.node_index(key, name)
            value = np.asarray(value, dtype=np.float64)
            if value.shape != (width,):
                raise ValueError(f"{name}[{key!r}]: must be {width} numbers, got shape {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"{name}[{key!r}]: {value.tolist()} has a value that is not finite")
            target[node] = value

    def _node_label(self, node):
        return f"{node} ({self.skeleton.names[node]!r})"

    def clip(self, name):
        """The clip called ``name``; the error lists the clips there are."""
        if name in self.clips:
            return self.clips[name]
        raise ValueError(f"{self.name}: no clip named {name!r} (clips: {', '.join(self.clips) or 'none'})")

    def node_index(self, key, argument="node"):
        """The skeleton index of a node name or index, or a ValueError naming it."""
        names = self.skeleton.names
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool) and 0 <= key < len(names):
            return int(key)
        if isinstance(key, str) and key in names:
            return names.index(key)
        raise ValueError(f"{argument}[{key!r}]: {self.name} has no skeleton node {key!r} "
                         f"(nodes: names, or indices from 0 to {len(names) - 1})")

    def check_pose(self, pose, name="pose"):
        """A ValueError saying what is wrong with ``pose`` (one, or stacked ``(I, N, ·)``)
        for this skeleton, if anything.

        Every frame checks its poses, so the common case costs a few reductions: finite
        bounds and quaternion lengths within 10⁻³ of one pass; anything else is looked
        at value by value."""
        n = self.skeleton.node_count
        if not isinstance(pose, Pose):
            raise ValueError(f"{name}: must be a runtime Pose, got {type(pose).__name__}")
        stack = getattr(pose.rotation, "shape", (None,))[:-2]
        for path, width in (("translation", 3), ("rotation", 4), ("scale", 3)):
            values = getattr(pose, path)
            if getattr(values, "shape", None) != stack + (n, width):
                raise ValueError(f"{name}.{path}: must have shape {stack + (n, width)} (one row per skeleton node), "
                                 f"got {getattr(values, 'shape', type(values).__name__)}")
        lengths = np.einsum("...i,...i->...", pose.rotation, pose.rotation)
        shortest, longest = lengths.min(initial=1.0), lengths.max(initial=1.0)
        bounds = (pose.translation.min(initial=0.0), pose.translation.max(initial=0.0),
                  pose.scale.min(initial=0.0), pose.scale.max(initial=0.0), shortest, longest)
        if not (all(map(isfinite, bounds)) and 1.0 - UNIT_QUATERNION <= shortest and longest <= 1.0 + UNIT_QUATERNION):
            self._check_pose_values(pose, name)

    def _check_pose_values(self, pose, name):
        for path in ("translation", "rotation", "scale"):
            finite = np.isfinite(getattr(pose, path)).all(axis=-1)
            if not finite.all():
                *instance, node = np.unravel_index(int(np.argmin(finite)), finite.shape)
                raise ValueError(f"{name}.{path} of node {self._node_label(int(node))}{_of(instance)}: "
                                 "has a value that is not finite")
        length = np.abs(np.einsum("...i,...i->...", pose.rotation, pose.rotation) - 1.0)
        if length.max(initial=0.0) > UNIT_QUATERNION:
            *instance, node = np.unravel_index(int(length.argmax()), length.shape)
            raise ValueError(f"{name}.rotation of node {self._node_label(int(node))}{_of(instance)}: "
                             "is not a unit quaternion")

    def _owned(self, instances, arrays=()):
        """A ValueError unless ``instances`` are this character's, with ``arrays`` as made."""
        if not isinstance(instances, Instances):
            raise ValueError(f"instances: must be made by character.new_instances(count), "
                             f"got {type(instances).__name__}")
        instances.check_owner(self)
        instances.check_arrays(arrays)

    # the frame's stages --------------------------------------------------------------

    def sample(self, instances, clips, times, wrap="clamp"):
        """Stage 1, poses: ``instances.poses[i]`` = ``clips[i]`` at ``times[i]`` seconds.
        ``clips``: a clip or clip name for every instance, or one per instance (names,
        clips, or indices into ``clips``); ``times``: one time or one per instance;
        ``wrap``: what a time past the clip's end means, for every instance or one per
        instance: ``"clamp"`` (hold the last pose, glTF's rule), ``"loop"`` (t mod the
        duration) or ``"ping-pong"`` (forwards, then backwards). Every clip is sampled
        in the same numpy calls (:class:`~artprt.runtime.clips.ClipSet`)."""
        self._owned(instances)
        return self._sample_into(instances, 0, instances.poses, clips, times, wrap)

    def blend(self, instances, clips, times, weights, wrap="clamp"):
        """Stage 1b: each instance's pose moved ``weights[i]`` of the way (0 … 1) towards
        ``clips[i]`` at ``times[i]`` (as :meth:`sample` takes them): walk into run, idle
        into wave, for the whole crowd in one call after :meth:`sample`."""
        self._owned(instances)
        weights = self._blend_weights(weights, instances.count)
        if instances.blend_target is None:
            instances.blend_target = self.skeleton.rest.stacked(instances.count)
        target = self._sample_into(instances, 1, instances.blend_target, clips, times, wrap)
        return blend_poses(instances.poses, target, weights, out=instances.poses)

    def blend_toward(self, instances, pose, weights):
        """Stage 1b: each instance's pose moved ``weights[i]`` of the way towards
        ``pose``: one pose for every instance or stacked ``(I, N, ·)``, one each (a
        ragdoll's, an IK solve's)."""
        self._owned(instances)
        weights = self._blend_weights(weights, instances.count)
        self.check_pose(pose)
        stack = pose.rotation.shape[:-2]
        if stack not in ((), (instances.count,)):
            raise ValueError(f"pose: give one pose or {instances.count} stacked, one per instance, got {stack[0]}")
        return blend_poses(instances.poses, pose if stack else _broadcast_pose(pose, instances.count), weights,
                           out=instances.poses)

    def _blend_weights(self, weights, count):
        weights = np.asarray(weights, dtype=np.float64) if _numeric(weights) else None
        if weights is None or weights.shape not in ((), (count,)):
            raise ValueError(f"weights: give one weight for every instance or one per instance ({count}), got "
                             f"{'shape ' + str(weights.shape) if weights is not None else repr(weights)[:60]}")
        bad = ~((weights >= 0.0) & (weights <= 1.0))  # NaN too
        if bad.any():
            instance = int(np.flatnonzero(np.atleast_1d(bad))[0])
            raise ValueError(f"weights{_at(instance, weights.ndim)}: {float(np.atleast_1d(weights)[instance])} "
                             "is not a weight from 0 to 1")
        return weights

    def _sample_into(self, instances, layer, poses, clips, times, wrap):
        """Sample ``clips`` at wrapped ``times`` into ``poses``, with the plan of ``layer``
        (worked out again only when its clips change)."""
        ids = self._clip_ids(clips, instances.count)
        times = self._clip_times(times, instances.count)
        modes = _wrap_modes(wrap, instances.count)
        known = instances.clip_plans.get(layer)
        if known is None or not np.array_equal(ids, known[0]):
            known = instances.clip_plans[layer] = ids, self.clip_set.plan(ids)
        wrap_times(times, self.clip_set.durations[ids], modes, out=instances.clip_times)
        return self.clip_set.sample(known[1], instances.clip_times, poses)

    @staticmethod
    def _clip_times(times, count):
        if not _numeric(times):
            raise ValueError(f"times: must be numbers (one, or one per instance), got {repr(times)[:60]}")
        times = np.asarray(times, dtype=np.float64)
        if times.shape not in ((), (count,)):
            raise ValueError(f"times: give one time for every instance or one per instance ({count}), "
                             f"got shape {times.shape}")
        if not np.isfinite(times).all():
            instance = int(np.flatnonzero(~np.isfinite(np.atleast_1d(times)))[0])
            raise ValueError(f"times{_at(instance, times.ndim)}: {float(np.atleast_1d(times)[instance])} is not finite")
        return np.broadcast_to(times, (count,))

    def _clip_ids(self, clips, count):
        """Each instance's index into ``clip_set`` for one clip (name, Clip or index) for
        every instance, or one per instance."""
        if isinstance(clips, (str, Clip, int, np.integer)):
            return np.full(count, self._clip_index(clips, "clips"), dtype=np.intp)
        try:
            chosen = list(clips)
        except TypeError:
            raise ValueError(f"clips: give a clip (a name, a Clip or an index) or one per instance, "
                             f"got {type(clips).__name__} {clips!r}") from None
        if len(chosen) != count:
            raise ValueError(f"clips: give one clip for every instance or one per instance ({count}), got {len(chosen)}")
        return np.array([self._clip_index(clip, f"clips[{i}]", i) for i, clip in enumerate(chosen)], dtype=np.intp)

    def _clip_index(self, clip, argument, instance=None):
        where = "" if instance is None else f" (instance {instance})"
        count = len(self.clip_set.clips)
        if isinstance(clip, (int, np.integer)) and not isinstance(clip, bool):
            if not 0 <= clip < count:
                raise ValueError(f"{argument}: clip index {int(clip)} is not one of this character's"
                                 f"{where}: indices run from 0 to {count - 1}" if count else
                                 f"{argument}: {self.name} has no clips{where}")
            return int(clip)
        if isinstance(clip, str):
            if clip not in self.clips:
                raise ValueError(f"{argument}: {self.name} has no clip {clip!r}{where} "
                                 f"(clips: {', '.join(self.clips) or 'none'})")
            return self.clip_set.clip_index(self.clips[clip])
        if isinstance(clip, Clip):
            index = self.clip_set.find(clip)
            if index is None:
                raise ValueError(f"{argument}: clip {clip.name!r} is not one of {self.name}'s clips{where} "
                                 "(another character's, or another load's)")
            return index
        raise ValueError(f"{argument}: {clip!r} is not a clip{where}: give a name, a Clip or an index "
                         f"from 0 to {count - 1}")

    @staged
    def joint_matrices(self, instances):
        """Stage 2: ``poses`` and ``placements`` → ``global_matrices``, ``palette`` (joint
        matrices) and ``character_frames`` (the root joint's rotation and translation).
        A pose or placement whose joint matrices would skin to vertices beyond float32
        (entries above 10⁹) is refused."""
        self._owned(instances, ("placements", "global_matrices", "palette", "character_frames"))
        instances.check_poses(self)
        instances.check_placements()
        return self._joint_matrices(instances)

    def _joint_matrices(self, instances):
        self.skeleton.global_matrices(instances.poses, out=instances.global_matrices,
                                      scratch=instances.global_matrices, placements=instances.placements)
        self.mesh.palette_matrices(instances.global_matrices, out=instances.palette)
        self._check_palette(instances, "instances.poses and instances.placements")
        root = instances.global_matrices[:, self.skeleton.root_joint]
        for part, matrix, frame in zip(instances.rigid_parts, root, instances.character_frames):
            part.update(matrix, frame)
        return instances.palette

    def _check_palette(self, instances, argument):
        palette = instances.palette
        low, high = palette.min(), palette.max()
        if -JOINT_MATRIX_LIMIT <= low and high <= JOINT_MATRIX_LIMIT:
            return
        largest = np.nan_to_num(np.abs(palette), nan=np.inf).max(axis=(1, 2, 3))
        instance = int(np.argmax(largest))
        raise ValueError(f"{argument}{_of([instance])}: give joint matrices with entries up to {largest[instance]:.3g}, "
                         f"beyond {JOINT_MATRIX_LIMIT:.0e}: a scale or placement far too large, whose skinned "
                         "vertices would not be finite")

    @staged
    def pose_features(self, instances):
        """Stage 3: ``poses`` → ``features``, what the transfer model is a linear function of."""
        self._require_model()
        self._owned(instances, ("features",))
        instances.check_poses(self)
        return self._pose_features(instances)

    def _pose_features(self, instances):
        return self.features.compute(instances.poses, out=instances.features, work=instances.feature_work)

    @staged
    def light(self, instances, lighting):
        """Stage 4: world-frame RGB SH ``lighting`` (a Lighting or ``(n², 3)`` array for
        every instance, or ``(I, n², 3)`` / a list of Lightings, one per instance; other
        orders are truncated or zero-padded) into ``world_lights``, then with ``palette``
        and ``character_frames`` → ``block_lights``, each block's light in its joint's
        frame (or the character frame), and ``character_lights``."""
        self._require_model()
        self._owned(instances, ("world_lights", "palette", "character_frames", "block_lights", "character_lights"))
        self._check_palette(instances, "instances.palette")
        return self._light(instances, lighting)

    def _light(self, instances, lighting):
        self._set_world_lights(instances, lighting)
        return self.joint_lighting.update(instances.palette, instances.character_frames, instances.world_lights,
                                          instances.block_lights, instances.character_lights,
                                          instances.lighting_work)

    @staged
    def block_weights(self, instances):
        """Stage 5: ``features`` and ``block_lights`` → ``weights``, pose and light folded
        into K RGB weights per block."""
        self._require_model()
        self._owned(instances, ("features", "block_lights", "weights"))
        for name in ("features", "block_lights"):
            values = getattr(instances, name)
            if not (isfinite(values.min()) and isfinite(values.max())):
                raise ValueError(f"instances.{name}: has a value that is not finite")
        return self._block_weights(instances)

    def _block_weights(self, instances):
        return self.model.fold(instances.features, instances.block_lights, instances.weights, instances.model_work)

    @staged
    def skin(self, instances):
        """Stage 6 (CPU path): ``palette`` → ``positions`` and ``normals`` in scene space."""
        self._owned(instances, ("palette", "positions", "normals"))
        self._check_palette(instances, "instances.palette")
        return self._skin(instances)

    def _skin(self, instances):
        buffers = instances.vertex_buffers
        return self.mesh.skin(instances.palette, buffers.positions, buffers.normals, buffers.skinning)

    @staged
    def shade(self, instances):
        """Stage 7 (CPU path): ``weights`` → ``radiance`` = albedo/π · Σ_k B[v, k] W[b_v, k];
        with a capsule ``prior``, plus albedo/π · its transfer · ``world_lights``, from the
        ``positions`` and ``normals`` that ``skin`` wrote and the ``palette``."""
        self._require_model()
        self._owned(instances, ("weights", "radiance") + (() if self.prior is None else
                                                          ("positions", "normals", "palette", "world_lights")))
        return self._shade(instances)

    def _shade(self, instances):
        buffers = instances.vertex_buffers
        rows = buffers.radiance.transpose(1, 0, 2)  # (V, I, 3), contiguous
        self.model.radiance(instances.weights, rows, instances.model_work)
        if self.prior is not None:  # the skeleton's part, from the skinned vertices under the world light
            self.prior.add_radiance(buffers.positions, buffers.normals, instances.palette, instances.world_lights,
                                    rows, buffers.prior)
        flat = rows.reshape(len(rows), -1)
        np.multiply(flat, buffers.albedo_rows, out=flat)
        return buffers.radiance

    @staged
    def evaluate_weights(self, instances, lighting):
        """Check the inputs, then stages 2–5: the palette and the block weights of every
        instance (and with a capsule prior its posed capsules, ``posed_capsules``), what
        the GPU path uploads (no vertex work on the CPU)."""
        self._require_model()
        self._owned(instances)
        instances.check(self)
        self._joint_matrices(instances)
        if self.prior is not None:  # the capsules a vertex shader shades the prior with
            self.prior.pose(instances.palette, instances.posed_capsules)
        self._pose_features(instances)
        self._light(instances, lighting)
        return self._block_weights(instances)

    @staged
    def evaluate(self, instances, lighting):
        """Check the inputs, then stages 2–7: every instance skinned and shaded under its
        light (``instances.positions``, ``normals``, ``radiance``)."""
        self.evaluate_weights(instances, lighting)
        self._skin(instances)
        self._shade(instances)
        return instances

    def _set_world_lights(self, instances, lighting):
        coefficients = _coefficients(lighting)
        shape = getattr(coefficients, "shape", None)
        if (shape is None or len(shape) not in (2, 3) or shape[-1] != 3 or shape[-2] < 1
                or isqrt(shape[-2]) ** 2 != shape[-2] or (len(shape) == 3 and shape[0] != instances.count)):
            got = (f"the string {lighting!r}: use Lighting.preset({lighting!r}) or load_lighting({lighting!r})"
                   if isinstance(lighting, str) else f"shape {shape}" if shape is not None
                   else f"{type(lighting).__name__}")
            raise ValueError(f"lighting: must be a Lighting or RGB SH coefficients of shape (n², 3), or "
                             f"({instances.count}, n², 3) for one per instance, got {got}")
        world = instances.world_lights
        count = min(shape[-2], world.shape[1])
        world[:, :count] = coefficients[..., :count, :]
        world[:, count:] = 0.0
        if not (isfinite(world.min()) and isfinite(world.max())):
            instance = int(np.flatnonzero(~np.isfinite(world).all(axis=(1, 2)))[0])
            raise ValueError(f"lighting: has a coefficient that is not finite{_of([instance]) if len(shape) == 3 else ''}")

    def _require_model(self):
        if self.model is None:
            raise ValueError(f"{self.name} has no transfer model")

    def transfer(self, pose, out=None):
        """Transfer ``(V, n²)`` float32 of ``pose``, in the character frame and vertex
        order (an analysis call: it allocates)."""
        self._require_model()
        self.check_pose(pose)
        with runtime_threads():
            transfer = self.model.evaluate(self.features.compute(pose), out=out)
            if self.model.frames is not None:
                to_character = character_to_joint(self.skeleton, self.mesh, pose).transpose(0, 2, 1)
                transfer[...] = rotate_sh(transfer, to_character[self.model.vertex_frames()], self.sh_order)
            if self.prior is not None:
                transfer += self.prior.transfer(*self.posed_in_character_frame(pose), self.sh_order)
        return transfer

    def posed_in_character_frame(self, pose):
        """Skinned positions and normals ``(V, 3)`` and joint matrices ``(P, 4, 4)`` of
        ``pose`` in the character frame (an analysis call: it allocates)."""
        matrices = self.skeleton.global_matrices(pose)
        joints = np.linalg.inv(self.skeleton.character_frame(matrices)) @ self.mesh.palette_matrices(matrices)
        positions, normals = (np.empty((1, self.mesh.vertex_count, 3), np.float32) for _ in range(2))
        self.mesh.skin(joints[None], positions, normals)
        return positions[0], normals[0], joints


def _of(instance):
    """`` (instance i)`` for a stacked index, nothing for one pose."""
    return f" of instance {int(instance[0])}" if len(instance) else ""


def _at(instance, per_instance):
    """``[i] (instance i)`` for an argument given per instance, nothing for one for all."""
    return f"[{instance}] (instance {instance})" if per_instance else ""


def _numeric(values):
    """Whether ``values`` is a number or an array of numbers (not strings, not objects)."""
    try:
        return np.asarray(values).dtype.kind in "iuf"
    except (TypeError, ValueError):
        return False


def _wrap_modes(wrap, count):
    """Each instance's wrap mode ``(I,)`` from one name for all or one name per instance."""
    if isinstance(wrap, str):
        if wrap not in WRAP_MODES:
            raise ValueError(f"wrap: must be one of {', '.join(WRAP_MODES)} (or one per instance), got {wrap!r}")
        return WRAP_MODES[wrap]
    names = list(wrap) if isinstance(wrap, (list, tuple)) else None
    if names is None or len(names) != count:
        raise ValueError(f"wrap: give one wrap mode ({', '.join(WRAP_MODES)}) for every instance or one per "
                         f"instance ({count}), got {repr(wrap)[:60]}")
    for i, name in enumerate(names):
        if name not in WRAP_MODES:
            raise ValueError(f"wrap[{i}]: must be one of {', '.join(WRAP_MODES)}, got {name!r} (instance {i})")
    return np.array([WRAP_MODES[name] for name in names], np.int8)


def _broadcast_pose(pose, count):
    return Pose(*(np.broadcast_to(values, (count,) + values.shape)
                  for values in (pose.translation, pose.rotation, pose.scale)))


def _coefficients(lighting):
    """The SH array of a Lighting, an array, or a list of Lightings (stacked)."""
    if isinstance(lighting, (list, tuple)) and lighting and all(hasattr(light, "coefficients") for light in lighting):
        return np.stack([light.coefficients for light in lighting])
    if isinstance(lighting, str) or lighting is None:
        return None
    coefficients = getattr(lighting, "coefficients", lighting)
    return np.asarray(coefficients, dtype=np.float64) if _numeric(coefficients) else None


def blend_poses(a, b, weight, out=None):
    """The pose ``weight`` of the way from ``a`` to ``b``: rotations slerped, translations
    and scales interpolated linearly (blending two clips, or a clip into a ragdoll).
    ``weight`` is one number, or one per pose of stacked poses. ``out`` may be ``a``
    but not ``b``; weight 0 gives ``a`` exactly, weight 1 ``b`` (its quaternions
    perhaps negated: the same rotations)."""
    if out is b:
        raise ValueError("out: blend_poses writes out before it has read b: pass out=a or a third pose")
    out = a.copy() if out is None else out
    weight = np.asarray(weight, dtype=np.float64)
    weight = weight.reshape(weight.shape + (1,) * (a.rotation.ndim - 1 - weight.ndim))  # one per pose: its rows
    quat_slerp(a.rotation, b.rotation, np.broadcast_to(weight, a.rotation.shape[:-1]), out=out.rotation)
    for path in ("translation", "scale"):
        target = getattr(out, path)
        np.multiply(getattr(a, path), 1.0 - weight[..., None], out=target)
        target += weight[..., None] * getattr(b, path)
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
