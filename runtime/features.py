"""Pose features: what the transfer model is a linear function of.

For each skin joint but the root, its local rotation relative to its rest rotation,
R_rest⁻¹·R, written one of three ways:

- ``quaternion``: (x, y, z) of the relative quaternion with w ≥ 0 (3 per joint);
- ``matrix``: R_rest⁻¹·R − I, row by row (9 per joint);
- ``euler``: the seed paper's joint angles, intrinsic X-Y-Z Euler angles in radians
  (3 per joint).

Root translation and rotation are not features: transfer lives in the character frame.

``matrix`` features are a quadratic form in each joint's quaternion q (R(q) − I is
quadratic in q, and R_rest⁻¹·R is linear in R), so they are computed as the outer
products q qᵀ times one fixed ``(16, 9)`` matrix per joint: a handful of numpy calls
per frame instead of quaternion algebra, and no sign fix, since q and −q agree.
"""

import numpy as np

from ..format.metadata import POSE_FEATURE_KINDS as FEATURE_KINDS
from .transforms import quat_multiply, quat_to_matrix

_WIDTH = {"quaternion": 3, "matrix": 9, "euler": 3}


class PoseFeatures:
    """The feature map of one skeleton: ``compute(pose, out)`` gives ``(count,)`` float64."""

    def __init__(self, skeleton, kind=FEATURE_KINDS[0]):
        if kind not in FEATURE_KINDS:
            raise ValueError(f"pose feature kind must be one of {', '.join(FEATURE_KINDS)}, got {kind!r}")
        self.kind = kind
        root = skeleton.root_joint
        self.joints = np.array([j for j in skeleton.joints if j != root], dtype=np.int64)
        self.rest_inverse = skeleton.rest.rotation[self.joints] * (-1.0, -1.0, -1.0, 1.0)
        self.count = _WIDTH[kind] * len(self.joints)
        if kind == "matrix":
            count = len(self.joints)
            self._forms = self._matrix_forms()
            self._quats = np.empty((count, 4))
            self._outer = np.empty((count, 4, 4))
            self._result = np.empty((count, 1, 9))

    def _matrix_forms(self):
        """M_j ``(J, 16, 9)`` with vec(R(r_j⁻¹·q) − I) = vec(q qᵀ)·M_j, by polarization
        of the quadratic map on the basis quaternions."""
        def relative(q):
            return (quat_to_matrix(quat_multiply(self.rest_inverse, np.broadcast_to(q, self.rest_inverse.shape)))
                    - np.eye(3)).reshape(-1, 9)

        basis = np.eye(4)
        forms = np.empty((len(self.joints), 4, 4, 9))
        for a in range(4):
            for b in range(4):
                forms[:, a, b] = (relative(basis[a] + basis[b]) - relative(basis[a] - basis[b])) / 4.0
        return forms.reshape(-1, 16, 9)

    def relative_rotations(self, pose):
        """Quaternions R_rest⁻¹·R ``(J, 4)`` with w ≥ 0."""
        q = quat_multiply(self.rest_inverse, pose.rotation[self.joints])
        q *= np.where(q[:, 3:] < 0.0, -1.0, 1.0)
        return q

    def compute(self, pose, out=None):
        out = np.empty(self.count) if out is None else out
        if self.kind == "matrix":
            np.take(pose.rotation, self.joints, axis=0, out=self._quats)
            np.multiply(self._quats[:, :, None], self._quats[:, None, :], out=self._outer)
            np.matmul(self._outer.reshape(-1, 1, 16), self._forms, out=self._result)
            out[:] = self._result.reshape(-1)
            return out
        q = self.relative_rotations(pose)
        if self.kind == "quaternion":
            out[:] = q[:, :3].ravel()
        else:
            out[:] = euler_xyz(quat_to_matrix(q)).ravel()
        return out


def euler_xyz(matrices):
    """Intrinsic X-Y-Z angles (a, b, c) with R = Rx(a)·Ry(b)·Rz(c), ``(..., 3)``."""
    r = matrices
    b = np.arcsin(np.clip(r[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    c = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    return np.stack([a, b, c], axis=-1)
