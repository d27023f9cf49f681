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


def joint_rotations(matrices, out):
    """Rows of ``out`` ``(U, 3, 3)``: the frame axes x, y, z of each matrix ``(U, ≥3, ≥3)``
    (each rotation R transposed: Rᵀ maps scene directions into the joint's frame); the
    identity where a matrix has no frame."""
    columns = matrices[:, :3, :3]
    x, y, z = out[:, 0], out[:, 1], out[:, 2]
    np.copyto(x, columns[:, :, 0])
    x_length = np.sqrt(np.einsum("ui,ui->u", x, x))
    x /= np.maximum(x_length, DEGENERATE)[:, None]
    np.copyto(y, columns[:, :, 1])
    y -= np.einsum("ui,ui->u", x, y)[:, None] * x
    y_length = np.sqrt(np.einsum("ui,ui->u", y, y))
    y /= np.maximum(y_length, DEGENERATE)[:, None]
    for axis in range(3):  # z = x × y
        first, second = (axis + 1) % 3, (axis + 2) % 3
        np.multiply(x[:, first], y[:, second], out=z[:, axis])
        z[:, axis] -= x[:, second] * y[:, first]
    degenerate = (x_length < DEGENERATE) | (y_length < DEGENERATE)
    if degenerate.any():
        out[degenerate] = np.eye(3)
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

    ``frames`` ``(B,)``: the palette entry of each block. ``update`` turns the world light
    into each entry's frame (and the character frame, which a frame reports too) in one
    batched rotation, then gathers it per block, in its own buffers.
    """

    def __init__(self, frames, order):
        self.entries, self.block_entry = np.unique(np.asarray(frames, dtype=np.intp), return_inverse=True)
        count, size = len(self.entries) + 1, order * order
        self._rotation = light_rotations(order, count)
        self._matrices = np.empty((count - 1, 4, 4))
        self._inverse = np.empty((count, 3, 3))  # Rᵀ per entry, the character frame's last
        self._turned_rows = np.empty((count, 3, size), np.float32)  # lights as RGB rows: the fold's layout
        self._block_rows = np.empty((len(self.block_entry), 3, size), np.float32)
        self.block_lighting = self._block_rows.transpose(0, 2, 1)

    def update(self, joint_matrices, character_frame, world_lighting, character_lighting):
        """Block lights ``(B, n², 3)`` float32 (the buffer) for joint matrices ``(P, 4, 4)``;
        ``character_lighting`` ``(n², 3)`` receives the light in the character frame."""
        np.take(joint_matrices, self.entries, axis=0, out=self._matrices, mode="clip")  # entries < P: checked
        joint_rotations(self._matrices, self._inverse[:-1])
        self._inverse[-1] = character_frame[:3, :3].T
        self._rotation.rotate(world_lighting, self._inverse, self._turned_rows.transpose(0, 2, 1))
        character_lighting[...] = self._turned_rows[-1].T
        np.take(self._turned_rows, self.block_entry, axis=0, out=self._block_rows, mode="clip")
        return self.block_lighting
