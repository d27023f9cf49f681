"""The capsule prior: what the posed skeleton alone implies about a vertex's shadowing.

An asset may carry it beside its transfer model (FORMAT.md §3.8, ``prior/``); the
model is then fitted to what the prior misses, and a frame's transfer is

    T(pose) = occlusion(v) · (lobe(n) − H(v, pose)) + model(features)

with ``occlusion`` the vertex's static AO (baked once in the rest pose: what shadows
it from within its own bones), ``lobe(n)`` the clamped-cosine lobe of its skinned
normal and ``H`` the SH of what the capsules of the other bones hide of it, in closed
form (FORMAT.md §3.8). Where the training poses end the model is clamped to their box,
but the prior follows the skeleton: two limbs that meet in a pose no clip held still
shadow each other.

On the GPU path the CPU only poses the capsules (:meth:`CapsulePrior.pose`, every
instance in one call, into a crowd's :class:`PosedCapsules`) and the vertex shader does
the rest (``render.py``), with the same formula and FADE.

The vertex pass runs over chunks of CHUNK vertices against every capsule, in float32
buffers made once per crowd (:class:`PriorWork`), so a frame allocates nothing; the
same pass gives the analysis call (:meth:`CapsulePrior.transfer`), the CPU path
(:meth:`CapsulePrior.add_radiance`) and the reference the GPU shaders are tested
against.
"""

from math import pi

import numpy as np

from .capsules import Capsules
from .frozen import Frozen, freeze
from .sh import _normalization, clamped_cosine_bands

CHUNK = 256  # vertices per pass: its (CHUNK, Q) float32 arrays stay in the cache
FADE = 0.5  # a capsule's share fades in over this many radii off its surface: no pop where skin enters it
_TINY = np.float32(1e-12)


