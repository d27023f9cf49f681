"""Capsule occluders that move with the skeleton, and what they hide from each vertex.

A capsule is a segment and a radius carried rigidly by one joint of the skin: posed,
its ends are that joint's matrix times its bind-space ends. Two ways to darken a vertex
with capsules, the two that engines and the literature use for skinned characters:

- **Cosine-weighted occlusion**, as engines ship capsule AO (Unreal's capsule indirect
  shadows): each capsule stands in as the sphere of its radius at the segment's point
  nearest the vertex, whose form factor (the share of the cosine-weighted hemisphere it
  covers, the horizon case included) is exact for that sphere; the capsules'
  visibilities, 1 − F each, are multiplied. One number per vertex.
- **Visibility traced exactly**: each direction of a fixed spherical set is tested
  against every capsule analytically and the hidden ones, times the clamped cosine, are
  projected to SH and taken off the unshadowed lobe (or off any other transfer). What
  SH exponentiation over sphere sets (Ren et al. 2006) approximates, so the ceiling of
  any capsule method.

A vertex sees neither the capsules of the joints it is skinned to (a bone's capsule
runs through the flesh that bone carries) nor a capsule it lies inside: what shadows a
vertex from within its own bones is beyond any capsule (``ignored``).

Pure numpy, one pose at a time, allocating as it goes: the reference ``artprt evaluate``
scores and a future model could build on (a frame path would keep its buffers, as
``Instances`` does). The exporter fits the capsules (``exporter/capsules.py``).
"""

from dataclasses import dataclass
from math import pi

import numpy as np

from .frozen import Frozen
from .sh import fibonacci_sphere, sh_basis

_TINY = 1e-12


@dataclass
class Capsules(Frozen):
    """Capsules in bind space and who ignores them.

    ``joints (C,)``: the palette index of the joint that carries each capsule;
    ``ends (C, 2, 3)``: its segment's ends in bind space; ``radii (C,)``;
    ``ignored (V, C)`` bool: the capsules of the joints each vertex is skinned to.
    """

    joints: np.ndarray
    ends: np.ndarray
    radii: np.ndarray
    ignored: np.ndarray

    def __post_init__(self):
        self.joints = np.asarray(self.joints, dtype=np.int64)
        self.ends = np.asarray(self.ends, dtype=np.float64).reshape(-1, 2, 3)
        self.radii = np.asarray(self.radii, dtype=np.float64)
        self.ignored = np.asarray(self.ignored, dtype=bool)

    @property
    def count(self):
        return len(self.joints)

    @property
    def stored_bytes(self):
        """What a runtime would store: two ends and a radius per capsule, float32 (the
        ignore mask follows from the skin's joints)."""
        return self.count * 7 * 4

    def posed(self, joint_matrices):
        """The posed ends ``(C, 2, 3)`` and radii ``(C,)`` under joint matrices ``(P, 4, 4)``
        (global × inverse bind, in the frame the vertices are in); a joint's scale
        scales its capsule's radius by the cube root of its determinant."""
        m = np.asarray(joint_matrices, dtype=np.float64)[self.joints]
        ends = np.einsum("cij,cej->cei", m[:, :3, :3], self.ends) + m[:, None, :3, 3]
        scale = np.cbrt(np.abs(np.linalg.det(m[:, :3, :3])))
        return ends, self.radii * scale


def sphere_form_factor(cosine, distance_ratio):
    """The share of a point's cosine-weighted hemisphere a sphere covers: ``cosine`` of
    the angle between the normal and the direction to the centre, ``distance_ratio`` =
    distance / radius (> 1). Exact, horizon case included (after Quilez; Lagarde and de
    Rousiers 2014)."""
    nl = np.asarray(cosine, dtype=np.float64)
    h2 = np.asarray(distance_ratio, dtype=np.float64) ** 2
    factor = np.maximum(nl, 0.0) / h2
    k2 = 1.0 - h2 * nl * nl
    straddles = k2 > 0.0  # |cos| < sin of the angular radius: the sphere crosses the horizon
    if np.any(straddles):
        nl_s, h2_s, k2_s = np.broadcast_to(nl, h2.shape)[straddles], h2[straddles], k2[straddles]
        root = np.sqrt(np.maximum(h2_s - 1.0, _TINY))
        across = nl_s * np.arccos(np.clip(-nl_s * root / np.sqrt(np.maximum(1.0 - nl_s * nl_s, _TINY)), -1, 1))
        factor[straddles] = ((across - np.sqrt(k2_s) * root) / h2_s + np.arctan(np.sqrt(k2_s) / root)) / pi
    return factor


