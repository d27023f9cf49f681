"""Capsules fitted to a character's skin alone, one per joint that carries enough of it.

- **Vertices**: those whose heaviest skin weight is the joint's (the vertices it
  carries most), in bind space; a joint heaviest on fewer than ``min_vertices`` gets no
  capsule (fingers, eyes, end joints).
- **Axis**: the principal axis of those vertices (their covariance's first
  eigenvector, through their mean), not the bone: glTF bones have no length, and a
  joint's vertices need not lie along the line to its child.
- **Radius**: the median distance of the vertices from the axis, so half the skin lies
  outside the capsule; the segment runs between the vertices' extreme projections on
  the axis, each moved in by the radius, so the capsule's caps end where the skin does
  (a single point where that leaves nothing).
- **What a vertex does not see**: the capsules of every joint it is skinned to (weight
  > 0), and at run time any capsule it lies inside: self-shadowing within one bone (a
  hollow torso, a big head over its own face) is beyond any capsule.
"""

import numpy as np

from ..runtime.capsules import Capsules
from ..runtime.prior import skinned_to

MIN_VERTICES = 16


def fit_capsules(mesh, min_vertices=MIN_VERTICES):
    """The :class:`~artprt.runtime.capsules.Capsules` of a SkinnedMesh."""
    positions = mesh.positions.astype(np.float64)
    rows = np.arange(mesh.vertex_count)
    heaviest = mesh.joints[rows, np.argmax(mesh.weights, axis=1)]
    joints, ends, radii = [], [], []
    for joint in np.unique(heaviest):
        points = positions[heaviest == joint]
        if len(points) >= min_vertices:
            joints.append(joint)
            segment, radius = _capsule_of(points)
            ends.append(segment)
            radii.append(radius)
    joints = np.asarray(joints, dtype=np.int64)
    return Capsules(joints, np.reshape(ends, (-1, 2, 3)), np.asarray(radii), skinned_to(mesh, joints))


def _capsule_of(points):
    """Segment ends ``(2, 3)`` and radius of the capsule around ``points`` (module docstring)."""
    centre = points.mean(axis=0)
    offsets = points - centre
    axis = np.linalg.eigh(offsets.T @ offsets)[1][:, -1]
    along = offsets @ axis
    radius = float(np.median(np.linalg.norm(offsets - along[:, None] * axis, axis=1)))
    low, high = along.min() + radius, along.max() - radius
    if low > high:
        low = high = (along.min() + along.max()) / 2
    return centre + np.outer([low, high], axis), radius