class CapsulePrior(Frozen):
    """Capsules carried by the skin's joints and each vertex's static occlusion.

    ``capsules``: a :class:`~artprt.runtime.capsules.Capsules` whose ``ignored`` mask
    follows from the skin (a vertex does not see the capsules of joints it is skinned
    to); ``occlusion`` ``(V,)`` float32 in [0, 1].
    """

    def __init__(self, joints, ends, radii, occlusion, mesh):
        self.capsules = Capsules(joints, ends, radii, skinned_to(mesh, joints))
        self.occlusion = np.asarray(occlusion, dtype=np.float32)
        ends = self.capsules.ends
        self.homogeneous_ends = np.concatenate([ends, np.ones(ends.shape[:2] + (1,))], axis=2)  # (Q, 2, 4), w = 1
        freeze(self)

    @classmethod
    def from_arrays(cls, arrays, mesh):
        """The prior of an asset's ``prior/`` arrays (``codec.prior_arrays``), or None."""
        if arrays is None:
            return None
        return cls(arrays["capsule_joints"], arrays["capsule_ends"], arrays["capsule_radii"], arrays["occlusion"],
                   mesh)

    @property
    def capsule_count(self):
        return self.capsules.count

    @property
    def vertex_count(self):
        return len(self.occlusion)

    def new_posed(self, count):
        """The buffers :meth:`pose` fills for ``count`` instances (allocate once)."""
        return PosedCapsules(count, self.capsules.joints)

    def pose(self, palette, out):
        """Every instance's capsules under its joint matrices ``palette`` ``(I, P, 4, 4)``
        into ``out.packed`` (a :class:`PosedCapsules`), as ``Capsules.posed`` poses one:
        ends M·a and M·b, radius r·|det M₃ₓ₃|^(1/3), in the palette's frame (the scene).
        One matrix product per capsule for the whole crowd (numpy's per-matrix cost on
        I·Q 4×4 products would be most of the frame's)."""
        columns, ends, scale = out.columns, out.ends, out.scale
        gathered = columns.transpose(2, 0, 3, 1)  # (I, Q, 4, 4): each capsule's joint matrix, as a view
        np.take(palette, self.capsules.joints, axis=1, out=gathered, mode="clip")  # "raise" would buffer out
        q = self.capsule_count
        np.matmul(self.homogeneous_ends, columns.reshape(q, 4, -1), out=ends.reshape(q, 2, -1))  # M·a, M·b
        packed = out.packed.reshape(len(palette), q, 2, 4)
        np.copyto(packed, ends.transpose(2, 0, 1, 3), casting="same_kind")
        _determinants(gathered, scale, out.work)
        np.abs(scale, out=scale)
        np.cbrt(scale, out=scale)
        np.multiply(scale, self.capsules.radii, out=packed[..., 0, 3], casting="same_kind")
        np.copyto(packed[..., 1, 3], out.joints)  # w's place: the palette entry
        return out.packed

    def new_work(self, order):
        return PriorWork(self, order)

    def transfer(self, positions, normals, joint_matrices, order, work=None):
        """The prior's transfer ``(V, order²)`` float32 for skinned ``positions`` and unit
        ``normals`` ``(V, 3)`` under ``joint_matrices`` ``(P, 4, 4)``, all in one frame
        (an analysis call: it allocates its result)."""
        work = PriorWork(self, order) if work is None else work
        self._pass(positions, normals, joint_matrices, work)
        return work.transfer.copy()

    def add_radiance(self, positions, normals, palette, lights, out, work=None):
        """Add each instance's prior under its light to ``out`` ``(V, I, 3)``: transfer ·
        light, before the albedo (``Character.shade``); ``positions``, ``normals``
        ``(I, V, 3)``, ``palette`` ``(I, P, 4, 4)`` and ``lights`` ``(I, n², 3)`` in one
        frame; ``work`` a :class:`PriorWork` of the lights' order (the crowd's, on the CPU
        path; made here when not given)."""
        work = PriorWork(self, int(round(np.sqrt(lights.shape[1])))) if work is None else work
        for instance in range(len(palette)):
            self._pass(positions[instance], normals[instance], palette[instance], work)
            np.copyto(work.light, lights[instance])
            np.matmul(work.transfer, work.light, out=work.radiance)
            out[:, instance] += work.radiance
        return out

    def _pass(self, positions, normals, joint_matrices, work):
        """``work.transfer`` = occlusion · (lobe(n) − H) of every vertex."""
        work.posed.update(self.capsules, joint_matrices)
        for lo in range(0, self.vertex_count, CHUNK):
            hi = min(lo + CHUNK, self.vertex_count)
            chunk = work.chunk(hi - lo)
            np.copyto(chunk.points, positions[lo:hi])
            np.copyto(chunk.normals, normals[lo:hi])
            np.copyto(chunk.ignored, self.capsules.ignored[lo:hi])
            rows = work.transfer[lo:hi]
            chunk.lobe(rows)
            chunk.subtract_hidden(work.posed, rows)
            rows *= self.occlusion[lo:hi, None]


class PosedCapsules:
    """A crowd's posed capsules, laid out for a vertex shader: ``packed`` ``(I, Q, 8)``
    float32, per capsule end a and radius, then end b and its palette entry (what the
    shader compares a vertex's skin joints with); the rest is :meth:`CapsulePrior.pose`'s
    scratch."""

    def __init__(self, count, joints):
        q = len(joints)
        self.packed = np.zeros((count, q, 8), np.float32)
        self.columns = np.zeros((q, 4, count, 4))  # each capsule's joint matrix, capsule-major: one product each
        self.ends = np.zeros((q, 2, count, 4))
        self.scale = np.zeros((count, q))
        self.work = np.zeros((2, count, q))
        self.joints = np.asarray(joints, dtype=np.float32)


def _determinants(m, out, work):
    """``out`` = det of the 3×3 blocks of ``m`` ``(..., 4, 4)``, as r₀ · (r₁ × r₂) term by
    term into caller-owned buffers (``np.linalg.det`` copies, and costs twice as much)."""
    a, b = work
    for n, (i, j, k) in enumerate(((0, 1, 2), (1, 2, 0), (2, 0, 1))):
        np.multiply(m[..., 1, j], m[..., 2, k], out=a)
        np.multiply(m[..., 1, k], m[..., 2, j], out=b)
        np.subtract(a, b, out=a)
        np.multiply(a, m[..., 0, i], out=out if n == 0 else a)
        if n:
            np.add(out, a, out=out)
    return out


