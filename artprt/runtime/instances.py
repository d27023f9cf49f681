"""Per-instance state: what a character's frame stages read and write, for a crowd.

A :class:`~artprt.runtime.Character` is immutable and shared; everything that changes
from frame to frame lives here, allocated once (ozz-animation's split between runtime
data and a job's context). One instance is a crowd of one. Each stage reads some of
these arrays and writes others, so an engine can fill the inputs itself (poses from
its own animation system, placements from its scene) and call only the stages it
needs.
"""

from math import isfinite

import numpy as np

from .skinning import SkinningWork
from .transforms import RigidPartWork


class Instances:
    """``count`` instances of one character. Inputs, set by the caller or a stage:

    - ``poses``: stacked :class:`~artprt.runtime.Pose` ``(I, N, ·)``; ``poses[i]`` is
      instance i's, a view (``clip.sample(t, out=instances.poses[i])``);
    - ``placements`` ``(I, 4, 4)``: each instance's scene transform (identity: the
      pose as the file places it), premultiplying the skeleton's roots;
    - ``world_lights`` ``(I, n², 3)``: RGB SH radiance in the world frame (set by
      ``Character.light``).

    Outputs, each written by one stage (``Character`` says which):
    ``global_matrices`` ``(I, N, 4, 4)``, ``palette`` ``(I, P, 4, 4)`` (joint matrices,
    what a GPU skins with), ``character_frames`` ``(I, 4, 4)`` (character → scene),
    ``features`` ``(I, F)``, ``block_lights`` ``(B, I, 3, n²)`` float32 (each block's
    light in its frame, channel rows; B = 1 for a model in the character frame),
    ``character_lights`` ``(I, n², 3)`` float32, ``weights`` ``(B, I, 3, K)`` float32 (pose and
    light folded per block and vertex component: with the palette, all a vertex shader
    needs), ``positions`` and ``normals`` ``(I, V, 3)`` float32 in scene space, and
    ``radiance`` ``(I, V, 3)`` float32, albedo/π · T·L, laid out vertex-major (a view of
    ``(V, I, 3)``, the layout of the fast product and gather: ``radiance[i]`` is a view
    with a row stride of I·3, contiguous for one instance).
    """

    def __init__(self, character, count=1):
        if not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"an instance count must be a positive integer, got {count!r}")
        skeleton, mesh, model = character.skeleton, character.mesh, character.model
        n, p, v, c = skeleton.node_count, mesh.palette_size, mesh.vertex_count, character.sh_order ** 2
        self.character, self.count = character, int(count)
        self.poses = skeleton.rest.stacked(count)
        self.placements = np.repeat(np.eye(4)[None], count, axis=0)
        self.world_lights = np.zeros((count, c, 3))
        self.global_matrices, self.local_matrices = np.repeat(np.eye(4)[None, None], 2 * count * n, axis=0).reshape(
            2, count, n, 4, 4)
        self.palette = np.repeat(np.eye(4)[None, None], count * p, axis=0).reshape(count, p, 4, 4)
        self.character_frames = np.repeat(np.eye(4)[None], count, axis=0)
        self.positions, self.normals = np.zeros((2, count, v, 3), np.float32)
        self.radiance = np.zeros((v, count, 3), np.float32).transpose(1, 0, 2)  # vertex-major, see the class
        self.albedo_rows = np.tile(character.albedo_over_pi, (1, count))  # (V, I·3): radiance's layout
        self.character_lights = np.zeros((count, c, 3), np.float32)
        self.skinning = SkinningWork(mesh, count)
        self.rigid_parts = [RigidPartWork() for _ in range(count)]
        self.clip_ids = self.clip_plan = None  # the clips sampled last, and their plan (Character.sample)
        self.features = self.block_lights = self.weights = None
        if model is not None:
            self._model_buffers(character, model, count)
        self._shapes = {name: getattr(self, name).shape for name in ARRAYS if getattr(self, name) is not None}

    def _model_buffers(self, character, model, count):
        self.features = np.zeros((count, character.features.count))
        blocks, _, size = character.joint_lighting.block_lights_shape
        self.block_lights = np.zeros((blocks, count, 3, size), np.float32)
        self.weights = np.zeros((model.block_count, count, 3, model.vertex_components), np.float32)
        self.feature_work = character.features.new_work(count)
        self.lighting_work = character.joint_lighting.new_work(count)
        self.model_work = model.new_work(count)

    def check_owner(self, character):
        """A ValueError unless these are ``character``'s instances."""
        if self.character is not character:
            raise ValueError(f"these instances belong to {self.character.name}, not to {character.name} "
                             "(make them with character.new_instances(count))")

    def check(self, character):
        """A ValueError unless these are ``character``'s instances with their arrays in
        place and their inputs (poses, placements) usable: what a frame checks first."""
        self.check_owner(character)
        for name, shape in self._shapes.items():
            array = getattr(self, name, None)
            got = getattr(array, "shape", None)
            if got != shape:
                raise ValueError(f"instances.{name} must have shape {shape}, got {got}")
            laid_out = array.transpose(1, 0, 2) if name == "radiance" else array
            if not laid_out.flags.c_contiguous:
                raise ValueError(f"instances.{name} must be the buffer it was made with (C-contiguous"
                                 f"{', vertex-major' if name == 'radiance' else ''})")
        character.check_pose(self.poses)
        rotations = self.poses.rotation
        if rotations.shape[0] != self.count or rotations.dtype != np.float64:
            raise ValueError(f"instances.poses must be {self.count} stacked float64 poses, got shape "
                             f"{rotations.shape} of {rotations.dtype}")
        if not (isfinite(self.placements.min()) and isfinite(self.placements.max())):
            raise ValueError("instances.placements has a value that is not finite")


ARRAYS = ("placements", "world_lights", "global_matrices", "local_matrices", "palette", "character_frames",
          "positions", "normals", "radiance", "character_lights", "features", "block_lights", "weights")
