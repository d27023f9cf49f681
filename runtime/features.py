"""Pose features: what the transfer model is a linear function of.

For each skin joint but the root, its local rotation relative to its rest rotation,
R_rest⁻¹·R, written one of three ways:

- ``quaternion``: (x, y, z) of the relative quaternion with w ≥ 0 (3 per joint);
- ``matrix``: R_rest⁻¹·R − I, row by row (9 per joint);
- ``euler``: the seed paper's joint angles, intrinsic X-Y-Z Euler angles in radians
  (3 per joint).

Root translation and rotation are not features: transfer lives in the character frame.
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

    def relative_rotations(self, pose):
        """Quaternions R_rest⁻¹·R ``(J, 4)`` with w ≥ 0."""
        q = quat_multiply(self.rest_inverse, pose.rotation[self.joints])
        q *= np.where(q[:, 3:] < 0.0, -1.0, 1.0)
        return q

    def compute(self, pose, out=None):
        out = np.empty(self.count) if out is None else out
        q = self.relative_rotations(pose)
        if self.kind == "quaternion":
            out[:] = q[:, :3].ravel()
        elif self.kind == "matrix":
            out[:] = (quat_to_matrix(q) - np.eye(3)).ravel()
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