class PriorWork:
    """What the vertex pass of one prior writes, made once: the posed capsules, the
    transfer ``(V, n²)`` float32, one chunk's scratch (and a shorter one for the last
    chunk) and an instance's light and radiance."""

    def __init__(self, prior, order):
        q, v = prior.capsule_count, prior.vertex_count
        self.order = order
        self.posed = _PosedForPass(q)
        self.transfer = np.empty((v, order * order), np.float32)
        self.light = np.empty((order * order, 3), np.float32)
        self.radiance = np.empty((v, 3), np.float32)
        sizes = {min(CHUNK, v), v % CHUNK or min(CHUNK, v)}
        self._chunks = {n: _Chunk(n, q, order) for n in sizes}

    def chunk(self, size):
        return self._chunks[size]


class _PosedForPass:
    """One pose's capsules: start ``a`` and axis ``b − a`` ``(3, Q)`` float32 (a row per
    coordinate), radii ``(Q,)`` and 1 / |axis|²."""

    def __init__(self, count):
        self.start, self.axis = np.zeros((2, 3, count), np.float32)
        self.radii, self.inverse_length2 = np.zeros((2, count), np.float32)

    def update(self, capsules, joint_matrices):
        """Pose ``capsules`` under ``joint_matrices`` ``(P, 4, 4)`` (``Capsules.posed``)."""
        ends, radii = capsules.posed(joint_matrices)  # (Q, 2, 3): a few hundred bytes
        self.start[...] = ends[:, 0].T
        self.axis[...] = (ends[:, 1] - ends[:, 0]).T
        self.radii[...] = radii
        np.einsum("kq,kq->q", self.axis, self.axis, out=self.inverse_length2)
        np.maximum(self.inverse_length2, _TINY, out=self.inverse_length2)
        np.reciprocal(self.inverse_length2, out=self.inverse_length2)


