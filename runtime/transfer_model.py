"""The transfer model of an asset: every vertex's SH transfer as a linear function of
the pose features, evaluated exactly as the exporter fitted it: one vertex basis for the
whole mesh (FORMAT.md §3.4), one per vertex block (§3.5), or one per vertex block in
the frame of its joint (§3.6)."""

import numpy as np

from ..format.quantize import decode
from ..format.schema import BLOCK_GROUPS

BLOCK_TENSORS = ("coefficients", "feature_mean", "pose_basis", "projection", "basis")


def model_from_tensors(stored):
    """The transfer model of stored tensors (name → array, as an asset or an export
    holds them), quantized ones decoded: one global basis, vertex blocks (in the
    character frame or in their joints' frames), or None."""
    def floats(name):
        return decode(stored[name], stored.get(f"{name}.scale"), stored.get(f"{name}.offset")) \
            if name in stored else None

    if "model/coefficients" in stored:
        return TransferModel(*(floats(f"model/{name}") for name in
                               ("coefficients", "feature_mean", "pose_basis", "vertex_basis")))
    for group in BLOCK_GROUPS:  # joint_blocks adds each block's frame
        if f"{group}/coefficients" in stored:
            return BlockTransferModel(*(floats(f"{group}/{name}") for name in BLOCK_TENSORS), stored[f"{group}/rows"],
                                      frames=stored.get(f"{group}/frames"))
    return None


class TransferModel:
    """T(f) = vertex_basis · (coefficients · [1, pose_basisᵀ (f − feature_mean)]).

    ``coefficients`` ``(K, C, A+1)``; ``feature_mean`` ``(F,)`` (None: zeros);
    ``pose_basis`` ``(F, A)`` (None: identity, A = F); ``vertex_basis`` ``(V, K)``
    (None: identity, K = V). All float32 once decoded.
    """

    frames = None  # transfer in the character frame

    def __init__(self, coefficients, feature_mean=None, pose_basis=None, vertex_basis=None):
        self.coefficients = np.asarray(coefficients, dtype=np.float32)
        components = self.coefficients.shape[2] - 1
        self.pose_basis = None if pose_basis is None else np.asarray(pose_basis, dtype=np.float32)
        features = components if self.pose_basis is None else self.pose_basis.shape[0]
        self.feature_mean = (np.zeros(features, np.float32) if feature_mean is None
                             else np.asarray(feature_mean, dtype=np.float32))
        # kept as (K, V) rows: a frame's radiance is then one (3, K)·(K, V) product
        self._basis_rows = None if vertex_basis is None else np.ascontiguousarray(
            np.asarray(vertex_basis, dtype=np.float32).T)
        self.vertex_basis = None if vertex_basis is None else self._basis_rows.T
        self.feature_count = features
        self._pose = np.empty(components + 1, dtype=np.float32)
        self._pose[0] = 1.0
        self._centred = np.empty(features, dtype=np.float32)
        self._reduced = np.empty(self.coefficients.shape[:2], dtype=np.float32)
        self._weight_rows = np.empty((3, self.coefficients.shape[0]), dtype=np.float32)  # Wᵀ

    @property
    def vertex_components(self):
        """K: the rows of ``coefficients`` (the vertex count when there is no vertex basis)."""
        return self.coefficients.shape[0]

    @property
    def pose_components(self):
        """A: the pose coordinates the coefficients take (F without a pose basis)."""
        return self.coefficients.shape[2] - 1

    @property
    def weight_shape(self):
        """Shape of :attr:`weights`: an RGB weight per vertex component."""
        return (self.vertex_components, 3)

    def vertex_rows(self):
        """The vertex basis ``(V, K)`` and every vertex's block ``(V,)`` (all 0: one
        block), as :meth:`BlockTransferModel.vertex_rows`; None without a basis."""
        if self.vertex_basis is None:
            return None
        return self.vertex_basis, np.zeros(len(self.vertex_basis), np.uint32)

    def pose_coordinates(self, features):
        """[1, a] with a = pose_basisᵀ (f − feature_mean): what the coefficients multiply
        (the model's own buffer)."""
        features = np.asarray(features)
        if features.shape != (self.feature_count,):
            raise ValueError(f"pose features must have shape ({self.feature_count},), got {features.shape}")
        np.subtract(features, self.feature_mean, out=self._centred)
        if self.pose_basis is None:
            self._pose[1:] = self._centred
        else:
            np.matmul(self._centred, self.pose_basis, out=self._pose[1:])
        return self._pose

    def evaluate(self, features, out=None):
        """Transfer ``(V, C)`` float32 of every vertex for pose features ``f``; with
        ``out`` nothing the size of the mesh is allocated."""
        pose = self.pose_coordinates(features)
        if self.vertex_basis is None:
            return np.matmul(self.coefficients, pose, out=out)
        np.matmul(self.coefficients, pose, out=self._reduced)
        return np.matmul(self.vertex_basis, self._reduced, out=out)

    def lighting_weights(self, features, lighting):
        """W ``(K, 3)`` = (coefficients · [1, a]) · L for character-frame RGB lighting
        ``L (C, 3)`` float32: pose and lighting folded into one small vector per vertex
        component, so a frame's radiance is ``vertex_basis · W`` (the model's buffer)."""
        pose = self.pose_coordinates(features)
        np.matmul(self.coefficients, pose, out=self._reduced)
        np.matmul(lighting.T, self._reduced.T, out=self._weight_rows)
        return self._weight_rows.T

    @property
    def weights(self):
        """W ``(K, 3)`` of the last :meth:`lighting_weights` or :meth:`irradiance` call."""
        return self._weight_rows.T

    def irradiance(self, features, lighting, out):
        """Σ_k T_k L_k ``(V, 3)`` float32 per vertex: V × K work, never V × C × A.
        Fastest when ``out`` is channel-planar (``out.T`` contiguous), as frames are."""
        weights = self.lighting_weights(features, lighting)
        if self.vertex_basis is None:
            out[...] = weights
        elif out.T.flags.c_contiguous:
            np.matmul(self._weight_rows, self._basis_rows, out=out.T)
        else:
            np.matmul(self.vertex_basis, weights, out=out)
        return out

    def evaluate_batch(self, features):
        """Transfer ``(N, V, C)`` float32 for ``(N, F)`` pose features, as matrix products
        (for tools that evaluate many poses; a frame uses :meth:`evaluate`)."""
        features = np.atleast_2d(np.asarray(features, dtype=np.float32))
        centred = features - self.feature_mean
        coords = centred if self.pose_basis is None else centred @ self.pose_basis
        pose = np.concatenate([np.ones((len(coords), 1), np.float32), coords], axis=1)  # (N, A+1)
        k, c, _ = self.coefficients.shape
        reduced = (self.coefficients.reshape(k * c, -1) @ pose.T).reshape(k, c, -1)
        if self.vertex_basis is not None:
            reduced = (self.vertex_basis @ reduced.reshape(k, -1)).reshape(-1, c, len(pose))
        return np.ascontiguousarray(reduced.transpose(2, 0, 1))


