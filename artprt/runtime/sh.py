"""Real spherical harmonics in the project's convention, and their rotation.

Real, orthonormal, no Condon–Shortley phase (the three.js / Unity convention), index
k = l² + l + m; order n means bands l = 0 … n − 1 and n² coefficients. The formulas are
applied to the raw x, y, z of a direction (so Y₁,₋₁ ∝ y, Y₁,₀ ∝ z, Y₁,₁ ∝ x).

Rotation has one public API in three forms: :func:`rotate_sh` turns coefficient rows
in one call, :func:`sh_rotation` gives the matrix, :func:`light_rotations` turns many
lights by many rotations in its own buffers, as a runtime does every frame.
"""

from functools import lru_cache
from math import factorial, isqrt, pi, sqrt

import numpy as np

from .transforms import quat_normalize, quat_to_matrix

MAX_ORDER = 8


def check_order(order):
    """``order`` as an int in 1 … MAX_ORDER, or a ValueError that says so."""
    if int(order) != order or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"SH order must be an integer from 1 to {MAX_ORDER}, got {order!r}")
    return int(order)


def band_slices(order):
    """The slice of each band's coefficients: ``[slice(l², (l+1)²) for l < order]``."""
    return [slice(l * l, (l + 1) * (l + 1)) for l in range(order)]


@lru_cache(maxsize=None)
def _normalization(order):
    """K_l^m·(√2 for m ≠ 0) for every (l, m ≥ 0) below ``order``."""
    k = {}
    for l in range(order):
        for m in range(l + 1):
            norm = sqrt((2 * l + 1) / (4 * pi) * factorial(l - m) / factorial(l + m))
            k[l, m] = norm * (sqrt(2.0) if m else 1.0)
    return k


def sh_basis(directions, order, out=None):
    """Y_k of unit ``directions`` ``(..., 3)``, as ``(..., order²)``.

    Uses the associated-Legendre recurrence in z with sinᵐθ folded into
    Re/Im (x + iy)ᵐ, so every term is a polynomial in x, y, z: no trigonometry, no
    square roots per direction.
    """
    order = check_order(order)
    d = np.asarray(directions)
    rows = _basis_rows(d.reshape(-1, 3), order)
    out = np.empty(d.shape[:-1] + (order * order,), dtype=rows.dtype) if out is None else out
    out.reshape(-1, order * order)[...] = rows.T
    return out


def _basis_rows(directions, order):
    """Y_k of ``(M, 3)`` directions as ``(order², M)``: one contiguous row per k."""
    dtype = directions.dtype if directions.dtype in (np.float32, np.float64) else np.float64
    x, y, z = directions.T.astype(dtype)
    rows = np.empty((order * order, len(x)), dtype=dtype)
    norm = _normalization(order)
    cos_m, sin_m = np.ones_like(x), np.zeros_like(x)  # Re, Im (x + iy)^m
    diagonal = 1.0  # Q_m^m(z) = (2m − 1)!!, a constant
    for m in range(order):
        if m:
            cos_m, sin_m = x * cos_m - y * sin_m, x * sin_m + y * cos_m
            diagonal *= 2 * m - 1
        q_prev, q = None, np.full_like(x, diagonal)
        for l in range(m, order):
            if l == m + 1:
                q_prev, q = q, (2 * m + 1) * z * q
            elif l > m + 1:
                q_prev, q = q, ((2 * l - 1) * z * q - (l + m - 1) * q_prev) / (l - m)
            if m == 0:
                np.multiply(q, norm[l, 0], out=rows[l * l + l])
            else:
                np.multiply(q, norm[l, m], out=rows[l * l + l + m])
                np.multiply(rows[l * l + l + m], sin_m, out=rows[l * l + l - m])
                rows[l * l + l + m] *= cos_m
    return rows


