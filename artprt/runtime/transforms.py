"""Vectorized quaternion and affine-transform math for the per-frame paths.

Quaternions are glTF's: ``(x, y, z, w)``, last axis. Every function works on stacks
(``(..., 4)``) and writes into ``out`` when given one, so the callers that run per frame
can keep their buffers; :func:`polar_rotation` alone works on one 3×3 in scalar
arithmetic, which is faster there than numpy's per-call cost. The exporter checks these
against ``scipy.spatial.transform``.
"""

import numpy as np


def quat_normalize(q, out=None):
    """Scale quaternions to unit length (a zero quaternion becomes the identity)."""
    out = np.empty_like(q) if out is None else out
    norm = np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
    np.divide(q, norm, out=out, where=norm > 0)
    zero = norm[..., 0] == 0
    if zero.any():
        out[zero] = (0.0, 0.0, 0.0, 1.0)
    return out


def quat_slerp(a, b, alpha, out=None):
    """Spherical linear interpolation from ``a`` to ``b`` along the shorter arc.

    ``alpha`` has the batch shape of ``a`` and ``b`` (without the last axis). Nearly equal
    quaternions fall back to normalized linear interpolation, which is exact in the limit.
    """
    out = np.empty_like(a) if out is None else out
    cos = np.einsum("...i,...i->...", a, b)
    sign = np.where(cos < 0.0, -1.0, 1.0)
    cos = np.abs(cos)
    angle = np.arccos(np.minimum(cos, 1.0))
    sin = np.sin(angle)
    close = sin < 1e-6
    safe_sin = np.where(close, 1.0, sin)
    wa = np.where(close, 1.0 - alpha, np.sin((1.0 - alpha) * angle) / safe_sin)
    wb = np.where(close, alpha, np.sin(alpha * angle) / safe_sin) * sign
    np.multiply(a, wa[..., None], out=out)
    out += b * wb[..., None]
    if close.any():
        quat_normalize(out, out=out)
    return out


def quat_multiply(a, b, out=None):
    """Hamilton products a·b of ``(..., 4)`` quaternions (x, y, z, w)."""
    av, aw, bv, bw = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    vector = aw * bv + bw * av + np.cross(av, bv)
    scalar = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([vector, scalar], axis=-1, out=out)


def quat_to_matrix(q, out=None):
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)``."""
    out = np.empty(q.shape[:-1] + (3, 3), dtype=q.dtype) if out is None else out
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    out[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    out[..., 0, 1] = 2.0 * (xy - wz)
    out[..., 0, 2] = 2.0 * (xz + wy)
    out[..., 1, 0] = 2.0 * (xy + wz)
    out[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    out[..., 1, 2] = 2.0 * (yz - wx)
    out[..., 2, 0] = 2.0 * (xz - wy)
    out[..., 2, 1] = 2.0 * (yz + wx)
    out[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return out


def trs_to_matrix(translation, rotation, scale, out=None):
    """Affine matrices ``(..., 4, 4)`` of glTF TRS: M = T · R · S."""
    shape = translation.shape[:-1]
    out = np.empty(shape + (4, 4), dtype=translation.dtype) if out is None else out
    quat_to_matrix(rotation, out=out[..., :3, :3])
    for column in range(3):  # entry by entry: long strided loops, where a broadcast 3×3 runs short ones
        factor = scale[..., column]
        for row in range(3):
            out[..., row, column] *= factor
    out[..., :3, 3] = translation
    out[..., 3, :3] = 0.0
    out[..., 3, 3] = 1.0
    return out


def rigid_part(matrix, out=None):
    """The rotation and translation of an affine matrix, its scale and shear removed.

    The rotation is the polar factor of the 3×3 block (the closest rotation), so it is
    well defined even under non-uniform scale inherited through a rotated parent. It
    is taken from the SVD, whose rounding the bake cache keys depend on (posed
    vertices in the character frame); a runtime frame uses :class:`RigidPartWork`.
    """
    out = np.empty((4, 4), dtype=np.float64) if out is None else out
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    rotation = u @ vt
    if np.linalg.det(rotation) < 0.0:
        u[:, -1] = -u[:, -1]
        rotation = u @ vt
    out[:3, :3] = rotation
    out[:3, 3] = matrix[:3, 3]
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


POLAR_STEPS = 20


def polar_rotation(block):
    """The polar factor of a 3×3 ``block`` (nine floats, row by row) as nine floats, by
    Newton's iteration X ← (γX + (γX)⁻ᵀ)/2 with γ = det(X)^(−1/3), in scalar
    arithmetic (quadratic: one step for a rotation times a scale, five to seven under
    non-uniform scale or shear); None where det ≤ 0 (the nearest orthogonal matrix is a
    reflection) or it does not settle."""
    a, b, c, d, e, f, g, h, i = block
    for _ in range(POLAR_STEPS):
        cofactors = (e * i - f * h, f * g - d * i, d * h - e * g,  # (X⁻ᵀ = cofactors / det)
                     c * h - b * i, a * i - c * g, b * g - a * h,
                     b * f - c * e, c * d - a * f, a * e - b * d)
        det = a * cofactors[0] + b * cofactors[1] + c * cofactors[2]
        if not det > 0.0:
            return None
        gamma = det ** (-1.0 / 3.0)
        p, q = 0.5 * gamma, 0.5 / (gamma * det)
        current = (a, b, c, d, e, f, g, h, i)
        a, b, c, d, e, f, g, h, i = (p * x + q * y for x, y in zip(current, cofactors))
        if max(abs(x - y * gamma) for x, y in zip((a, b, c, d, e, f, g, h, i), current)) < 1e-15:
            return a, b, c, d, e, f, g, h, i
    return None


class RigidPartWork:
    """:func:`rigid_part` once a frame, within about 1e-14 of it: the last result again when
    the 3×3 block repeats (a root that never turns), :func:`polar_rotation` otherwise,
    the SVD only where that gives up: an SVD of one 3×3 inside a frame, its code out of
    cache, costs several times what it costs alone (docs/NOTEBOOK.md, "Rigid parts")."""

    def __init__(self):
        self._block = None
        self._rotation = np.eye(3)

    def update(self, matrix, out):
        """``out`` (4×4) = ``rigid_part(matrix)``."""
        block = matrix[:3, :3].tobytes()
        if block != self._block:
            rotation = polar_rotation(matrix[:3, :3].ravel().tolist())
            if rotation is None:
                self._rotation[...] = rigid_part(matrix)[:3, :3]
            else:
                self._rotation.flat[:] = rotation
            self._block = block
        out[:3, :3] = self._rotation
        out[:3, 3] = matrix[:3, 3]
        out[3] = (0.0, 0.0, 0.0, 1.0)
        return out
