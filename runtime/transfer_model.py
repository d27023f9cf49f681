"""The transfer model of an asset: every vertex's SH transfer as a linear function of
the pose features (FORMAT.md §3.4), evaluated exactly as the exporter fitted it."""

import numpy as np


class TransferModel:
    """T(f) = vertex_basis · (coefficients · [1, pose_basisᵀ (f − feature_mean)]).

    ``coefficients`` ``(K, C, A+1)``; ``feature_mean`` ``(F,)`` (None: zeros);
    ``pose_basis`` ``(F, A)`` (None: identity, A = F); ``vertex_basis`` ``(V, K)``
    (None: identity, K = V). All float32 once decoded.
    """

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

    @classmethod
    def from_asset(cls, asset):
        """The model of a loaded asset (``format.Asset``), quantized tensors decoded."""
        def tensor(name):
            return asset.float32(name) if name in asset else None

        return cls(asset.float32("model/coefficients"), tensor("model/feature_mean"),
                   tensor("model/pose_basis"), tensor("model/vertex_basis"))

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
