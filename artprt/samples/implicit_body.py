"""A smooth, closed body surface from blended capsules, and skin weights that follow it.

Each body part is a round cone (a capsule whose radius changes along it), optionally
flattened front to back; the body is their smooth union, an implicit surface that
scikit-image's marching cubes turns into one watertight mesh. A few rounds of relaxing
the vertices and pulling them back onto the surface even out marching cubes' slivers.
A vertex's skin weights come from how close it lies to each part's own surface, so
weights blend wherever two parts meet and never reach across a gap to a part that only
happens to be near in the bind pose.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Part:
    """A round cone from ``start`` (radius ``start_radius``) to ``end`` (``end_radius``),
    its z (front–back) extent scaled by ``depth``, moved by joint ``joint``."""

    joint: int
    start: tuple
    end: tuple
    start_radius: float
    end_radius: float
    depth: float = 1.0


def part_distances(parts, points):
    """Approximate signed distance ``(P, M)`` of each point to each part's surface."""
    points = np.asarray(points, dtype=np.float64)
    out = np.empty((len(points), len(parts)))
    for m, part in enumerate(parts):
        scale = np.array([1.0, 1.0, 1.0 / part.depth])
        a, b = np.asarray(part.start) * scale, np.asarray(part.end) * scale
        p = points * scale
        axis = b - a
        t = np.clip((p - a) @ axis / (axis @ axis), 0.0, 1.0)
        radius = part.start_radius + t * (part.end_radius - part.start_radius)
        out[:, m] = np.linalg.norm(p - (a + t[:, None] * axis), axis=1) - radius
    return out


def smooth_union(distances, blend):
    """The smooth minimum over the parts (axis 1), folded pairwise: a fillet of about
    ``blend`` metres wherever two parts meet, so the body reads as one surface."""
    result = distances[:, 0]
    for m in range(1, distances.shape[1]):
        d = distances[:, m]
        h = np.clip(0.5 + 0.5 * (d - result) / blend, 0.0, 1.0)
        result = d + (result - d) * h - blend * h * (1.0 - h)
    return result


def body_field(parts, points, blend):
    """The body's implicit function at ``points``: negative inside, zero on the skin."""
    return smooth_union(part_distances(parts, points), blend)


def body_mesh(parts, spacing, blend, relax_rounds=6):
    """Positions ``(V, 3)`` and outward triangles ``(T, 3)`` of the body's zero surface,
    polygonised on a grid of ``spacing`` metres."""
    from skimage.measure import marching_cubes

    low, high = _bounds(parts, margin=2 * spacing + blend)
    axes = [np.arange(lo, hi + spacing, spacing) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    field = body_field(parts, grid.reshape(-1, 3), blend).reshape(grid.shape[:3])
    positions, triangles, _, _ = marching_cubes(field, level=0.0, spacing=(spacing,) * 3,
                                                allow_degenerate=False)
    positions = positions.astype(np.float64) + low
    triangles = triangles.astype(np.int64)
    if _signed_volume(positions, triangles) < 0:
        triangles = triangles[:, ::-1]
    neighbours = _vertex_neighbours(triangles, len(positions))
    for _ in range(relax_rounds):
        positions = _project_to_surface(parts, _relaxed(positions, neighbours), blend)
    return positions, np.ascontiguousarray(triangles)


def surface_normals(parts, positions, blend, step=1e-4):
    """Unit outward normals at ``positions``: the field's gradient, by central differences.
    A component at rounding noise (a vertex on the mirror plane) is made zero, so that
    the file's bytes do not depend on the order a machine's numpy sums in."""
    gradient = _gradient(parts, positions, blend, step)
    gradient[np.abs(gradient) < 1e-9 * np.abs(gradient).max(axis=1, keepdims=True)] = 0.0
    return gradient / np.linalg.norm(gradient, axis=1, keepdims=True)


def skin_weights(parts, positions, neighbours_of, falloff, influences=4):
    """Joint indices and weights ``(V, influences)`` of each vertex.

    A vertex belongs to the part whose surface it lies nearest; that part's joint and
    its neighbours in the skeleton (``neighbours_of[joint]``) share it, each by
    exp(−distance to its own nearest part / ``falloff``). Weights sum to 1.
    """
    distances = part_distances(parts, positions)
    part_joints = np.array([part.joint for part in parts])
    joints = np.unique(part_joints)
    per_joint = np.stack([distances[:, part_joints == j].min(axis=1) for j in joints], axis=1)
    owner = joints[np.argmin(per_joint, axis=1)]
    allowed = np.zeros((len(positions), len(joints)), dtype=bool)
    for column, joint in enumerate(joints):
        allowed[:, column] = np.isin(owner, [joint, *neighbours_of[joint]])
    nearest = per_joint.min(axis=1, keepdims=True)
    raw = np.where(allowed, np.exp(-(per_joint - nearest) / falloff), 0.0)
    order = np.argsort(-raw, axis=1, kind="stable")[:, :influences]
    weights = np.take_along_axis(raw, order, axis=1)
    weights[weights < 1e-3 * weights[:, :1]] = 0.0
    weights /= weights.sum(axis=1, keepdims=True)
    return joints[order], weights


def _bounds(parts, margin):
    ends = np.array([p.start for p in parts] + [p.end for p in parts])
    radii = np.array([p.start_radius for p in parts] + [p.end_radius for p in parts])
    return ends.min(axis=0) - radii.max() - margin, ends.max(axis=0) + radii.max() + margin


def _signed_volume(positions, triangles):
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c))) / 6.0


def _vertex_neighbours(triangles, count):
    """Each vertex's edge neighbours, as (vertex, neighbour) pairs sorted by vertex."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    edges = np.unique(np.concatenate([edges, edges[:, ::-1]]), axis=0)
    return edges, np.bincount(edges[:, 0], minlength=count)


def _relaxed(positions, neighbours):
    """Each vertex moved halfway to the mean of its neighbours (evens out triangles)."""
    edges, counts = neighbours
    mean = np.zeros_like(positions)
    np.add.at(mean, edges[:, 0], positions[edges[:, 1]])
    mean /= np.maximum(counts, 1)[:, None]
    return 0.5 * (positions + mean)


def _project_to_surface(parts, positions, blend, rounds=3):
    """Newton steps along the field's gradient back onto the zero surface."""
    for _ in range(rounds):
        value = body_field(parts, positions, blend)
        gradient = _gradient(parts, positions, blend)
        positions = positions - (value / np.maximum(np.sum(gradient**2, axis=1), 1e-12))[:, None] * gradient
    return positions


def _gradient(parts, positions, blend, step=1e-4):
    columns = []
    for axis in range(3):
        offset = np.zeros(3)
        offset[axis] = step
        columns.append(body_field(parts, positions + offset, blend) - body_field(parts, positions - offset, blend))
    return np.stack(columns, axis=1) / (2 * step)