def clamped_cosine_bands(order):
    """A_l with ∫ max(0, n·ω) Y_lm(ω) dω = A_l Y_lm(n): π, 2π/3, π/4, 0, −π/24, …"""
    bands = np.zeros(check_order(order))
    bands[0] = pi
    if order > 1:
        bands[1] = 2 * pi / 3
    for l in range(2, order, 2):
        bands[l] = (2 * pi * (-1) ** (l // 2 - 1) / ((l + 2) * (l - 1))
                    * factorial(l) / (2 ** l * factorial(l // 2) ** 2))
    return bands


def basis_factors(order):
    """``(order, order)``: [l, m] = K_l^m (·√2 for m > 0), 0 above the diagonal: the
    factors of the basis polynomials in a direction (what the GPU's capsule prior sums)."""
    factors = np.zeros((order, order))
    for (l, m), value in _normalization(order).items():
        factors[l, m] = value
    return factors


def clamped_cosine_factors(order):
    """``(order, order)``: [l, m] = A_l · K_l^m (·√2 for m > 0), 0 above the diagonal: the
    factors of the basis polynomials in a normal that give its unshadowed transfer
    (what the GPU's unshadowed shading sums)."""
    return basis_factors(order) * clamped_cosine_bands(order)[:, None]


def clamped_cosine(normals, order):
    """The unshadowed transfer of unit ``normals`` ``(..., 3)``: A_l Y_lm(n)."""
    y = sh_basis(normals, order)
    y *= np.repeat(clamped_cosine_bands(order), 2 * np.arange(order) + 1).astype(y.dtype)
    return y


def rotate_sh(coefficients, rotations, order, angles=None):
    """Coefficients of f(Rᵀω) from those of f(ω): the function turned by R.

    ``coefficients`` ``(V, order²)``; ``rotations`` one proper rotation ``(3, 3)`` for
    all rows or ``(V, 3, 3)``, one per row, or None with ``angles`` (α, β, γ), R =
    Rz(α)·Ry(β)·Rz(γ), each one per row or one for all. For a transfer vector baked in
    a local frame F (world = F·local) ``rotate_sh(t, F)`` gives it in the world.

    The one-call form; :func:`sh_rotation` gives the matrix, :func:`light_rotations`
    the batched, allocation-free form a runtime turns its lights with every frame.
    """
    if angles is None:
        angles = zyz_angles(np.asarray(rotations, dtype=np.float64))
    return _rotate_zyz(coefficients, *angles, order)


def zyz_angles(rotations):
    """(α, β, γ) with R = Rz(α)·Ry(β)·Rz(γ), for ``(..., 3, 3)`` proper rotations."""
    r = np.asarray(rotations, dtype=np.float64)
    beta = np.arccos(np.clip(r[..., 2, 2], -1.0, 1.0))
    alpha = np.arctan2(r[..., 1, 2], r[..., 0, 2])
    gamma = np.arctan2(r[..., 2, 1], -r[..., 2, 0])
    # on the z axis only α + γ is defined: put it all in α
    pole = np.hypot(r[..., 0, 2], r[..., 1, 2]) < 1e-9
    flip = np.where(r[..., 2, 2] > 0, 1.0, -1.0)
    alpha = np.where(pole, np.arctan2(flip * r[..., 1, 0], flip * r[..., 0, 0]), alpha)
    gamma = np.where(pole, 0.0, gamma)
    return alpha, beta, gamma


def _rotate_zyz(coefficients, alpha, beta, gamma, order):
    """``rotate_sh`` for R = Rz(α)·Ry(β)·Rz(γ), angles one per row or one for all.

    Ry(β) = Rx(−90°)·Rz(β)·Rx(90°), so the work is three turns about z, which only mix
    each (m, −m) pair, and two products with one fixed matrix per band: O(l²) per band
    and row, with no SH evaluated.
    """
    order = check_order(order)
    c = np.array(coefficients, dtype=np.result_type(coefficients, np.float32), copy=True)
    c2 = c.reshape(-1, order * order)
    quarter = _quarter_turns(order)
    _turn_about_z(c2, gamma, order)
    _apply_per_band(c2, quarter, order)
    _turn_about_z(c2, beta, order)
    _apply_per_band(c2, [q.T for q in quarter], order)
    _turn_about_z(c2, alpha, order)
    return c


def _turn_about_z(c, angle, order):
    """In place: f(ω) → f(Rz(θ)ᵀω). A cos mφ + b sin mφ becomes
    (a cos mθ − b sin mθ) cos mφ + (a sin mθ + b cos mθ) sin mφ."""
    angle = np.asarray(angle, dtype=c.dtype).reshape(-1, 1)
    for m in range(1, order):
        plus = [l * l + l + m for l in range(m, order)]
        minus = [l * l + l - m for l in range(m, order)]
        cos, sin = np.cos(m * angle), np.sin(m * angle)
        a, b = c[:, plus], c[:, minus]
        c[:, plus] = a * cos - b * sin
        c[:, minus] = a * sin + b * cos


def _apply_per_band(c, matrices, order):
    for band, matrix in zip(band_slices(order), matrices):
        c[:, band] = c[:, band] @ matrix.T.astype(c.dtype)


@lru_cache(maxsize=None)
def fibonacci_sphere(count):
    """``count`` unit directions spread evenly over the sphere (a spherical Fibonacci
    lattice, polar axis +z), each standing for 4π / count of solid angle."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = k * pi * (3.0 - sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _quarter_turns(order):
    """The band matrices of Rx(90°), fixed once by least squares on probe directions.

    A turned band-l function is again a band-l function, so its matrix is fixed exactly
    by its values at 2l + 1 or more generic directions: order² Fibonacci-sphere
    directions keep every band well conditioned (condition ≤ 3.5).
    """
    probe = fibonacci_sphere(order * order)
    quarter = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    before, after = sh_basis(probe, order), sh_basis(probe @ quarter, order)  # Y(ω), Y(Rᵀω)
    # f(Rᵀω) = Σ c_k Y_k(Rᵀω) = Σ (D c)_k Y_k(ω): D solves before·D = after, band by band
    return [np.linalg.lstsq(before[:, b], after[:, b], rcond=None)[0] for b in band_slices(order)]


def sh_rotation(rotation, order):
    """The ``(order², order²)`` block-diagonal matrix D with D·c = ``rotate_sh(c, R)``
    (or a stack ``(N, order², order²)`` of them for rotations ``(N, 3, 3)``)."""
    r = np.asarray(rotation, dtype=np.float64)
    stack = r.reshape(-1, 3, 3)
    matrices = _ZyzRotations(order, len(stack)).matrices(stack).copy()
    return matrices[0] if r.ndim == 2 else matrices


@lru_cache(maxsize=None)
def _turn_tables(order):
    """What building D = Z(α)·Qᵀ·Z(β)·Q·Z(γ) needs: the quarter-turn bands Q (and Qᵀ) as
    one block-diagonal matrix, and where each Z(θ) has entries cos(mθ − phase): at rows
    plus/minus, a = cos mθ on the diagonal, −sin mθ = cos(mθ + π/2) at (plus, minus) and
    sin mθ = cos(mθ − π/2) at (minus, plus) (see _turn_about_z)."""
    count = order * order
    quarter = np.zeros((count, count))
    for band, matrix in zip(band_slices(order), _quarter_turns(order)):
        quarter[band, band] = matrix
    pairs = [(l * l + l + m, l * l + l - m, m) for l in range(order) for m in range(1, l + 1)]
    plus, minus, m = (np.array(column, dtype=np.intp) for column in zip(*pairs)) if pairs else ([],) * 3
    rows = np.concatenate([plus, minus, plus, minus]).astype(np.intp)
    cols = np.concatenate([plus, minus, minus, plus]).astype(np.intp)
    return (quarter, np.ascontiguousarray(quarter.T), rows, cols, np.tile(np.asarray(m, dtype=np.float64), 4),
            np.repeat([0.0, 0.0, -pi / 2, pi / 2], len(pairs)))


class _ZyzRotations:
    """The SH rotations of ``count`` turns of each of ``lights`` lights at once, in its
    own buffers, D = Z(α)·Qᵀ·Z(β)·Q·Z(γ) with Q the fixed quarter-turn bands and each Z
    written in place (its entries are cos(mθ − phase)): exact at any order, from vectorized Z-Y-Z angles and batched
    products. :class:`_PolynomialRotations` is the faster one up to order 4.

    Both take rotations as columns too: write R's entries into ``entries`` ``(9,
    lights·count)`` (row 3a + i holds R[a, i]; light p's turns are columns p·count …
    p·count + count − 1) and call :meth:`turn` with an ``out`` ``(lights, 3·order²,
    count)`` of band rows (band l's are rows 3l² … 3(l+1)² − 1, row 3l² + c·(2l+1) + i
    for channel c, coefficient i of the band): each light's contiguous, so that a
    runtime turns a chunk of lights at a time into its slice. :func:`channel_rows`
    lays them out rotation-major with channel rows, to gather whole rotations.
    """

    def __init__(self, order, count, lights=1):
        self.order = check_order(order)
        self.count, self.lights = count, lights
        size, total = self.order * self.order, lights * count
        self._quarter, self._quarter_t, self._rows, self._cols, self._m, self._phase = _turn_tables(self.order)
        self._entries = np.empty((total, len(self._m)))
        self._turns = np.broadcast_to(np.eye(size), (3, total, size, size)).copy()  # Z(α), Z(β), Z(γ)
        self._left, self._right = np.empty((total, size, size)), np.empty((total, size, size))
        self._matrices = np.empty((total, size, size))
        self.entries = np.empty((9, total))
        self._rotations = np.empty((total, 3, 3))
        self._turned = np.empty((lights, count, size, 3))

    def matrices(self, rotations):
        """D ``(lights·count, order², order²)`` of proper rotations ``(lights·count, 3, 3)`` (the buffer)."""
        for turn, angle in zip(self._turns, zyz_angles(rotations)):
            np.multiply(angle[:, None], self._m, out=self._entries)
            self._entries -= self._phase
            np.cos(self._entries, out=self._entries)
            turn[:, self._rows, self._cols] = self._entries
        alpha, beta, gamma = self._turns
        np.matmul(alpha, self._quarter_t, out=self._left)
        np.matmul(self._left, beta, out=self._right)
        np.matmul(self._right, self._quarter, out=self._left)
        return np.matmul(self._left, gamma, out=self._matrices)

    def turn(self, coefficients, out):
        """Each light of ``coefficients`` ``(lights, order², 3)`` (or one ``(order², 3)``)
        turned by each of its rotations in :attr:`entries`, into ``out``'s band rows."""
        self._rotations.reshape(-1, 9)[...] = self.entries.T
        matrices = self.matrices(self._rotations).reshape(self._turned.shape[:2] + self._matrices.shape[1:])
        lights = np.asarray(coefficients).reshape(-1, 1, *self._turned.shape[2:])
        turned = np.matmul(matrices, lights, out=self._turned)  # (lights, count, order², 3)
        for l, band in enumerate(band_slices(self.order)):
            np.copyto(out[:, 3 * l * l:3 * (l + 1) ** 2].reshape(self.lights, 3, 2 * l + 1, -1),
                      turned[:, :, band].transpose(0, 3, 2, 1))
        return out

    @property
    def nbytes(self):
        """The bytes of its buffers."""
        return sum(buffer.nbytes for buffer in (self._entries, self._turns, self._left, self._right, self._matrices,
                                                self.entries, self._rotations, self._turned))

    def rotate(self, coefficients, rotations, out):
        """``out[u] = D(rotations[u]) · coefficients`` for one light ``(order², 3)`` and
        ``count`` rotations ``(count, 3, 3)``: a convenience (it allocates), where a frame
        fills :attr:`entries` and calls :meth:`turn` into its own buffer."""
        return _rotate_by_turning(self, coefficients, rotations, out)


class _PolynomialRotations:
    """Band l of D(R) is a polynomial of degree l in the nine entries of R (it is a
    piece of R's l-th symmetric power), so the lights that rotations turn are a few
    products of R's monomials with matrices folded from each light once per call:
    about a dozen numpy calls for all lights and rotations together, no trigonometry.
    Rotations are columns (:class:`_ZyzRotations` says how), so every operand is a
    contiguous row of ``lights·count`` values, which small numpy calls need to be
    fast. The polynomials are fitted, exactly, to :class:`_ZyzRotations` on seeded
    rotations; order ≤ 4 (165 cubic monomials; degree l has C(l + 8, 8))."""

    MAX_ORDER = 4

    def __init__(self, order, count, lights=1, dtype=np.float64):
        self.order = check_order(order)
        if self.order > self.MAX_ORDER:
            raise ValueError(f"polynomial SH rotation goes to order {self.MAX_ORDER}, got {order}")
        self.count, self.lights = count, lights
        total = lights * count
        self.entries = np.empty((9, total), dtype)
        # band l: (2l+1, (2l+1)·m_l) with [j, i·m_l + m] = P_l[m, i, j], so that a light's
        # band folds into rows (channel, i) against the monomials m in one product
        self._polynomials = _folding_polynomials(self.order, np.dtype(dtype).str)
        self._products = _monomial_indices()[:max(self.order - 2, 0)]  # degrees 2 and 3, as needed
        self._monomials = [None, self.entries] + [np.empty((len(first), total), dtype) for first, _ in self._products]
        # one buffer, used in turn: the monomials' gathered factors, then each band's folded lights
        self._scratch = np.empty(max([len(first) * total for first, _ in self._products]
                                     + [lights * 3 * (2 * l + 1) * MONOMIALS[l] for l in range(self.order)]), dtype)
        self._lights = np.empty((lights, self.order ** 2, 3), dtype)

    def turn(self, coefficients, out):
        """Each light of ``coefficients`` ``(lights, order², 3)`` (or one ``(order², 3)``)
        turned by each of its rotations in :attr:`entries`, into ``out``'s band rows
        ``(lights, 3·order², count)`` (:class:`_ZyzRotations` says how they lie)."""
        monomials, total = self._monomials, self.entries.shape[1]
        for degree, (lower, entry) in enumerate(self._products, start=2):
            gathered = self._scratch[:len(entry) * total].reshape(-1, total)
            np.take(monomials[degree - 1], lower, axis=0, out=monomials[degree], mode="clip")
            np.take(self.entries, entry, axis=0, out=gathered, mode="clip")
            monomials[degree] *= gathered
        lights = self._lights
        np.copyto(lights, np.asarray(coefficients).reshape(lights.shape))  # in the rotation's dtype
        out[:, :3] = lights[:, 0, :, None]  # band 0 does not turn
        for l in range(1, self.order):
            width = 2 * l + 1
            folded = self._scratch[:self.lights * 3 * width * MONOMIALS[l]].reshape(self.lights, 3 * width, -1)
            np.matmul(lights[:, l * l:(l + 1) ** 2].transpose(0, 2, 1), self._polynomials[l],
                      out=folded.reshape(self.lights, 3, -1))
            per_light = monomials[l].reshape(len(monomials[l]), self.lights, self.count).transpose(1, 0, 2)
            np.matmul(folded, per_light, out=out[:, 3 * l * l:3 * (l + 1) ** 2])
        return out

    @property
    def nbytes(self):
        """The bytes of its buffers (the polynomials are shared)."""
        return sum(buffer.nbytes for buffer in (*self._monomials[1:], self._scratch, self._lights))

    def rotate(self, coefficients, rotations, out):
        """``out[u] = D(rotations[u]) · coefficients`` for one light ``(order², 3)`` and
        ``count`` rotations ``(count, 3, 3)``: a convenience (it allocates), where a frame
        fills :attr:`entries` and calls :meth:`turn` into its own buffer."""
        return _rotate_by_turning(self, coefficients, rotations, out)


MONOMIALS = (1, 9, 45, 165)  # monomials of degree 0 … 3 in R's nine entries


def channel_rows(band_rows, out):
    """``out`` ``(count, lights, 3, order²)``: :meth:`turn`'s band rows ``(lights,
    3·order², count)`` laid out rotation-major with channel rows, one copy per band."""
    for l in range(isqrt(out.shape[-1])):
        width = 2 * l + 1
        np.copyto(out[..., l * l:(l + 1) ** 2].transpose(1, 2, 3, 0),
                  band_rows[:, 3 * l * l:3 * (l + 1) ** 2].reshape(len(band_rows), 3, width, -1))
    return out


def _rotate_by_turning(rotation, coefficients, rotations, out):
    rotation.entries[:, :len(rotations)] = rotations.reshape(len(rotations), 9).T
    size = rotation.order ** 2
    turned = rotation.turn(coefficients, np.empty((1, 3 * size, rotation.count)))
    out[...] = channel_rows(turned, np.empty((rotation.count, 1, 3, size)))[:len(rotations), 0].transpose(0, 2, 1)
    return out


@lru_cache(maxsize=None)
def _folding_polynomials(order, dtype):
    """Per band l ≥ 1, :func:`_rotation_polynomials` as ``(2l+1, (2l+1)·m_l)`` in ``dtype``
    with [j, i·m_l + m] = P_l[m, i, j], read-only and shared by every rotation buffer."""
    folded = [None]
    for l, p in enumerate(_rotation_polynomials(order)[1:], start=1):
        matrix = np.ascontiguousarray(p.reshape(-1, 2 * l + 1, 2 * l + 1).transpose(2, 1, 0).reshape(2 * l + 1, -1),
                                      dtype=dtype)
        matrix.flags.writeable = False
        folded.append(matrix)
    return tuple(folded)


def _monomial_indices():
    """For degree 2 then 3, the columns (lower-degree monomial, entry) whose products are
    the monomials r_a r_b (a ≤ b), then r_a r_b r_c (a ≤ b ≤ c)."""
    pairs = [(a, b) for a in range(9) for b in range(a, 9)]
    pair_index = {p: k for k, p in enumerate(pairs)}
    triples = [(a, b, c) for a, b in pairs for c in range(b, 9)]
    return ((np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])),
            (np.array([pair_index[a, b] for a, b, _ in triples]), np.array([c for *_, c in triples])))


@lru_cache(maxsize=None)
def _rotation_polynomials(order):
    """Per band l ≥ 1, the ``(m_l · (2l+1), 2l+1)`` matrix P with D_l(R)[i, j] =
    Σ_m monomial_m(R) · P[m·(2l+1) + i, j], by least squares on 4 × m_l seeded rotations
    (exact: residuals at rounding level)."""
    pairs, triples = _monomial_indices()
    count = 4 * len(triples[0])
    turns = quat_to_matrix(quat_normalize(np.random.default_rng(2007).normal(size=(count, 4))))
    r = turns.reshape(count, 9)
    monomials = [None, r]
    monomials.append(r[:, pairs[0]] * r[:, pairs[1]])
    monomials.append(monomials[2][:, triples[0]] * r[:, triples[1]])
    exact = _ZyzRotations(order, count).matrices(turns)
    polynomials = [None]
    for l, band in enumerate(band_slices(order)[1:], start=1):
        width = 2 * l + 1
        solution = np.linalg.lstsq(monomials[l], exact[:, band, band].reshape(count, -1), rcond=None)[0]
        polynomials.append(np.ascontiguousarray(solution.reshape(-1, width)))  # rows m·w + i, columns j
    return polynomials


def light_rotations(order, count, lights=1, dtype=np.float64):
    """The fastest exact batched rotation for ``order`` (``count`` turns of each of
    ``lights`` lights): polynomial up to order 4, evaluated in ``dtype`` (above, the
    Z-Y-Z products always run in float64)."""
    if check_order(order) <= _PolynomialRotations.MAX_ORDER:
        return _PolynomialRotations(order, count, lights, dtype)
    return _ZyzRotations(order, count, lights)