def nearest_on_segments(points, ends):
    """The vector ``(V, C, 3)`` from each point to the nearest point of each segment."""
    start, axis = ends[:, 0], ends[:, 1] - ends[:, 0]
    length2 = np.maximum(np.einsum("ck,ck->c", axis, axis), _TINY)
    offset = points[:, None, :] - start[None]
    s = np.clip(np.einsum("vck,ck->vc", offset, axis) / length2, 0.0, 1.0)
    return start[None] + s[..., None] * axis[None] - points[:, None, :]


def cosine_visibility(positions, normals, ends, radii, ignored):
    """Capsule AO as engines ship it: ``(V,)`` in [0, 1], the product over the capsules a
    vertex sees of 1 − the form factor of the sphere at the segment's nearest point."""
    positions, normals = np.asarray(positions, np.float64), np.asarray(normals, np.float64)
    to_segment = nearest_on_segments(positions, ends)
    distance = np.linalg.norm(to_segment, axis=-1)
    cosine = np.einsum("vk,vck->vc", normals, to_segment) / np.maximum(distance, _TINY)
    outside = distance > radii
    factor = np.zeros_like(distance)
    seen = outside & ~ignored
    factor[seen] = sphere_form_factor(cosine[seen], distance[seen] / np.broadcast_to(radii, distance.shape)[seen])
    return np.prod(1.0 - factor, axis=1)


def sphere_directions(count):
    """``count`` unit directions spread evenly over the sphere, each standing for
    4π / count of solid angle (``sh.fibonacci_sphere``)."""
    return fibonacci_sphere(count)


def hidden_directions(positions, normals, ends, radii, ignored, directions):
    """``(V, D)`` bool: each direction above a vertex's horizon whose ray from the vertex
    meets a capsule that vertex sees. Only the directions inside the cone of a capsule's
    bounding sphere are tested, exactly (the nearest points of ray and segment closer
    than the radius: Ericson's clamped closest points, the ray's parameter kept ≥ 0)."""
    positions, normals = np.asarray(positions, np.float64), np.asarray(normals, np.float64)
    above = normals @ directions.T > 0.0
    hidden = np.zeros_like(above)
    to_segment = nearest_on_segments(positions, ends)
    inside = np.einsum("vck,vck->vc", to_segment, to_segment) <= radii ** 2
    for c, (start, end) in enumerate(ends):
        axis, radius = end - start, radii[c]
        to_centre = (start + end) / 2 - positions
        distance = np.linalg.norm(to_centre, axis=1)
        reach = np.linalg.norm(axis) / 2 + radius
        rows = np.flatnonzero(~ignored[:, c] & ~inside[:, c] & (np.einsum("vk,vk->v", normals, to_centre) > -reach))
        if not len(rows):
            continue
        far = distance[rows] > reach  # outside the bounding sphere, only its cone can hide a direction
        cone = np.where(far, np.sqrt(1.0 - (reach / np.where(far, distance[rows], reach)) ** 2), -1.0)
        within = ((to_centre[rows] / distance[rows, None]) @ directions.T >= cone[:, None]) & above[rows]
        row, column = np.nonzero(within)
        vertex = rows[row]
        hits = _ray_hits(start - positions[vertex], axis, radius, directions[column])
        hidden[vertex[hits], column[hits]] = True
    return hidden


def _ray_hits(relative, axis, radius, directions):
    """``(n,)`` bool: whether each ray (``relative`` = segment start − its origin, along
    its row of ``directions``) passes within ``radius`` of the segment ``start + s·axis``,
    s ∈ [0, 1]."""
    f = np.einsum("nk,nk->n", relative, directions)  # d·r
    c = relative @ axis  # u·r
    b = directions @ axis  # u·d
    uu = float(axis @ axis)
    rr = np.einsum("nk,nk->n", relative, relative)
    if uu > _TINY:
        denom = uu - b * b
        s = np.divide(b * f - c, denom, out=np.zeros_like(f), where=denom > _TINY * uu)
        np.clip(s, 0.0, 1.0, out=s)
        t = b * s + f
        s = np.where(t < 0.0, np.clip(-c / uu, 0.0, 1.0), s)
        np.maximum(t, 0.0, out=t)
    else:  # a sphere
        s, t = np.zeros_like(f), np.maximum(f, 0.0)
    distance2 = rr + s * s * uu + t * t + 2.0 * s * c - 2.0 * t * f - 2.0 * s * t * b
    return distance2 <= radius * radius