class _Chunk:
    """Scratch of the vertex pass for ``n`` vertices and ``q`` capsules, float32."""

    def __init__(self, n, q, order):
        self.order = order
        self.points, self.normals = np.zeros((2, n, 3), np.float32)
        self.ignored = np.zeros((n, q), bool)
        self.pair = {name: np.zeros((n, q), np.float32) for name in
                     ("ox", "oy", "oz", "t", "ux", "uy", "uz", "d", "h", "k", "f", "w", "a", "b", "c", "e", "g")}
        self.seen = np.zeros((n, q), bool)
        self.straddles = np.zeros((n, q), bool)
        self.vertex = {name: np.zeros((n, 1), np.float32) for name in ("sum", "product", "share")}
        self.pair_basis = _Basis(order, (n, q))
        self.vertex_basis = _Basis(order, (n,))
        self.bands = _Bands(order, (n, q))
        self.hidden = np.zeros((order * order, n), np.float32)
        self.lobe_factors = np.repeat(clamped_cosine_bands(order), 2 * np.arange(order) + 1).astype(np.float32)

    def lobe(self, out):
        """The clamped-cosine lobe of each normal into ``out`` ``(n, order²)``."""
        rows = self.vertex_basis(self.normals[:, 0], self.normals[:, 1], self.normals[:, 2])
        np.multiply(rows.T, self.lobe_factors, out=out)

    def subtract_hidden(self, posed, out):
        """``out`` −= H of the chunk's vertices (FORMAT.md §3.8)."""
        p, s = self.pair, posed
        ox, oy, oz, t, ux, uy, uz, d, h, k, f, w, a, b = (p[n] for n in ("ox", "oy", "oz", "t", "ux", "uy", "uz",
                                                                        "d", "h", "k", "f", "w", "a", "b"))
        for o, axis in ((ox, 0), (oy, 1), (oz, 2)):  # start → vertex
            np.subtract(self.points[:, axis:axis + 1], s.start[axis], out=o)
        np.multiply(ox, s.axis[0], out=t)  # t: the nearest point's parameter on the segment
        t += np.multiply(oy, s.axis[1], out=a)
        t += np.multiply(oz, s.axis[2], out=a)
        t *= s.inverse_length2
        np.clip(t, 0.0, 1.0, out=t)
        for u, o, axis in ((ux, ox, 0), (uy, oy, 1), (uz, oz, 2)):  # vertex → nearest point
            np.multiply(t, s.axis[axis], out=u)
            u -= o
        np.multiply(ux, ux, out=d)
        d += np.multiply(uy, uy, out=a)
        d += np.multiply(uz, uz, out=a)
        np.sqrt(d, out=d)
        np.maximum(d, _TINY, out=a)
        for u in (ux, uy, uz):
            u /= a
        np.divide(d, s.radii, out=h)  # distance in radii
        np.multiply(ux, self.normals[:, 0:1], out=k)  # cosine of the normal and the direction to it
        k += np.multiply(uy, self.normals[:, 1:2], out=a)
        k += np.multiply(uz, self.normals[:, 2:3], out=a)
        np.greater(h, 1.0, out=self.seen)
        self.seen &= ~self.ignored
        np.maximum(h, 1.0 + 1e-6, out=h)
        _form_factor(k, h, f, [p[n] for n in ("a", "b", "c", "e", "g")], self.straddles)
        np.subtract(h, 1.0, out=a)  # the fade off the surface
        a *= 1.0 / FADE
        np.clip(a, 0.0, 1.0, out=a)
        f *= a
        f *= self.seen
        np.subtract(1.0, f, out=a)  # overlaps: the shares scaled to 1 − Π(1 − F)
        v = self.vertex
        np.prod(a, axis=1, keepdims=True, out=v["product"])
        np.sum(f, axis=1, keepdims=True, out=v["sum"])
        np.subtract(1.0, v["product"], out=v["share"])
        np.maximum(v["sum"], _TINY, out=v["sum"])
        v["share"] /= v["sum"]
        np.multiply(f, v["share"], out=w)
        w *= np.float32(pi)
        np.multiply(h, h, out=a)  # cos α = √(1 − 1/h²)
        np.reciprocal(a, out=a)
        np.subtract(1.0, a, out=a)
        np.maximum(a, 0.0, out=a)
        np.sqrt(a, out=a)
        bands = self.bands(a)
        rows = self.pair_basis(ux, uy, uz)
        for l in range(self.order):
            weight = w if l == 0 else np.multiply(w, bands[l], out=b)
            for index in range(l * l, (l + 1) * (l + 1)):
                rows[index] *= weight
        np.sum(rows, axis=2, out=self.hidden)
        out -= self.hidden.T


class _Basis:
    """Y_k of directions given as coordinate arrays of one shape, into rows
    ``(order², *shape)`` made once (``sh.sh_basis``'s recurrence: polynomials in x, y,
    z, no trigonometry), with no allocation per call."""

    def __init__(self, order, shape):
        self.order, self.norm = order, _normalization(order)
        self.rows = np.zeros((order * order,) + shape, np.float32)
        self.buffers = np.zeros((6,) + shape, np.float32)

    def __call__(self, x, y, z):
        rows, (cos_m, sin_m, swap, q, q_prev, q_next) = self.rows, self.buffers
        cos_m.fill(1.0)
        sin_m.fill(0.0)
        diagonal = 1.0  # Q_m^m = (2m − 1)!!
        for m in range(self.order):
            if m:  # Re, Im (x + iy)^m
                np.multiply(x, cos_m, out=swap)
                swap -= np.multiply(y, sin_m, out=q_next)
                sin_m *= x
                sin_m += np.multiply(y, cos_m, out=q_next)
                cos_m, swap = swap, cos_m
                diagonal *= 2 * m - 1
            q.fill(diagonal)
            for l in range(m, self.order):
                if l == m + 1:
                    np.copyto(q_prev, q)
                    q *= z
                    q *= 2 * m + 1
                elif l > m + 1:
                    np.multiply(z, q, out=q_next)
                    q_next *= 2 * l - 1
                    q_prev *= l + m - 1
                    q_next -= q_prev
                    q_next *= 1.0 / (l - m)
                    q_prev, q, q_next = q, q_next, q_prev
                if m == 0:
                    np.multiply(q, self.norm[l, 0], out=rows[l * l + l])
                else:
                    np.multiply(q, self.norm[l, m], out=rows[l * l + l + m])
                    np.multiply(rows[l * l + l + m], sin_m, out=rows[l * l + l - m])
                    rows[l * l + l + m] *= cos_m
        return rows


