"""The node hierarchy of a character and the poses that drive it.

A skeleton holds every node of the scene that can move a vertex (joints, their
non-joint ancestors such as an armature with a scale, and the nodes of rigid meshes),
in parent-before-child order. A pose is the local translation, rotation and scale of
each of those nodes, for one instance or stacked for many; local-to-global runs one
batched matrix product per depth level for all of them, never a Python loop per node.
"""

from dataclasses import dataclass, field

import numpy as np

from ..format.codec import skeleton_arrays
from .frozen import Frozen
from .transforms import rigid_part, trs_to_matrix


@dataclass
class Pose(Frozen):
    """Local TRS of every skeleton node: ``translation (N, 3)``, ``rotation (N, 4)``
    (x, y, z, w), ``scale (N, 3)``, float64; the poses of many instances stack them
    along a leading axis (``(I, N, 3)`` …), and ``poses[i]`` is instance i's, a view."""

    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray

    def copy(self):
        return Pose(self.translation.copy(), self.rotation.copy(), self.scale.copy())

    def stacked(self, count):
        """``count`` copies of this pose, stacked (the poses of a crowd)."""
        return Pose(*(np.repeat(values[None], count, axis=0) for values in
                      (self.translation, self.rotation, self.scale)))

    def __getitem__(self, index):
        return Pose(self.translation[index], self.rotation[index], self.scale[index])

    def assign(self, other):
        """Overwrite this pose with ``other`` without allocating."""
        self.translation[...] = other.translation
        self.rotation[...] = other.rotation
        self.scale[...] = other.scale


@dataclass
class Skeleton(Frozen):
    """Nodes in parent-before-child order.

    ``parents[i] < i`` or ``-1`` for a scene root; ``joints`` are the indices of the
    nodes used by a skin; ``node_ids`` the nodes' indices in the source file;
    ``root_joint`` the skin joint whose frame is the character frame, worked out at
    construction (a skeleton with other joints is a new one: ``dataclasses.replace``).
    """

    names: list
    parents: np.ndarray
    rest: Pose
    joints: np.ndarray
    node_ids: np.ndarray
    levels: list = field(init=False, repr=False)

    def __post_init__(self):
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.joints = np.asarray(self.joints, dtype=np.int64)
        if np.any(self.parents >= np.arange(len(self.parents))):
            raise ValueError("skeleton nodes must come after their parents")
        depth = np.zeros(len(self.parents), dtype=np.int64)
        for i, parent in enumerate(self.parents):
            depth[i] = 0 if parent < 0 else depth[parent] + 1
        self.depth = depth
        by_depth = np.argsort(depth, kind="stable")  # one sort, not a pass per level: chains can be 10⁴ deep
        self.levels = np.split(by_depth, np.cumsum(np.bincount(depth))[:-1])[1:]
        self._roots = np.flatnonzero(depth == 0)
        self.root_joint = self._root_joint()

    @property
    def node_count(self):
        return len(self.parents)

    def _root_joint(self):
        """The skin joint nearest the scene root, ties to the lowest source node index
        (the first scene root for a model without skins)."""
        if len(self.joints) == 0:
            return 0
        order = np.lexsort((self.node_ids[self.joints], self.depth[self.joints]))
        return int(self.joints[order[0]])

    def rest_pose(self):
        return self.rest.copy()

    def local_matrices(self, pose, out=None):
        """Local 4×4 matrices ``(N, 4, 4)`` of a pose."""
        return trs_to_matrix(pose.translation, pose.rotation, pose.scale, out=out)

    def global_matrices(self, pose, out=None, scratch=None, placements=None):
        """Global (scene-space) 4×4 matrices ``(…, N, 4, 4)`` of a pose or stacked poses.

        ``placements`` ``(…, 4, 4)``, if given, put each instance in the scene (its
        matrix premultiplies the scene roots). ``scratch`` is a buffer like ``out`` for
        the local matrices, or ``out`` itself (each level's parents are global before it
        is read); with both given nothing the size of the skeleton is allocated.
        """
        if pose.rotation.ndim == 3 and len(pose.rotation) == 1 and out is not None and scratch is not None \
                and len(out) == len(scratch) == 1:
            # a crowd of one: one pose's arrays index faster than a stack's
            self.global_matrices(pose[0], out[0], scratch[0], None if placements is None else placements[0])
            return out
        local = self.local_matrices(pose, out=scratch)
        out = np.empty_like(local) if out is None else out
        roots = local[..., self._roots, :, :]
        out[..., self._roots, :, :] = roots if placements is None else np.matmul(placements[..., None, :, :], roots)
        for level in self.levels:
            out[..., level, :, :] = np.matmul(out[..., self.parents[level], :, :], local[..., level, :, :])
        return out

    def character_frame(self, global_matrices, out=None):
        """The character frame of one posed skeleton: the root joint's global rotation and
        translation, scale removed, as a 4×4 matrix (character → scene)."""
        return rigid_part(global_matrices[self.root_joint], out=out)


def skeleton_from_tensors(tensors, names):
    """The skeleton an asset's ``skeleton/`` tensors hold (``names`` from its metadata)."""
    arrays = skeleton_arrays(tensors)
    return Skeleton(list(names), arrays["parents"], Pose(**arrays["rest"]), arrays["joints"], arrays["node_ids"])
