"""Pose features: what the transfer model is a linear function of.

For each skin joint but the root, its local rotation relative to its rest rotation,
R_rest⁻¹·R, written one of three ways:

- ``quaternion``: (x, y, z) of the relative quaternion with w ≥ 0 (3 per joint);
- ``matrix``: R_rest⁻¹·R − I, row by row (9 per joint);
- ``euler``: the seed paper's joint angles, intrinsic X-Y-Z Euler angles in radians
  (3 per joint).

Root translation and rotation are not features: transfer lives in the character frame.

``matrix`` features are a quadratic form in each joint's quaternion q (R(q) − I is
quadratic in q, and R_rest⁻¹·R is linear in R), so they are computed as the ten
products q_a q_b times one fixed ``(10, 9)`` matrix per joint: a handful of numpy calls
per frame instead of quaternion algebra, and no sign fix, since q and −q agree.
"""

from dataclasses import dataclass

import numpy as np

from ..format.metadata import POSE_FEATURE_KINDS as FEATURE_KINDS
from .frozen import Frozen
from .transforms import quat_multiply, quat_to_matrix

_WIDTH = {"quaternion": 3, "matrix": 9, "euler": 3}
_FIRST, _SECOND = np.triu_indices(4)  # the ten distinct products q_a q_b of a quaternion's components


class PoseFeatures(Frozen):
    """The feature map of one skeleton, immutable: ``compute(pose, out, work)`` gives
    ``(count,)`` float64, or ``(I, count)`` for ``I`` stacked poses."""

    def __init__(self, skeleton, kind=FEATURE_KINDS[0]):
        if kind not in FEATURE_KINDS:
            raise ValueError(f"pose feature kind must be one of {', '.join(FEATURE_KINDS)}, got {kind!r}")
        self.kind = kind
        root = skeleton.root_joint
        self.joints = np.array([j for j in skeleton.joints if j != root], dtype=np.int64)
        self.rest_inverse = skeleton.rest.rotation[self.joints] * (-1.0, -1.0, -1.0, 1.0)
        self.count = _WIDTH[kind] * len(self.joints)
        self._forms = self._matrix_forms() if kind == "matrix" else None

    def _matrix_forms(self):
        """M_j ``(J, 10, 9)`` with vec(R(r_j⁻¹·q) − I) = (q_a q_b for a ≤ b)·M_j, by
        polarization of the quadratic map on the basis quaternions."""
        def relative(q):
            return (quat_to_matrix(quat_multiply(self.rest_inverse, np.broadcast_to(q, self.rest_inverse.shape)))
                    - np.eye(3)).reshape(-1, 9)

        basis = np.eye(4)
        forms = np.empty((len(self.joints), len(_FIRST), 9))
        for k, (a, b) in enumerate(zip(_FIRST, _SECOND)):  # q_a q_b and q_b q_a share a row
            forms[:, k] = (relative(basis[a] + basis[b]) - relative(basis[a] - basis[b])) / (4.0 if a == b else 2.0)
        return forms

    def relative_rotations(self, pose):
        """Quaternions R_rest⁻¹·R ``(…, J, 4)`` with w ≥ 0."""
        q = quat_multiply(self.rest_inverse, pose.rotation[..., self.joints, :])
        q *= np.where(q[..., 3:] < 0.0, -1.0, 1.0)
        return q

    def new_work(self, count=1):
        """Scratch for :meth:`compute` on ``count`` stacked poses (1 for one pose)."""
        if self.kind != "matrix":
            return None
        joints = len(self.joints)
        return FeatureWork(np.empty((count, joints, 4)), np.empty((count, joints, len(_FIRST))))

    def compute(self, pose, out=None, work=None):
        """The features ``(…, count)`` of a pose or stacked poses; with ``work`` from
        :meth:`new_work`, the matrix kind allocates nothing."""
        stack = pose.rotation.shape[:-2]
        out = np.empty(stack + (self.count,)) if out is None else out
        if self.kind == "matrix":
            poses, joints = int(np.prod(stack, dtype=int)), len(self.joints)
            work = self.new_work(poses) if work is None else work
            np.take(pose.rotation.reshape(poses, -1, 4), self.joints, axis=1, out=work.quaternions, mode="clip")
            q, products, start = work.quaternions, work.products, 0
            for a in range(4):  # the ten products q_a q_b, a ≤ b, as _FIRST and _SECOND order them
                np.multiply(q[..., a:a + 1], q[..., a:], out=products[..., start:start + 4 - a])
                start += 4 - a
            # one (I, 10)·(10, 9) product per joint, written straight into the features
            np.matmul(products.transpose(1, 0, 2), self._forms, out=out.reshape(poses, joints, 9).transpose(1, 0, 2))
            return out
        q = self.relative_rotations(pose)
        if self.kind == "quaternion":
            out[...] = q[..., :3].reshape(out.shape)
        else:
            out[...] = euler_xyz(quat_to_matrix(q)).reshape(out.shape)
        return out


@dataclass
class FeatureWork:
    """The matrix kind's buffers ``(I, J, ·)``: each joint's quaternion and the ten
    products of its components."""

    quaternions: np.ndarray
    products: np.ndarray


def euler_xyz(matrices):
    """Intrinsic X-Y-Z angles (a, b, c) with R = Rx(a)·Ry(b)·Rz(c), ``(..., 3)``."""
    r = matrices
    b = np.arcsin(np.clip(r[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    c = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    return np.stack([a, b, c], axis=-1)
