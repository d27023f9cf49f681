"""A skeleton and the mesh it moves, with the buffers to pose it frame after frame."""

import numpy as np

from .skinning import SkinningWork
from .transforms import FrameRigidPart


class Rig:
    """Poses a :class:`SkinnedMesh` with a :class:`Skeleton`.

    Holds its own scratch, so one rig serves one thread; :meth:`clone` shares the
    immutable data and gives fresh scratch for another.
    """

    def __init__(self, skeleton, mesh):
        self.skeleton = skeleton
        self.mesh = mesh
        n, p = skeleton.node_count, mesh.palette_size
        self._local = np.empty((n, 4, 4))
        self._global = np.empty((n, 4, 4))
        self._palette = np.empty((p, 4, 4))
        self._work = SkinningWork(mesh)
        self._frame = FrameRigidPart()

    def clone(self):
        return Rig(self.skeleton, self.mesh)

    def empty_vertices(self):
        """A ``(V, 3)`` float32 buffer for :meth:`pose`'s outputs."""
        return np.empty((self.mesh.vertex_count, 3), dtype=np.float32)

    def global_matrices(self, pose):
        """Scene-space node matrices of a pose (the rig's buffer: copy to keep)."""
        return self.skeleton.global_matrices(pose, out=self._global, scratch=self._local)

    def pose(self, pose, out_positions=None, out_normals=None, out_frame=None):
        """Scene-space skinned positions and unit normals ``(V, 3)`` float32 of a pose;
        ``out_frame`` (4×4), if given, receives the character frame from the same matrices
        (:class:`transforms.FrameRigidPart`: within about 1e-14 of :meth:`character_frame`)."""
        out_positions = self.empty_vertices() if out_positions is None else out_positions
        out_normals = self.empty_vertices() if out_normals is None else out_normals
        globals_ = self.global_matrices(pose)
        if out_frame is not None:
            self._frame.update(globals_[self.skeleton.root_joint], out_frame)
        palette = self.mesh.palette_matrices(globals_, out=self._palette)
        return self.mesh.skin(palette, out_positions, out_normals, self._work)

    @property
    def joint_matrices(self):
        """The joint matrices ``(P, 4, 4)`` of the latest :meth:`pose` or :meth:`palette` (the buffer)."""
        return self._palette

    def palette(self, pose):
        """Joint matrices ``(P, 4, 4)`` of a pose (the rig's buffer), what a GPU skins with."""
        return self.mesh.palette_matrices(self.global_matrices(pose), out=self._palette)

    def character_frame(self, pose, out=None):
        """The character frame (character → scene, 4×4) of a pose."""
        return self.skeleton.character_frame(self.global_matrices(pose), out=out)
