"""The transfer model of an asset: every vertex's SH transfer as a linear function of
the pose features, evaluated exactly as the exporter fitted it: one vertex basis for the
whole mesh (FORMAT.md §3.4), one per vertex block (§3.5), or one per vertex block in
the frame of its joint (§3.6).

A model is immutable and shared. The frame's two stages run for ``I`` instances at once,
in the caller's :class:`ModelWork`:

- :meth:`fold`: pose features ``(I, F)`` and block lights ``(B | 1, I, 3, C)`` into the
  block weights ``(B, I, 3, K)`` float32, Wᵀ_b = L_bᵀ · Z_b with Z_b ``(C, K)`` the
  block's transfer coefficients at the pose: what a GPU needs, beside the vertex basis;
- :meth:`radiance`: the weights expanded over the vertices, Σ_k B[v, k] W[b_v, k], into
  ``(V, I, 3)`` float32. For a crowd both are large matrix products, and the radiance
  is gathered into vertex order a whole row (every instance's RGB) at a time.

A global basis is one block (B = 1) whose slots are the vertices.

A model with a ``feature_range`` and a ``coordinate_range`` (FORMAT.md §3.4) clamps a
pose's features, then its principal coordinates, to the boxes of its training poses
before anything else: a pose outside the poses it was fitted on is answered as a
nearby pose within them, not by extending the linear model past where it was measured
(docs/NOTEBOOK.md, "Extrapolation").
"""

from dataclasses import dataclass

import numpy as np

from ..format.codec import model_arrays
from .frozen import Frozen

FOLD_CHUNK_BYTES = 2 ** 18  # a crowd's Z for this many bytes of blocks at a time, folded while in cache
FOLD_BYTES_PER_INSTANCE = 2 ** 15  # … and at most this many per instance


def model_from_tensors(stored):
    """The transfer model of stored tensors (name → array, as an asset or an export
    holds them), quantized ones decoded: one global basis, vertex blocks (in the
    character frame or in their joints' frames), or None."""
    found = model_arrays(stored)
    if found is None:
        return None
    group, arrays = found
    return TransferModel(**arrays) if group == "model" else BlockTransferModel(**arrays)


