"""Per-instance state: what a character's frame stages read and write, for a crowd.

A :class:`~artprt.runtime.Character` is immutable and shared; everything that changes
from frame to frame lives here, allocated once (ozz-animation's split between runtime
data and a job's context). One instance is a crowd of one. Each stage reads some of
these arrays and writes others, so an engine can fill the inputs itself (poses from
its own animation system, placements from its scene) and call only the stages it
needs. The CPU path's vertex buffers (positions, normals, radiance and their scratch)
are made the first time something asks for them, so a crowd drawn on the GPU never
holds them.
"""

from math import isfinite

import numpy as np

from .skinning import SkinningWork
from .transforms import RigidPartWork


class Instances:
    """``count`` instances of one character. Inputs, set by the caller or a stage:

    - ``poses``: stacked :class:`~artprt.runtime.Pose` ``(I, N, ·)`` float64, each
      node's local transform; ``poses[i]`` is instance i's, a view
      (``clip.sample(t, out=instances.poses[i])``);
    - ``placements`` ``(I, 4, 4)`` float64, affine: each instance's scene transform
      (identity: the pose as the file places it), premultiplying the skeleton's roots;
    - ``world_lights`` ``(I, n², 3)``: RGB SH radiance in the world frame (set by
      ``Character.light``).

    Outputs, each written by one stage (``Character`` says which):
    ``global_matrices`` ``(I, N, 4, 4)`` (node → scene), ``palette`` ``(I, P, 4, 4)``
    (joint matrices, bind space → scene: what a GPU skins with), ``character_frames``
    ``(I, 4, 4)`` (character → scene), ``features`` ``(I, F)``, ``block_lights``
    ``(B, I, 3, n²)`` float32 (each block's light in its frame, channel rows; B = 1 for
    a model in the character frame), ``character_lights`` ``(I, n², 3)`` float32,
    ``weights`` ``(B, I, 3, K)`` float32 (pose and light folded per block and vertex
    component: with the palette, all a vertex shader needs), and on the CPU path
    ``positions`` and ``normals`` ``(I, V, 3)`` float32 in scene space and
    ``radiance`` ``(I, V, 3)`` float32, albedo/π · T·L, laid out vertex-major (a view of
    ``(V, I, 3)``, the layout of the fast product and gather: ``radiance[i]`` is a view
    with a row stride of I·3, contiguous for one instance; ``vertex_radiance`` is the
    contiguous ``(V, I, 3)`` itself, what to upload).
    """

    def __init__(self, character, count=1):
        if not isinstance(count, (int, np.integer)) or isinstance(count, bool) or count < 1:
            raise ValueError(f"count: an instance count must be a positive integer, got {count!r}")
        skeleton, mesh, model = character.skeleton, character.mesh, character.model
        n, p, c = skeleton.node_count, mesh.palette_size, character.sh_order ** 2
        self.character, self.count = character, int(count)
        self.poses = skeleton.rest.stacked(count)
        self.placements = np.repeat(np.eye(4)[None], count, axis=0)
        self.world_lights = np.zeros((count, c, 3))
        self.global_matrices = np.repeat(np.eye(4)[None, None], count * n, axis=0).reshape(count, n, 4, 4)
        self.palette = np.repeat(np.eye(4)[None, None], count * p, axis=0).reshape(count, p, 4, 4)
        self.character_frames = np.repeat(np.eye(4)[None], count, axis=0)
        self.character_lights = np.zeros((count, c, 3), np.float32)
        self.rigid_parts = [RigidPartWork() for _ in range(count)]
        self.clip_plans = {}  # layer → (the clips sampled last, their plan): Character.sample and blend
        self.blend_target = None  # the poses blended towards (Character.blend), made on first use
        self.clip_times = np.zeros(count)  # each instance's time in its clip, wrapped
        self.features = self.block_lights = self.weights = None
        if model is not None:
            self._model_buffers(character, model, count)
        # the GPU path's posed capsules (Character.evaluate_weights), with a capsule prior only
        self.posed_capsules = None if character.prior is None else character.prior.new_posed(count)
        self._vertex = None  # the CPU path's buffers, made when first asked for
        self._shapes = {name: getattr(self, name).shape for name in ARRAYS if getattr(self, name) is not None}
        v = mesh.vertex_count
        self._shapes.update(positions=(count, v, 3), normals=(count, v, 3), radiance=(count, v, 3))

    def _model_buffers(self, character, model, count):
        self.features = np.zeros((count, character.features.count))
        blocks, _, size = character.joint_lighting.block_lights_shape
        self.block_lights = np.zeros((blocks, count, 3, size), np.float32)
        self.weights = np.zeros((model.block_count, count, 3, model.vertex_components), np.float32)
        self.feature_work = character.features.new_work(count)
        self.lighting_work = character.joint_lighting.new_work(count)
        self.model_work = model.new_work(count)

    # the CPU path's buffers, made on first use -------------------------------------------

    @property
    def vertex_buffers(self):
        """The CPU path's :class:`VertexBuffers` (made on first use)."""
        if self._vertex is None:
            self._vertex = VertexBuffers(self.character, self.count)
        return self._vertex

    @property
    def has_vertex_buffers(self):
        """Whether the CPU path's buffers exist (a GPU-path crowd never makes them)."""
        return self._vertex is not None

    positions = property(lambda self: self.vertex_buffers.positions,
                         lambda self, value: setattr(self.vertex_buffers, "positions", value),
                         doc="``(I, V, 3)`` float32 skinned positions in scene space (``Character.skin``).")
    normals = property(lambda self: self.vertex_buffers.normals,
                       lambda self, value: setattr(self.vertex_buffers, "normals", value),
                       doc="``(I, V, 3)`` float32 unit skinned normals in scene space (``Character.skin``).")
    radiance = property(lambda self: self.vertex_buffers.radiance,
                        lambda self, value: setattr(self.vertex_buffers, "radiance", value),
                        doc="``(I, V, 3)`` float32 outgoing radiance, a view of ``vertex_radiance`` (``Character.shade``).")
    vertex_radiance = property(lambda self: self.vertex_buffers.radiance.transpose(1, 0, 2),
                               doc="``(V, I, 3)`` float32, contiguous: ``radiance`` as it lies in memory.")

    # checks ------------------------------------------------------------------------------

    def check_owner(self, character):
        """A ValueError unless these are ``character``'s instances."""
        if self.character is not character:
            other = (f"another load of {character.name}" if self.character.name == character.name
                     else self.character.name)
            raise ValueError(f"instances: belong to {other}, not to this character ({character.name}): "
                             "make them with this character's new_instances(count)")

    def check_arrays(self, names):
        """A ValueError unless the arrays ``names`` are the shapes and layout they were made with."""
        for name in names:
            if name in VERTEX_ARRAYS and self._vertex is None:
                continue  # made on first use, as they should be
            shape = self._shapes.get(name)
            array = getattr(self, name, None)
            got = getattr(array, "shape", None)
            if shape is None and array is None:
                continue
            if got != shape:
                raise ValueError(f"instances.{name}: must have shape {shape}, got {got if got else type(array).__name__}")
            laid_out = array.transpose(1, 0, 2) if name == "radiance" else array
            if not laid_out.flags.c_contiguous or not laid_out.flags.writeable:
                raise ValueError(f"instances.{name}: must be the buffer it was made with (C-contiguous"
                                 f"{', vertex-major' if name == 'radiance' else ''}, writable)")
            if array.dtype != DTYPES.get(name, np.float64):
                raise ValueError(f"instances.{name}: must be {np.dtype(DTYPES.get(name, np.float64))}, got {array.dtype}")

    def check_placements(self):
        """A ValueError naming the instance whose placement is not a finite affine matrix."""
        placements = self.placements
        if not (isfinite(placements.min()) and isfinite(placements.max())):
            instance = int(np.flatnonzero(~np.isfinite(placements).all(axis=(1, 2)))[0])
            raise ValueError(f"instances.placements[{instance}]: has a value that is not finite (instance {instance})")
        bottom = placements[:, 3]
        if bottom[:, :3].any() or (bottom[:, 3] != 1.0).any():
            instance = int(np.flatnonzero((bottom != (0.0, 0.0, 0.0, 1.0)).any(axis=1))[0])
            raise ValueError(f"instances.placements[{instance}]: is not affine: its last row must be 0, 0, 0, 1, "
                             f"got {placements[instance, 3].tolist()} (instance {instance})")

    def check_poses(self, character):
        """A ValueError unless ``poses`` are this many stacked float64 poses of usable values."""
        rotations = getattr(self.poses, "rotation", None)
        if getattr(rotations, "shape", (None,))[0] != self.count or getattr(rotations, "dtype", None) != np.float64:
            raise ValueError(f"instances.poses: must be {self.count} stacked float64 poses, got shape "
                             f"{getattr(rotations, 'shape', None)} of {getattr(rotations, 'dtype', None)}")
        character.check_pose(self.poses, "instances.poses")

    def check(self, character):
        """A ValueError unless these are ``character``'s instances with their arrays in
        place and their inputs (poses, placements) usable: what a frame checks first."""
        self.check_owner(character)
        self.check_arrays(self._shapes)
        self.check_poses(character)
        self.check_placements()


class VertexBuffers:
    """The CPU path's per-vertex outputs and scratch for ``count`` instances: skinned
    ``positions`` and ``normals``, ``radiance`` (vertex-major), the albedo laid out as the
    radiance is, and the skinning scratch."""

    def __init__(self, character, count):
        v = character.mesh.vertex_count
        self.positions, self.normals = np.zeros((2, count, v, 3), np.float32)
        self.radiance = np.zeros((v, count, 3), np.float32).transpose(1, 0, 2)  # vertex-major, see Instances
        self.albedo_rows = np.tile(character.albedo_over_pi, (1, count))  # (V, I·3): radiance's layout
        self.skinning = SkinningWork(character.mesh, count)
        self.prior = None if character.prior is None else character.prior.new_work(character.sh_order)


ARRAYS = ("placements", "world_lights", "global_matrices", "palette", "character_frames",
          "character_lights", "features", "block_lights", "weights")
VERTEX_ARRAYS = ("positions", "normals", "radiance")
DTYPES = {"character_lights": np.float32, "block_lights": np.float32, "weights": np.float32,
          "positions": np.float32, "normals": np.float32, "radiance": np.float32}