class BlockTransferModel:
    """Vertex blocks (FORMAT.md §3.5): each block of W vertex slots has its own pose
    directions and its own vertex basis of K components, so a frame costs V × K.

    a = pose_basisᵀ (f − feature_mean); for block b, x_b = [1, projection[b]ᵀ a],
    Z_b = coefficients[b] · x_b ``(K, C)``, and vertex v, in slot ``rows[v]`` = b·W + s,
    has T_v = basis[b, s] · Z_b. All float32 once decoded; frames' buffers are float32.

    ``frames`` ``(B,)`` (§3.6): the palette entry in whose frame each block's transfer
    lives (None: the character frame). Lighting is then one light per block, turned
    into that frame (``joint_frames.JointLighting``).
    """

    def __init__(self, coefficients, feature_mean, pose_basis, projection, basis, rows, frames=None):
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
        slots = self.basis.shape[1]
        if len(self.rows) and (self.rows.min() < 0 or self.rows.max() >= b * slots):
            raise ValueError(f"block rows must be slots below B·W = {b * slots}")
        # laid out for the fast products: x_bᵀ · coefficients_bᵀ per block giving Z_b (K, C), so
        # that lights ``(B, C, 3)`` fold into W_b with every operand contiguous; one (A, B·R) projection
        self._coefficient_rows = np.ascontiguousarray(self.coefficients.reshape(b, k * c, r1).transpose(0, 2, 1))
        self._projection_columns = np.ascontiguousarray(
            self.projection.transpose(1, 0, 2).reshape(self.projection.shape[1], -1))
        self._basis_columns = np.ascontiguousarray(self.basis.transpose(0, 2, 1))  # (B, K, S)
        # radiance is made block by block into channel planes (3, B, W): vertex v's channel
        # j sits at rows[v] of plane j, gathered plane by plane into a channel-planar frame
        # with one index (V,) that stays in cache for the three
        self._planes = np.empty((3, b, slots), np.float32)
        self._block_radiance = self._planes.transpose(1, 0, 2)  # (B, 3, W), what the product writes
        self._centred = np.empty(self.feature_count, np.float32)
        self._coordinates = np.empty(self.pose_basis.shape[1], np.float32)
        self._directions = np.empty(b * (r1 - 1), np.float32)  # u_b of every block
        self._pose = np.ones((b, 1, r1), np.float32)  # [1, u_b] per block
        self._reduced = np.empty((b, 1, k * c), np.float32)
        self._weights = np.empty((b, k, 3), np.float32)  # W_b
        self._block_transfer = None  # (B, W, C), made on the first evaluate

    @property
    def pose_components(self):
        """A: the model's principal pose coordinates (each block takes R of them)."""
        return self.pose_basis.shape[1]

    @property
    def weight_shape(self):
        """Shape of :attr:`weights`: K RGB weights per block."""
        return (self.block_count * self.vertex_components, 3)

    def vertex_rows(self):
        """Each vertex's row of its block's basis ``(V, K)`` and its block ``(V,)``: what
        a shader sums against ``weights[block·K + k]``."""
        block, slot = np.divmod(self.rows, self.basis.shape[1])
        return self.basis[block, slot], block.astype(np.uint32)

    def vertex_frames(self):
        """The palette entry of each vertex's frame ``(V,)`` (None: the character frame)."""
        return None if self.frames is None else self.frames[self.rows // self.basis.shape[1]]

    def _block_coordinates(self, features):
        features = np.asarray(features)
        if features.shape != (self.feature_count,):
            raise ValueError(f"pose features must have shape ({self.feature_count},), got {features.shape}")
        np.subtract(features, self.feature_mean, out=self._centred)
        np.matmul(self._centred, self.pose_basis, out=self._coordinates)
        np.matmul(self._coordinates, self._projection_columns, out=self._directions)
        self._pose[:, 0, 1:] = self._directions.reshape(self._pose[:, 0, 1:].shape)
        np.matmul(self._pose, self._coefficient_rows, out=self._reduced)
        return self._reduced.reshape(self.coefficients.shape[:3])  # Z_b (B, K, C)

    def evaluate(self, features, out=None):
        """Transfer ``(V, C)`` float32 of every vertex for pose features ``f``, each in
        its block's frame (``Character.transfer`` turns joint frames into the character's)."""
        reduced = self._block_coordinates(features)  # Z_b (B, K, C)
        if self._block_transfer is None:
            self._block_transfer = np.empty((self.block_count, self.basis.shape[1], reduced.shape[2]), np.float32)
        np.matmul(self.basis, reduced, out=self._block_transfer)
        flat = self._block_transfer.reshape(-1, reduced.shape[2])
        if out is None:
            return flat[self.rows]
        return np.take(flat, self.rows, axis=0, out=out, mode="clip")  # rows < B·W: checked above

    def lighting_weights(self, features, lighting):
        """W ``(B·K, 3)``: pose and lighting folded per block and vertex component (the
        model's buffer). ``lighting``: ``(C, 3)`` in the character frame, or ``(B, C, 3)``,
        each block's in its own frame."""
        if lighting.ndim == 2 and self.frames is not None:
            raise ValueError("a model in joint frames takes one light per block (B, C, 3), turned into its frame")
        np.matmul(self._block_coordinates(features), lighting, out=self._weights)
        return self.weights

    @property
    def weights(self):
        """W ``(B·K, 3)`` of the last :meth:`lighting_weights` or :meth:`irradiance` call."""
        return self._weights.reshape(self.weight_shape)

    def irradiance(self, features, lighting, out):
        """Σ_k T_k L_k ``(V, 3)`` float32 per vertex: V × K work. Fastest when ``out`` is
        channel-planar (``out.T`` contiguous), as frames are."""
        self.lighting_weights(features, lighting)
        np.matmul(self._weights.transpose(0, 2, 1), self._basis_columns, out=self._block_radiance)
        for plane, channel in zip(self._planes, out.T):
            np.take(plane.reshape(-1), self.rows, out=channel, mode="clip")
        return out

    def evaluate_batch(self, features):
        """Transfer ``(N, V, C)`` float32 for ``(N, F)`` pose features, in the blocks' frames."""
        features = np.atleast_2d(np.asarray(features, dtype=np.float32))
        coordinates = (features - self.feature_mean) @ self.pose_basis  # (N, A)
        block_pose = np.einsum("na,bar->nbr", coordinates, self.projection)
        pose = np.concatenate([np.ones(block_pose.shape[:2] + (1,), np.float32), block_pose], axis=2)
        reduced = np.einsum("bkcr,nbr->nbkc", self.coefficients, pose)
        transfer = np.einsum("bsk,nbkc->nbsc", self.basis, reduced)
        return np.ascontiguousarray(transfer.reshape(len(features), -1, transfer.shape[3])[:, self.rows])