class TransferModel(Frozen):
    """T(f) = vertex_basis · (coefficients · [1, pose_basisᵀ (f − feature_mean)]).

    ``coefficients`` ``(K, C, A+1)``; ``feature_mean`` ``(F,)`` (None: zeros);
    ``pose_basis`` ``(F, A)`` (None: identity, A = F); ``vertex_basis`` ``(V, K)``
    (None: identity, K = V); ``feature_range`` ``(2, F)`` and ``coordinate_range``
    ``(2, A)``: lows and highs (None: no clamping). All float32 once decoded.
    """

    frames = None  # transfer in the character frame
    block_count = 1

    def __init__(self, coefficients, feature_mean=None, pose_basis=None, vertex_basis=None, feature_range=None,
                 coordinate_range=None):
        self.coefficients = np.asarray(coefficients, dtype=np.float32)
        k, c, a1 = self.coefficients.shape
        self.pose_basis = None if pose_basis is None else np.asarray(pose_basis, dtype=np.float32)
        features = a1 - 1 if self.pose_basis is None else self.pose_basis.shape[0]
        self.feature_mean = (np.zeros(features, np.float32) if feature_mean is None
                             else np.asarray(feature_mean, dtype=np.float32))
        # laid out for the fast products: [1, a] · rows gives Z (C, K)
        self._coefficient_rows = np.ascontiguousarray(self.coefficients.transpose(2, 1, 0).reshape(a1, c * k))
        self.vertex_basis = None if vertex_basis is None else np.ascontiguousarray(vertex_basis, dtype=np.float32)
        self.feature_count = features
        self.feature_range = _box(feature_range, features, "feature")
        self.coordinate_range = _box(coordinate_range, a1 - 1, "coordinate")

    @property
    def vertex_components(self):
        """K: the rows of ``coefficients`` (the vertex count when there is no vertex basis)."""
        return self.coefficients.shape[0]

    @property
    def pose_components(self):
        """A: the pose coordinates the coefficients take (F without a pose basis)."""
        return self.coefficients.shape[2] - 1

    @property
    def sh_size(self):
        """C = n²: the SH coefficients of each vertex's transfer."""
        return self.coefficients.shape[1]

    def vertex_rows(self):
        """The vertex basis ``(V, K)`` and every vertex's block ``(V,)`` (all 0: one
        block), as :meth:`BlockTransferModel.vertex_rows`; None without a basis."""
        if self.vertex_basis is None:
            return None
        return self.vertex_basis, np.zeros(len(self.vertex_basis), np.uint32)

    def pose_coordinates(self, features):
        """[1, a] ``(…, A+1)`` with a = pose_basisᵀ (f − feature_mean), f and a clamped to
        their boxes: what the coefficients multiply (an analysis call: it allocates)."""
        coordinates = _principal_coordinates(self, features)
        return np.concatenate([np.ones(coordinates.shape[:-1] + (1,), np.float32), coordinates], axis=-1)

    def new_work(self, count):
        """The buffers of :meth:`fold` and :meth:`radiance` for ``count`` instances."""
        k, c, a1 = self.coefficients.shape
        return ModelWork(np.empty((count, self.feature_count), np.float32), np.ones((count, a1), np.float32),
                         np.empty((count, c * k), np.float32))

    def fold(self, features, lights, out, work):
        """Block weights ``out`` ``(1, I, 3, K)`` for features ``(I, F)`` and character-frame
        lights ``(1, I, 3, C)`` float32 (see the module)."""
        _centre(features, self.feature_range, self.feature_mean, work.centred)
        if self.pose_basis is None:
            work.pose[:, 1:] = work.centred
        else:
            np.matmul(work.centred, self.pose_basis, out=work.pose[:, 1:])
        _clamp(work.pose[:, 1:], self.coordinate_range)
        np.matmul(work.pose, self._coefficient_rows, out=work.reduced)
        k, c, _ = self.coefficients.shape
        np.matmul(lights[0], work.reduced.reshape(len(work.reduced), c, k), out=out[0])
        return out

    def radiance(self, weights, out, work):
        """Σ_k B[v, k] W_k per vertex into ``out`` ``(V, I, 3)``: V × K work per instance,
        one product for the crowd."""
        if self.vertex_basis is None:  # the weights are per vertex already
            out[...] = weights[0].transpose(2, 0, 1)
            return out
        rows = weights[0].reshape(-1, weights.shape[-1])  # (3I, K)
        np.matmul(self.vertex_basis, rows.T, out=out.reshape(len(out), -1))
        return out

    def evaluate(self, features, out=None):
        """Transfer ``(V, C)`` float32 of every vertex for pose features ``f`` (analysis)."""
        return _written(out, self.evaluate_batch(features)[0])

    def evaluate_batch(self, features):
        """Transfer ``(N, V, C)`` float32 for ``(N, F)`` pose features, as matrix products
        (for tools that evaluate many poses)."""
        pose = self.pose_coordinates(np.atleast_2d(features))  # (N, A+1)
        k, c, _ = self.coefficients.shape
        reduced = (self.coefficients.reshape(k * c, -1) @ pose.T).reshape(k, c, -1)
        if self.vertex_basis is not None:
            reduced = (self.vertex_basis @ reduced.reshape(k, -1)).reshape(-1, c, len(pose))
        return np.ascontiguousarray(reduced.transpose(2, 0, 1))


