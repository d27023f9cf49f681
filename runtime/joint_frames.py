"""Joint frames: transfer stored in the frame of the joint that moves its vertices.

In the character frame a vertex's transfer turns as its bone turns (a forearm's lobe
follows the forearm), and that turn is a product of rotations down the chain, which a
linear function of the joint angles only approximates, with whatever correlations
between joints the clips happened to hold. Stored in its joint's frame instead
(FORMAT.md §3.6), a vertex's transfer changes only with its surroundings, and the
runtime turns the light rather than the transfer: once into each joint's frame, per
frame, before it is folded into the block weights.

A joint's frame is its joint matrix's rotation by Gram–Schmidt on the columns of the
3×3 block (x = c₀/|c₀|, y = c₁ − (x·c₁)x normalized, z = x × y): exact for a rotation
times a uniform scale, cheap, and the exporter and the runtime share this function. A
joint scaled to nothing (glTF's way to hide a part) has no frame; it gets the scene's.
"""

import numpy as np

from .sh import light_rotations

DEGENERATE = 1e-12  # a column shorter than this has no direction


class FrameAxes:
    """Gram–Schmidt frames of ``count`` joint matrices at once, as columns: every
    operand is a contiguous row of ``count`` values (small numpy calls on strided
    views cost several times more), in buffers reused from frame to frame."""

    def __init__(self, count):
        self._square = np.empty((3, count))
        self._dot, self._product, self._x_length, self._y_length, self._divisor = np.empty((5, count))

    def compute(self, first, second, out):
        """``out`` ``(9, count)``: rows x, y, z (3 each) of the frame of columns c₀ =
        ``first``, c₁ = ``second`` ``(3, count)``; the identity where there is none."""
        x, y, z = out[0:3], out[3:6], out[6:9]
        np.copyto(x, first)
        x_length = self._normalize(x, self._x_length)
        np.multiply(x, second, out=self._square)  # y = c₁ − (x·c₁) x
        np.add.reduce(self._square, axis=0, out=self._dot)
        np.multiply(x, self._dot, out=y)
        np.subtract(second, y, out=y)
        y_length = self._normalize(y, self._y_length)
        for i in range(3):  # z = x × y
            j, k = (i + 1) % 3, (i + 2) % 3
            np.multiply(x[j], y[k], out=z[i])
            np.multiply(x[k], y[j], out=self._product)
            z[i] -= self._product
        if min(x_length.min(initial=1.0), y_length.min(initial=1.0)) < DEGENERATE:  # scaled to nothing: the scene's
            out[:, (x_length < DEGENERATE) | (y_length < DEGENERATE)] = np.eye(3).reshape(9, 1)  # frame
        return out

    def _normalize(self, rows, length):
        """Divide ``rows`` ``(3, count)`` by their column lengths (at least ε), written to ``length``."""
        np.multiply(rows, rows, out=self._square)
        np.sqrt(np.add.reduce(self._square, axis=0, out=length), out=length)
        rows /= np.maximum(length, DEGENERATE, out=self._divisor)
        return length


def joint_rotations(matrices, out):
    """Rows of ``out`` ``(U, 3, 3)``: the frame axes x, y, z of each matrix ``(U, ≥3, ≥3)``
    (each rotation R transposed: Rᵀ maps scene directions into the joint's frame); the
    identity where a matrix has no frame."""
    columns = np.ascontiguousarray(matrices[:, :3, :2].transpose(2, 1, 0))  # c₀, c₁ as (3, U) each
    axes = FrameAxes(len(matrices)).compute(columns[0], columns[1], np.empty((9, len(matrices))))
    out[...] = axes.T.reshape(-1, 3, 3)
    return out


def character_to_joint(rig, pose):
    """M_j = R_jᵀ · R_c ``(P, 3, 3)`` for every palette entry in ``pose``: ``rotate_sh(T,
    M_j)`` turns a character-frame transfer into entry j's frame, ``rotate_sh(T, M_jᵀ)``
    back. Leaves ``rig.joint_matrices``, the latest frame's, alone."""
    matrices = rig.global_matrices(pose)
    joints = rig.mesh.palette_matrices(matrices)
    axes = joint_rotations(joints, np.empty((len(joints), 3, 3)))  # rows: R_jᵀ
    return axes @ rig.skeleton.character_frame(matrices)[:3, :3]


class JointLighting:
    """The light of every block in its joint's frame, for a model of joint-frame blocks.

    ``frames`` ``(B,)``: the palette entry of each block; ``palette_size``: P. ``update``
    takes the first two columns of each entry's joint matrix, makes its frame
    (:class:`FrameAxes`), turns the world light into every frame and the character
    frame (which a frame reports too) in one batched rotation, then gathers it per
    block: all on rotations as columns, in its own buffers.
    """

    def __init__(self, frames, order, palette_size):
        entries, block_entry = np.unique(np.asarray(frames, dtype=np.intp), return_inverse=True)
        if len(entries) and not 0 <= entries[0] <= entries[-1] < palette_size:
            raise ValueError(f"block frames must be palette entries below {palette_size}")
        count, size = len(entries) + 1, order * order
        self._rotation = light_rotations(order, count)
        # flat positions in the (P, 4, 4) joint matrices of c₀, c₁: rows (column, component)
        column, component = np.divmod(np.arange(6), 3)
        self._columns_index = entries[None, :] * 16 + (component * 4 + column)[:, None]
        self._columns = np.empty((6, len(entries)))
        self._axes = FrameAxes(len(entries))
        coefficient = np.arange(size)[:, None]
        self._block_index = self._rotation.flat_index(coefficient, np.arange(3), block_entry[:, None, None])
        self._character_index = self._rotation.flat_index(coefficient, np.arange(3), count - 1)
        self._turned = np.empty(3 * size * count, np.float32)  # what blocks fold with: float32, as they are
        self._character_rotation = self._rotation.entries[:, -1].reshape(3, 3)  # a view: Rᵀ of the character frame
        self.block_lighting = np.empty((len(block_entry), size, 3), np.float32)

    def update(self, joint_matrices, character_frame, world_lighting, character_lighting):
        """Block lights ``(B, n², 3)`` float32 (the buffer) for joint matrices ``(P, 4, 4)``
        (C-contiguous); ``character_lighting`` ``(n², 3)`` receives the light in the
        character frame."""
        np.take(joint_matrices.reshape(-1), self._columns_index, out=self._columns, mode="clip")
        self._axes.compute(self._columns[:3], self._columns[3:], self._rotation.entries[:, :-1])
        self._character_rotation[...] = character_frame[:3, :3].T
        np.copyto(self._turned, self._rotation.turn(world_lighting).reshape(-1))
        np.take(self._turned, self._character_index, out=character_lighting, mode="clip")
        np.take(self._turned, self._block_index, out=self.block_lighting, mode="clip")
        return self.block_lighting
