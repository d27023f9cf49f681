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

from .frozen import Frozen
from .sh import channel_rows, light_rotations

DEGENERATE = 1e-12  # a column shorter than this has no direction


class JointAxes:
    """Gram–Schmidt frames of many joint matrices at once (``shape`` of them: a count,
    or instances × joints), as columns: every operand is a row of those values (small
    numpy calls on strided views cost several times more), in buffers reused from
    frame to frame."""

    def __init__(self, shape):
        shape = np.atleast_1d(shape).tolist()
        self._square = np.empty((3, *shape))
        self._dot, self._product, self._x_length, self._y_length, self._divisor = np.empty((5, *shape))

    def compute(self, first, second, out):
        """``out`` ``(9, *shape)``: rows x, y, z (3 each) of the frame of columns c₀ =
        ``first``, c₁ = ``second`` ``(3, *shape)``; the identity where there is none."""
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
    axes = JointAxes(len(matrices)).compute(columns[0], columns[1], np.empty((9, len(matrices))))
    out[...] = axes.T.reshape(-1, 3, 3)
    return out


def character_to_joint(skeleton, mesh, pose):
    """M_j = R_jᵀ · R_c ``(P, 3, 3)`` for every palette entry in ``pose``: ``rotate_sh(T,
    M_j)`` turns a character-frame transfer into entry j's frame, ``rotate_sh(T, M_jᵀ)``
    back (an analysis call: it allocates)."""
    matrices = skeleton.global_matrices(pose)
    joints = mesh.palette_matrices(matrices)
    axes = joint_rotations(joints, np.empty((len(joints), 3, 3)))  # rows: R_jᵀ
    return axes @ skeleton.character_frame(matrices)[:3, :3]


class JointLighting(Frozen):
    """The light of every block in its frame, for a crowd's instances at once.

    ``frames`` ``(B,)``: the palette entry of each block (None: every block lives in
    the character frame); ``palette_size``: P. Immutable; the buffers are a crowd's
    :class:`LightingWork`. :meth:`update` takes the first two columns of each
    entry's joint matrix, makes its frame (:class:`JointAxes`), turns each
    instance's world light into its frames and its character frame (which the
    instances report too) in batched rotations, a chunk of instances at a time, then
    gathers whole rotations per block: all on rotations as columns.
    """

    def __init__(self, frames, order, palette_size):
        frames = np.zeros(0, np.intp) if frames is None else np.asarray(frames, dtype=np.intp)
        self.entries, block_entry = np.unique(frames, return_inverse=True)
        if len(self.entries) and not 0 <= self.entries[0] <= self.entries[-1] < palette_size:
            raise ValueError(f"block frames must be palette entries below {palette_size}")
        # the rotation each block's light takes: its entry's frame, or (after them) the character frame's
        self._block_turn = block_entry.reshape(-1) if len(frames) else np.array([len(self.entries)])
        self.order, self.palette_size = order, palette_size

    @property
    def block_lights_shape(self):
        """(B, 3, n²) per instance: one light per block (1 in the character frame), channel rows."""
        return (len(self._block_turn), 3, self.order ** 2)

    def new_work(self, count):
        """The buffers of :meth:`update` for ``count`` instances."""
        return LightingWork(self, count)

    def update(self, joint_matrices, character_frames, world_lights, out_blocks, out_character, work):
        """``out_blocks`` ``(B, I, 3, n²)`` float32: each instance's light in each block's
        frame, for joint matrices ``(I, P, 4, 4)`` (C-contiguous), character frames
        ``(I, 4, 4)`` and world lights ``(I, n², 3)``; ``out_character`` ``(I, n², 3)``
        receives the lights in the character frames."""
        turns = len(self.entries)
        entries = work.entries.reshape(3, 3, work.count, turns + 1)
        if turns:
            np.take(joint_matrices.reshape(-1), work.columns_index, out=work.columns, mode="clip")
            work.axes.compute(work.columns[:3], work.columns[3:], entries.reshape(9, work.count, -1)[:, :, :turns])
        entries[:, :, :, turns] = character_frames[:, :3, :3].transpose(2, 1, 0)  # Rᵀ: scene → character
        for chunk, rotation in work.chunks:
            np.copyto(rotation.entries.reshape(9, -1, turns + 1), work.entries[:, chunk])
            rotation.turn(world_lights[chunk], out=work.band_rows[chunk])
        channel_rows(work.band_rows, out=work.turned)
        np.copyto(out_character, work.turned[turns].transpose(0, 2, 1))
        np.take(work.turned, self._block_turn, axis=0, out=out_blocks, mode="clip")
        return out_blocks


class LightingWork:
    """One crowd's buffers for :meth:`JointLighting.update`: where each joint frame's
    first two columns lie in the joint matrices, the frames' axes (the rotations'
    entries, ``(9, I, U)`` for U = turns + 1), and every instance's light turned by each
    rotation, as the rotation writes it (band rows ``(I, 3n², U)``) and rotation-major
    ``(U, I, 3, n²)``, from which each block's light is a gather of whole rotations,
    float32. The rotation's own scratch (in float32 up to order 4, as blocks fold with
    it) is many times larger than its result, so it turns a chunk of instances at a
    time in buffers of about ``ROTATION_CHUNK_BYTES``."""

    def __init__(self, lighting, count):
        turns, size = len(lighting.entries), lighting.order ** 2
        self.count = count
        # flat positions in the (I, P, 4, 4) joint matrices of c₀, c₁: rows (column, component)
        column, component = np.divmod(np.arange(6), 3)
        instance = np.arange(count)[:, None] * (lighting.palette_size * 16)
        self.columns_index = (instance + lighting.entries * 16)[None] + (component * 4 + column)[:, None, None]
        self.columns = np.empty((6, count, turns))
        self.axes = JointAxes((count, turns))
        self.entries = np.empty((9, count, turns + 1), np.float32)
        self.band_rows = np.empty((count, 3 * size, turns + 1), np.float32)
        self.turned = np.empty((turns + 1, count, 3, size), np.float32)
        self.chunks = rotation_chunks(lighting.order, turns + 1, count)


ROTATION_CHUNK_BYTES = 2 ** 18  # a light rotation's scratch at most, unless …
ROTATION_CHUNK_LIGHTS = 8  # … fewer lights than this would fit (an exact rotation above order 4 takes 0.5 MB a light)


def rotation_chunks(order, rotations, count):
    """``[(instances, rotation)]``: slices of ``count`` instances and the float32 light
    rotation, shared by all, that turns a slice's lights by ``rotations`` each. Every
    slice is as wide as the rotation, so the last one ends at the crowd's end,
    overlapping the one before (a few lights turned twice, to the same values)."""
    per_light = light_rotations(order, rotations, 1, np.float32).nbytes
    size = min(count, max(ROTATION_CHUNK_LIGHTS, ROTATION_CHUNK_BYTES // per_light))
    rotation = light_rotations(order, rotations, size, np.float32)
    return [(slice(start, start + size), rotation) for start in
            sorted({min(start, count - size) for start in range(0, count, size)})]