class _Bands:
    """g_l of caps of half-angle α from ``cos α`` (any shape), into rows made once:
    g_0 = 1, g_l = (1 + cos α) P′_l(cos α) / (l (l + 1)), which equals FORMAT.md's
    (P_{l−1} − P_{l+1}) / ((2l + 1)(1 − cos α)) without its cancellation for small caps."""

    def __init__(self, order, shape):
        self.order = order
        self.bands, self.legendre, self.slopes = np.zeros((3, order) + shape, np.float32)
        self.spare = np.zeros(shape, np.float32)

    def __call__(self, c):
        g, p, dp, spare = self.bands, self.legendre, self.slopes, self.spare
        g[0].fill(1.0)
        p[0].fill(1.0)
        dp[0].fill(0.0)
        for l in range(1, self.order):
            np.multiply(c, p[l - 1], out=p[l])  # P_l = ((2l − 1) c P_{l−1} − (l − 1) P_{l−2}) / l
            p[l] *= 2 * l - 1
            if l > 1:
                p[l] -= np.multiply(p[l - 2], l - 1, out=spare)
            p[l] *= 1.0 / l
            np.multiply(c, dp[l - 1], out=dp[l])  # P′_l = l P_{l−1} + c P′_{l−1}
            dp[l] += np.multiply(p[l - 1], l, out=spare)
            np.add(c, 1.0, out=spare)
            np.multiply(spare, dp[l], out=g[l])
            g[l] *= 1.0 / (l * (l + 1))
        return g


def _form_factor(k, h, out, scratch, straddles):
    """The share F of the cosine-weighted hemisphere a sphere covers (as
    ``capsules.sphere_form_factor``, in float32 buffers): ``k`` the cosine of the normal
    and the direction to its centre, ``h`` > 1 its distance in radii; ``scratch`` five
    arrays of their shape."""
    h2, across, root_h, root_k, side = scratch
    np.multiply(h, h, out=h2)
    np.maximum(k, 0.0, out=out)
    out /= h2  # wholly above the horizon (0 wholly below)
    np.multiply(h2, k, out=root_k)
    root_k *= k
    np.subtract(1.0, root_k, out=root_k)  # 1 − h²k² > 0: the sphere straddles the horizon
    np.greater(root_k, 0.0, out=straddles)
    if not straddles.any():
        return out
    np.maximum(root_k, 0.0, out=root_k)
    np.sqrt(root_k, out=root_k)  # √(1 − h²k²)
    np.subtract(h2, 1.0, out=root_h)
    np.maximum(root_h, _TINY, out=root_h)
    np.sqrt(root_h, out=root_h)  # √(h² − 1)
    np.multiply(k, k, out=side)
    np.subtract(1.0, side, out=side)
    np.maximum(side, _TINY, out=side)
    np.sqrt(side, out=side)  # √(1 − k²)
    np.multiply(k, root_h, out=across)
    np.negative(across, out=across)
    across /= side
    np.clip(across, -1.0, 1.0, out=across)
    np.arccos(across, out=across)
    across *= k
    np.multiply(root_k, root_h, out=side)
    across -= side
    across /= h2
    np.divide(root_k, root_h, out=side)
    np.arctan(side, out=side)
    across += side
    across *= np.float32(1.0 / pi)
    np.copyto(out, across, where=straddles)
    return out


def skinned_to(mesh, joints):
    """``(V, C)`` bool: whether each vertex is skinned (weight > 0) to each capsule's joint."""
    skinned = mesh.weights > 0
    joints = np.asarray(joints)
    if not len(joints):
        return np.zeros((mesh.vertex_count, 0), dtype=bool)
    return np.stack([np.any((mesh.joints == joint) & skinned, axis=1) for joint in joints], axis=1)
