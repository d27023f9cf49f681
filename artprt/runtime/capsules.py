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

Pure numpy, one pose at a time, allocating as it goes: the baselines ``artprt evaluate``
scores. The prior the runtimes shade with (``prior.py``) poses these capsules and keeps
its buffers per crowd. The exporter fits the capsules (``exporter/capsules.py``).
"""

from dataclasses import dataclass
from functools import lru_cache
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


_NEIGHBOUR_SPACING = 1.5  # radii along the axis between a capsule's nearest sphere and each neighbour


def occluded_sh(positions, normals, ends, radii, ignored, order):
    """SH ``(V, order²)`` of the cosine-weighted light the capsules a vertex sees take
    from its unshadowed lobe, in closed form (no directions traced).

    - **A capsule as up to three spheres** of its radius: at the segment's point nearest
      the vertex, and 1.5 radii either way along it (clamped to the segment). A
      neighbour counts for the share of its disc outside the nearest one's, as the
      vertex sees the two at their spacing across its line of sight (an end-on capsule
      is one sphere), and not at all where the segment runs on less than half the
      spacing that way (the nearest sphere is then its end; beyond lies the next bone).
    - **Each sphere's share** F of the cosine-weighted hemisphere is exact
      (:func:`sphere_form_factor`); its shape is the exact SH of the clamped cosine over
      its cap (above the horizon n·ω times the cap: :func:`_cosine_cap_sh`), a cap
      across the horizon first replaced by the cap spanning its part above it.
    - **Overlaps**: a capsule's share is the sum of its spheres' (at most 1); the
      capsules' union is taken halfway between the product rule, 1 − Π(1 − F)
      (independent occluders, capsule AO's), and the largest share (nested ones), as
      neighbouring bones hide the same sky more often than independent occluders do.
      Every capsule's SH is scaled so their shares sum to that union: the l = 0 row is
      the union times the lobe's, and for one sphere capsule AO's occlusion times it.

    Against exact tracing (``benchmarks/capsule_sh.py``, which also lists what was
    tried and did worse) its error is about 0.63 of the first closed form's (the nearest
    sphere, a uniform cap about the direction to it, the product rule), for 2.3–3× its
    numpy cost. Per vertex: one pass over the capsules, three form factors and
    (order + 1)² harmonics each, then one fixed (order², (order + 1)²) product per
    component of the normal.
    """
    positions, normals = np.asarray(positions, np.float64), np.asarray(normals, np.float64)
    hidden = np.zeros((len(positions), order * order))
    to_segment = nearest_on_segments(positions, ends)
    reach = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / 2 + radii  # of each capsule's bounding sphere
    rises = normals @ ends.mean(axis=1).T - np.einsum("vk,vk->v", normals, positions)[:, None] > -reach
    pairs = (np.einsum("vck,vck->vc", to_segment, to_segment) > radii ** 2) & ~ignored & rises
    pair_rows, pair_columns = np.nonzero(pairs)  # each vertex with each capsule it sees, outside it, not all below
    centres, weights = _sub_spheres(positions[pair_rows] - ends[pair_columns, 0],
                                    ends[pair_columns, 1] - ends[pair_columns, 0], radii[pair_columns])
    distance = np.linalg.norm(centres, axis=-1)  # (M, 3)
    ratio = distance / radii[pair_columns, None]
    pair, sphere = np.nonzero((weights > 0.0) & (ratio > 1.0))
    direction = centres[pair, sphere] / distance[pair, sphere, None]
    cosine = np.einsum("mk,mk->m", normals[pair_rows[pair]], direction)
    factor = sphere_form_factor(cosine, ratio[pair, sphere]) * weights[pair, sphere]
    lit = factor > 0.0  # spheres below the horizon take nothing
    pair, sphere, direction, cosine, factor = pair[lit], sphere[lit], direction[lit], cosine[lit], factor[lit]
    if not len(pair):
        return hidden
    spheres_sum = np.bincount(pair, weights=factor, minlength=len(pair_rows))
    covered = np.minimum(spheres_sum, 1.0 - 1e-9)  # each capsule's share
    total = np.bincount(pair_rows, weights=covered, minlength=len(positions))
    largest, firsts = np.zeros(len(positions)), np.flatnonzero(np.r_[True, pair_rows[1:] != pair_rows[:-1]])
    largest[pair_rows[firsts]] = np.maximum.reduceat(covered, firsts)
    union = 0.5 * (-np.expm1(np.bincount(pair_rows, weights=np.log1p(-covered), minlength=len(positions))) + largest)
    scale = np.divide(union, total, out=np.zeros_like(total), where=total > 0.0)[pair_rows] * covered \
        / np.maximum(spheres_sum, _TINY)
    rows = pair_rows[pair]
    caps = _cosine_cap_sh(normals[rows], direction, cosine, ratio[pair, sphere], order)
    amount = (pi * factor * scale[pair])[:, None] * caps
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    sums = np.add.reduceat(amount, starts, axis=0)  # (·, (order + 1)²): the caps' SH, one band beyond
    hidden[rows[starts]] = np.einsum("vi,ikl,vl->vk", normals[rows[starts]], _times_direction(order), sums)
    return hidden


def _sub_spheres(offset, axis, radii):
    """Centres ``(M, 3, 3)`` of a capsule's three spheres relative to a vertex (the
    nearest point first), from ``offset (M, 3)`` = the vertex − its segment's start,
    the segment's ``axis (M, 3)`` (end − start) and ``radii (M,)``; and their weights
    ``(M, 3)``: 1 for the nearest; for a neighbour the share of its disc outside the
    nearest one's, both of the radius, at their spacing across the line of sight, or 0
    where the segment runs on less than half the spacing that way (the nearest sphere is
    then its end, and what lies beyond is the next bone's)."""
    length = np.sqrt(np.maximum(np.einsum("mk,mk->m", axis, axis), _TINY))
    unit = axis / length[:, None]
    nearest = np.clip(np.einsum("mk,mk->m", offset, unit), 0.0, length)
    steps = nearest[:, None] + np.array([0.0, -1.0, 1.0]) * _NEIGHBOUR_SPACING * radii[:, None]
    steps = np.clip(steps, 0.0, length[:, None])
    centres = steps[..., None] * unit[:, None, :] - offset[:, None, :]
    sight = centres[:, 0] / np.maximum(np.linalg.norm(centres[:, 0], axis=-1, keepdims=True), _TINY)
    across = np.sqrt(np.maximum(1.0 - np.einsum("mk,mk->m", sight, unit) ** 2, 0.0))
    gap = np.abs(steps - nearest[:, None])
    half_gap = np.minimum(gap * across[:, None] / (2.0 * radii[:, None]), 1.0)
    lens = (2.0 * np.arccos(half_gap) - 2.0 * half_gap * np.sqrt(1.0 - half_gap ** 2)) / pi  # of a disc's area
    weights = np.where(gap > 0.5 * _NEIGHBOUR_SPACING * radii[:, None], 1.0 - lens, 0.0)
    weights[:, 0] = 1.0
    return centres, weights


def _cosine_cap_sh(normals, directions, cosine, distance_ratio, order):
    """``(M, (order + 1)²)``: the SH of a sphere's cap, to bands ``order``, scaled so that
    :func:`_times_direction` with the normal turns it into the SH (to ``order`` − 1) of
    max(0, n·ω) over the cap per unit of its cosine-weighted integral. Exact for a cap
    above the horizon (there the clamped cosine is n·ω, a band-1 function); a cap across
    it is first replaced by the cap spanning its part above (same azimuth)."""
    sin_half = np.minimum(1.0 / distance_ratio, 1.0)
    cos_half, lifted = np.sqrt(1.0 - sin_half ** 2), cosine.copy()  # lifted: n·axis of the cap used
    across = np.flatnonzero(cosine < sin_half)
    if len(across):
        half, elevation = np.arcsin(sin_half[across]), np.arcsin(np.clip(cosine[across], -1.0, 1.0))
        low, high = np.maximum(elevation - half, 0.0), elevation + half
        tangent = directions[across] - cosine[across, None] * normals[across]
        tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), _TINY)
        middle = (low + high) / 2
        lifted[across] = np.sin(middle)
        directions = directions.copy()
        directions[across] = np.cos(middle)[:, None] * tangent + lifted[across, None] * normals[across]
        cos_half[across] = np.cos((high - low) / 2)
    per_cosine = 1.0 / np.maximum(lifted * (1.0 + cos_half) / 2.0, _TINY)  # over the cap's mean of n·ω
    bands = np.repeat(cap_bands(cos_half, order + 1) * per_cosine[:, None], 2 * np.arange(order + 1) + 1, axis=1)
    return bands * sh_basis(directions, order + 1)


@lru_cache(maxsize=None)
def _times_direction(order):
    """``(3, order², (order + 1)²)``: ∫ ω_i Y_k Y_K dω, so that the SH (to ``order`` − 1) of
    (n·ω)·f is Σ_i n_i [i] @ f's SH (to ``order``). Gauss–Legendre in z by even steps in
    φ: exact for these polynomials."""
    nodes, node_weights = np.polynomial.legendre.leggauss(order + 3)
    steps = 4 * order + 4
    phi = 2 * pi * np.arange(steps) / steps
    z, phi = np.repeat(nodes, steps), np.tile(phi, len(nodes))
    rim = np.sqrt(1.0 - z * z)
    points = np.stack([rim * np.cos(phi), rim * np.sin(phi), z], axis=-1)
    weights = np.repeat(node_weights, steps) * 2 * pi / steps
    return np.einsum("q,qi,qk,ql->ikl", weights, points, sh_basis(points, order), sh_basis(points, order + 1))
