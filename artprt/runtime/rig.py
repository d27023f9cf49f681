"""A skeleton and the mesh it moves, with the buffers to pose it one pose at a time: the
exporter's and the tools' way to skin (a runtime frame keeps its buffers in
:class:`~artprt.runtime.instances.Instances`)."""

import numpy as np

from .skinning import SkinningWork


class Rig:
    """Skins a :class:`SkinnedMesh` with a :class:`Skeleton`, one pose per call.

    Holds its own scratch, so one rig serves one thread; :meth:`clone` shares the
    immutable data and gives fresh scratch for another.
    """

    def __init__(self, skeleton, mesh):
        self.skeleton = skeleton
        self.mesh = mesh
        n, p = skeleton.node_count, mesh.palette_size
        self._local = np.empty((1, n, 4, 4))
        self._global = np.empty((1, n, 4, 4))
        self._palette = np.empty((1, p, 4, 4))
        self._work = SkinningWork(mesh)

    def clone(self):
        return Rig(self.skeleton, self.mesh)

    def empty_vertices(self):
        """A ``(V, 3)`` float32 buffer for :meth:`skin`'s outputs."""
        return np.empty((self.mesh.vertex_count, 3), dtype=np.float32)

    def global_matrices(self, pose):
        """Scene-space node matrices ``(N, 4, 4)`` of a pose (the rig's buffer: copy to keep)."""
        return self.skeleton.global_matrices(pose[None], out=self._global, scratch=self._local)[0]

    def skin(self, pose, out_positions=None, out_normals=None):
        """Scene-space skinned positions and unit normals ``(V, 3)`` float32 of a pose."""
        out_positions = self.empty_vertices() if out_positions is None else out_positions
        out_normals = self.empty_vertices() if out_normals is None else out_normals
        self.palette(pose)
        self.mesh.skin(self._palette, out_positions[None], out_normals[None], self._work)
        return out_positions, out_normals

    @property
    def joint_matrices(self):
        """The joint matrices ``(P, 4, 4)`` of the latest :meth:`skin` or :meth:`palette` (the buffer)."""
        return self._palette[0]

    def palette(self, pose):
        """Joint matrices ``(P, 4, 4)`` of a pose (the rig's buffer), what a GPU skins with."""
        self.mesh.palette_matrices(self.global_matrices(pose)[None], out=self._palette)
        return self._palette[0]

    def character_frame(self, pose, out=None):
        """The character frame (character → scene, 4×4) of a pose."""
        return self.skeleton.character_frame(self.global_matrices(pose), out=out)