def hidden_transfer(hidden, radiance, basis):
    """SH ``(V, n²)`` of what the hidden directions take away: ``radiance (V, D)`` (the
    transfer's value in each direction: the clamped cosine for the unshadowed lobe)
    where hidden, projected with ``basis (D, n²)`` (the directions' SH, 4π / D each)."""
    return (np.where(hidden, radiance, 0.0) @ basis) * (4.0 * pi / len(basis))


def cap_bands(cos_half_angle, order):
    """``(..., order)``: g_l of a uniform cap of half-angle α, its band-l SH over its
    band-0 one, so that ∫_cap Y_lm = Ω g_l Y_lm(axis) (Funk–Hecke):
    g_l = (P_{l−1}(cos α) − P_{l+1}(cos α)) / ((2l + 1)(1 − cos α)), g_0 = 1; a small
    cap → 1 in every band, a wide one smooths the high bands away."""
    c = np.asarray(cos_half_angle, dtype=np.float64)
    legendre = [np.ones_like(c), c]  # P_0, P_1, … P_order
    for l in range(1, order):
        legendre.append(((2 * l + 1) * c * legendre[l] - l * legendre[l - 1]) / (l + 1))
    spread = np.maximum(1.0 - c, _TINY)
    bands = [np.ones_like(c)] + [(legendre[l - 1] - legendre[l + 1]) / ((2 * l + 1) * spread)
                                 for l in range(1, order)]
    return np.stack(bands, axis=-1)


def occluded_sh(positions, normals, ends, radii, ignored, order):
    """SH ``(V, order²)`` of the cosine-weighted light the capsules a vertex sees take
    from its unshadowed lobe, in closed form (no directions traced): each capsule as the
    sphere at its point nearest the vertex, whose cosine-weighted share F is exact
    (:func:`sphere_form_factor`) and whose shape is its cap's zonal harmonic about the
    direction to it (:func:`cap_bands`); overlaps as capsule AO treats them, every
    capsule's share scaled so they sum to 1 − Π(1 − F). The l = 0 row is capsule AO's
    occlusion times the lobe's: the SH counterpart of :func:`cosine_visibility`, and the
    one-pass form of what SH exponentiation (Ren et al. 2006) accumulates in log space."""
    positions, normals = np.asarray(positions, np.float64), np.asarray(normals, np.float64)
    to_segment = nearest_on_segments(positions, ends)
    distance = np.linalg.norm(to_segment, axis=-1)
    ratio = distance / np.maximum(np.broadcast_to(radii, distance.shape), _TINY)
    seen = (ratio > 1.0) & ~ignored
    rows, columns = np.nonzero(seen)
    direction = to_segment[rows, columns] / distance[rows, columns, None]
    factor = sphere_form_factor(np.einsum("mk,mk->m", normals[rows], direction), ratio[rows, columns])
    hidden = np.zeros((len(positions), order * order))
    if not len(rows):
        return hidden
    sums = np.bincount(rows, weights=factor, minlength=len(positions))
    logs = np.bincount(rows, weights=np.log1p(-np.minimum(factor, 1.0 - 1e-9)), minlength=len(positions))
    share = np.divide(-np.expm1(logs), sums, out=np.zeros_like(sums), where=sums > 0.0)
    cos_half = np.sqrt(np.maximum(1.0 - 1.0 / ratio[rows, columns] ** 2, 0.0))
    band = cap_bands(cos_half, order)[:, np.repeat(np.arange(order), 2 * np.arange(order) + 1)]
    amount = (pi * factor * share[rows])[:, None] * band * sh_basis(direction, order)
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    hidden[rows[starts]] = np.add.reduceat(amount, starts, axis=0)
    return hidden
