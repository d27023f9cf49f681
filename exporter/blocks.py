"""Vertex blocks: the fitted model reduced block by block instead of by one global basis.

After clustered PCA (Sloan et al. 2003), with the pose reduced per block as well: the
vertices are grouped by the joint that moves them most, and each block keeps

- its own few pose directions ``a_b`` within the model's principal pose coordinates
  (a reduced-rank regression of the block's slopes, weighted by the training spread),
- its own vertex basis of ``K`` components (a weighted SVD of the block's model, the
  constant column weighted by √N as the global reduction does).

A vertex then costs K products per frame instead of the global basis's v′, and the
bases fit the local structure. Measured against the paper's reduction by
``benchmarks/size_accuracy.py``; not yet in the asset format.
"""

from dataclasses import dataclass

import numpy as np

from ..format.quantize import decode, encode
from .fit import tensor_bytes
from .metrics import coefficient_weights


def dominant_joint_blocks(mesh):
    """Vertex indices of each block: the vertices whose largest skin weight is on the
    same palette node."""
    strongest = mesh.palette_nodes[mesh.joints[np.arange(mesh.vertex_count), np.argmax(mesh.weights, axis=1)]]
    return [np.flatnonzero(strongest == node) for node in np.unique(strongest)]


@dataclass
class Block:
    vertices: np.ndarray  # (V_b,) vertex indices
    projection: np.ndarray  # (A, a_b): block pose coordinates u = projectionᵀ a
    coefficients: np.ndarray  # (K, C, a_b + 1)
    basis: np.ndarray  # (V_b, K)


class BlockModel:
    """A fit reduced by vertex blocks, stored under ``encodings`` (basis, the rest)."""

    def __init__(self, fit, blocks, pose_components, vertex_components, encodings=("I8", "F16")):
        self.feature_mean, self.pose_basis = fit.feature_mean_, fit.pose_basis_
        self.shape, self.encodings = fit.shape_, encodings
        self.pose_components, self.vertex_components = pose_components, vertex_components
        self.blocks = [_reduce_block(fit, vertices, pose_components, vertex_components, encodings)
                       for vertices in blocks]

    @property
    def bytes(self):
        basis, rest = self.encodings
        size = tensor_bytes(self.feature_mean.shape, "F32") + tensor_bytes(self.pose_basis.shape, rest)
        for block in self.blocks:
            size += (tensor_bytes(block.projection.shape, rest) + tensor_bytes(block.coefficients.shape, rest)
                     + tensor_bytes(block.basis.shape, basis))
        return size + 2 * self.shape[0]  # a block index per vertex

    def evaluate(self, features):
        """Transfer ``(V, C)`` float32 for pose features ``(F,)``."""
        a = (np.asarray(features) - self.feature_mean) @ self.pose_basis
        out = np.empty(self.shape, np.float32)
        for block in self.blocks:
            x = np.concatenate([[1.0], a @ block.projection])
            out[block.vertices] = block.basis @ (block.coefficients @ x)
        return out


def _reduce_block(fit, vertices, pose_components, vertex_components, encodings):
    c = fit.shape_[1]
    root_w = np.sqrt(coefficient_weights(c))
    spread = np.sqrt(fit.pose_variances_)  # the principal coordinates are uncorrelated
    slopes = fit.coefficients_[vertices, :, 1:] * root_w[None, :, None]  # (V_b, C, A), weighted for E
    u, s, vt = np.linalg.svd(slopes.reshape(-1, len(spread)) * spread, full_matrices=False)
    r = min(pose_components, len(s))
    projection = vt[:r].T / np.where(spread > 0, spread, np.inf)[:, None]  # (A, r): u = projectionᵀ a, unit spread
    reduced = (u[:, :r] * s[:r]).reshape(len(vertices), c, r)
    constant = fit.coefficients_[vertices, :, 0] * root_w * np.sqrt(fit.frames_)  # weighted by its spread √N
    model = np.concatenate([constant[:, :, None], reduced], axis=2).reshape(len(vertices), -1)
    left, sigma, right = np.linalg.svd(model, full_matrices=False)
    k = min(vertex_components, len(sigma))
    basis = left[:, :k] * sigma[:k]
    norms = np.linalg.norm(basis, axis=0)
    norms[norms == 0] = 1.0
    coefficients = (right[:k] * norms[:, None]).reshape(k, c, r + 1)
    coefficients[:, :, 0] /= np.sqrt(fit.frames_)
    coefficients /= root_w[None, :, None]
    basis_encoding, rest = encodings
    return Block(vertices, _stored(projection, rest), _stored(coefficients, rest), _stored(basis / norms, basis_encoding))


def _stored(values, encoding):
    """``values`` as they read back after storing under ``encoding``."""
    stored = encode("block", values.astype(np.float32), encoding)
    return decode(stored["block"], stored.get("block.scale"), stored.get("block.offset"))