class BlockTransferModel(Frozen):
    """Vertex blocks (FORMAT.md §3.5): each block of W vertex slots has its own pose
    directions and its own vertex basis of K components, so a frame costs V × K.

    a = pose_basisᵀ (f − feature_mean); for block b, x_b = [1, projection[b]ᵀ a],
    Z_b = coefficients[b] · x_b ``(K, C)``, and vertex v, in slot ``rows[v]`` = b·W + s,
    has T_v = basis[b, s] · Z_b. All float32 once decoded.

    ``frames`` ``(B,)`` (§3.6): the palette entry in whose frame each block's transfer
    lives (None: the character frame). Lighting is then one light per block, turned
    into that frame (``joint_frames.JointLighting``). ``feature_range`` ``(2, F)`` clamps
    f, and ``coordinate_range`` ``(2, A)`` a, before the blocks see them (None: no
    clamping).
    """

    def __init__(self, coefficients, feature_mean, pose_basis, projection, basis, rows, frames=None,
                 feature_range=None, coordinate_range=None):
        self.coefficients = np.asarray(coefficients, dtype=np.float32)  # (B, K, C, R+1)
        b, k, c, r1 = self.coefficients.shape
        self.feature_mean = np.asarray(feature_mean, dtype=np.float32)
        self.pose_basis = np.asarray(pose_basis, dtype=np.float32)
        self.projection = np.asarray(projection, dtype=np.float32)
        self.basis = np.asarray(basis, dtype=np.float32)  # (B, W, K)
        self.rows = np.asarray(rows, dtype=np.intp)
        self.frames = None if frames is None else np.asarray(frames, dtype=np.intp)
        if self.frames is not None and self.frames.shape != (b,):
            raise ValueError(f"block frames must be one palette entry per block ({b}), got shape {self.frames.shape}")
        self.feature_count, self.block_count, self.vertex_components = len(self.feature_mean), b, k
        self.feature_range = _box(feature_range, self.feature_count, "feature")
        self.coordinate_range = _box(coordinate_range, self.pose_basis.shape[1], "coordinate")
        slots = self.basis.shape[1]
        if len(self.rows) and (self.rows.min() < 0 or self.rows.max() >= b * slots):
            raise ValueError(f"block rows must be slots below B·W = {b * slots}")
        # laid out for the fast products: x_b · rows_b gives Z_b (C, K) for every instance
        # of a block at once, and one (A, B·R) projection
        self._coefficient_rows = np.ascontiguousarray(self.coefficients.transpose(0, 3, 2, 1).reshape(b, r1, c * k))
        self._projection_columns = np.ascontiguousarray(
            self.projection.transpose(1, 0, 2).reshape(self.projection.shape[1], -1))

    @property
    def pose_components(self):
        """A: the model's principal pose coordinates (each block takes R of them)."""
        return self.pose_basis.shape[1]

    @property
    def sh_size(self):
        """C = n²: the SH coefficients of each vertex's transfer."""
        return self.coefficients.shape[2]

    def vertex_rows(self):
        """Each vertex's row of its block's basis ``(V, K)`` and its block ``(V,)``: what
        a shader sums against its block's K weights."""
        block, slot = np.divmod(self.rows, self.basis.shape[1])
        return self.basis[block, slot], block.astype(np.uint32)

    def vertex_frames(self):
        """The palette entry of each vertex's frame ``(V,)`` (None: the character frame)."""
        return None if self.frames is None else self.frames[self.rows // self.basis.shape[1]]

    def new_work(self, count):
        """The buffers of :meth:`fold` and :meth:`radiance` for ``count`` instances."""
        b, k, c, r1 = self.coefficients.shape
        # blocks whose Z stays in cache, and a small crowd's buffer no larger than its share
        chunk = max(1, min(b, min(FOLD_CHUNK_BYTES, FOLD_BYTES_PER_INSTANCE * count) // (count * c * k * 4)))
        return ModelWork(np.empty((count, self.feature_count), np.float32), np.ones((b, count, r1), np.float32),
                         np.empty((chunk, count, c * k), np.float32), np.empty((count, self.pose_components), np.float32),
                         np.empty((count, b * (r1 - 1)), np.float32))

    def fold(self, features, lights, out, work):
        """Block weights ``out`` ``(B, I, 3, K)`` for features ``(I, F)`` and block lights
        ``(B, I, 3, C)`` (each in its block's frame), or ``(1, I, 3, C)`` in the
        character frame for a model without joint frames (see the module)."""
        _centre(features, self.feature_range, self.feature_mean, work.centred)
        np.matmul(work.centred, self.pose_basis, out=work.coordinates)
        _clamp(work.coordinates, self.coordinate_range)
        np.matmul(work.coordinates, self._projection_columns, out=work.directions)
        count, (b, k, c, r1) = len(features), self.coefficients.shape
        work.pose[:, :, 1:] = work.directions.reshape(count, b, r1 - 1).transpose(1, 0, 2)
        chunk = len(work.reduced)  # Z_b of every instance, a few blocks at a time, folded with the light while in cache
        for start in range(0, b, chunk):
            blocks = slice(start, min(start + chunk, b))
            reduced = work.reduced[:blocks.stop - start]
            np.matmul(work.pose[blocks], self._coefficient_rows[blocks], out=reduced)
            np.matmul(lights[blocks] if len(lights) > 1 else lights, reduced.reshape(len(reduced), count, c, k),
                      out=out[blocks])
        return out

    def radiance(self, weights, out, work):
        """Σ_k B[v, k] W[b_v, k] per vertex into ``out`` ``(V, I, 3)``: V × K work per
        instance, one batched product for the crowd, then one row gather."""
        b, count = weights.shape[:2]
        if work.planes is None:  # radiance is made block by block into slot rows (B, W, I·3): vertex v's
            # row, every instance's RGB, is slot rows[v], gathered into vertex order row by row; made on
            # the first call, so that a crowd drawn on the GPU never holds them
            work.planes = np.empty((b, self.basis.shape[1], 3 * count), np.float32)
        np.matmul(self.basis, weights.reshape(b, 3 * count, -1).transpose(0, 2, 1), out=work.planes)
        np.take(work.planes.reshape(-1, 3 * count), self.rows, axis=0, out=out.reshape(len(out), -1), mode="clip")
        return out

    def evaluate(self, features, out=None):
        """Transfer ``(V, C)`` float32 of every vertex for pose features ``f``, each in
        its block's frame (``Character.transfer`` turns joint frames into the character's)."""
        return _written(out, self.evaluate_batch(features)[0])

    def evaluate_batch(self, features):
        """Transfer ``(N, V, C)`` float32 for ``(N, F)`` pose features, in the blocks' frames."""
        coordinates = _principal_coordinates(self, np.atleast_2d(features))  # (N, A)
        block_pose = np.einsum("na,bar->nbr", coordinates, self.projection)
        pose = np.concatenate([np.ones(block_pose.shape[:2] + (1,), np.float32), block_pose], axis=2)
        reduced = np.einsum("bkcr,nbr->nbkc", self.coefficients, pose)
        transfer = np.einsum("bsk,nbkc->nbsc", self.basis, reduced)
        return np.ascontiguousarray(transfer.reshape(len(coordinates), -1, transfer.shape[3])[:, self.rows])


@dataclass
class ModelWork:
    """One crowd's buffers for a model's :meth:`fold` and :meth:`radiance`: centred
    features, pose coordinates ([1, x] per instance, or per block and instance), the
    coefficients at the pose (Z), and for blocks the principal coordinates, every
    block's directions and the radiance planes."""

    centred: np.ndarray
    pose: np.ndarray
    reduced: np.ndarray
    coordinates: np.ndarray = None
    directions: np.ndarray = None
    planes: np.ndarray = None


def _box(values, count, what):
    """A clamping box as float32 lows and highs ``(2, count)`` (None: none)."""
    if values is None:
        return None
    box = np.asarray(values, dtype=np.float32)
    if box.shape != (2, count):
        raise ValueError(f"a {what} range must be lows and highs of the {count} pose {what}s, got shape {box.shape}")
    return box


def _principal_coordinates(model, features):
    """a = pose_basisᵀ (f − feature_mean) ``(…, A)`` float32 of a model's features, f and
    a clamped to their boxes (the analysis paths; ``fold`` does it in its buffers)."""
    features = _clamped(np.asarray(features, dtype=np.float32), model.feature_range)
    centred = features - model.feature_mean
    return _clamped(centred if model.pose_basis is None else centred @ model.pose_basis, model.coordinate_range)


def _clamped(values, box):
    """``values`` clamped to ``box`` (a new array; the same one without a box)."""
    return values if box is None else np.clip(values, box[0], box[1])


def _clamp(values, box):
    """``values`` clamped to ``box`` in place."""
    if box is not None:
        np.clip(values, box[0], box[1], out=values)


def _centre(features, box, mean, out):
    """f − feature_mean into ``out``, f clamped to its box first: the features are cast
    into ``out`` before anything else, so no step needs a buffer of its own."""
    out[...] = features
    _clamp(out, box)
    return np.subtract(out, mean, out=out)


def _written(out, values):
    if out is None:
        return values
    out[...] = values
    return out
