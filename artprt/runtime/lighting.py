"""Distant lighting as RGB radiance SH in the world frame, and its conversions.

``Lighting`` holds L_k, the SH coefficients of the incident radiance L(ω), as an
``(order², 3)`` float64 array in the project's convention (``sh.py``) and in glTF's
world frame (right-handed, +y up); a vertex of albedo ρ and transfer T shades as
ρ/π · Σ_k T_k L_k. It converts from equirectangular images and glTF
``EXT_lights_image_based`` irradiance, and to and from three.js and Unity SH; the
orientations, bases and signs of each, and the sources they were read from, are in
docs/LIGHTING.md.
"""

import json
from math import pi, sqrt

import numpy as np

from ..format.errors import ArtprtError
from ..format.metadata import SH_CONVENTION
from . import sh
from .frozen import Frozen, freeze

FRAME = "world, glTF (+y up)"
PRESETS = ("sky", "studio", "overcast", "sun")
WINDOWS = ("hanning", "lanczos")
ENGINE_ORDER = 3  # three.js and Unity keep bands l ≤ 2

# the bare polynomial and its constant for each k < 9 (three.js getBasisAt, Unity's manual)
_L2_POLYNOMIALS = ("1", "y", "z", "x", "xy", "yz", "3zz-1", "xz", "xx-yy")
_L2_CONSTANTS = np.array([1 / (2 * sqrt(pi))] + [sqrt(3) / (2 * sqrt(pi))] * 3
                         + [sqrt(15) / (2 * sqrt(pi))] * 2 + [sqrt(5) / (4 * sqrt(pi))]
                         + [sqrt(15) / (2 * sqrt(pi)), sqrt(15) / (4 * sqrt(pi))])


class LightingError(ArtprtError):
    """A lighting description that cannot be used; ``field`` names the offending part."""

    def __init__(self, field, problem):
        self.field, self.problem = field, problem
        super().__init__(f"{field}: {problem}" if field else problem)


class Lighting(Frozen):
    """RGB radiance SH in the world frame; immutable, every operation returns a new one."""

    def __init__(self, coefficients):
        c = np.array(coefficients, dtype=np.float64)
        order = round(sqrt(c.shape[0])) if c.ndim == 2 else 0
        if c.ndim != 2 or c.shape[1] != 3 or order * order != c.shape[0] or not 1 <= order <= sh.MAX_ORDER:
            raise LightingError("coefficients", f"must have shape (n², 3) with n from 1 to {sh.MAX_ORDER}, "
                                                f"got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise LightingError("coefficients", "must be finite")
        self._coefficients = c
        freeze(self)

    @property
    def order(self):
        return round(sqrt(len(self._coefficients)))

    @property
    def coefficients(self):
        """The ``(order², 3)`` radiance coefficients (read-only)."""
        return self._coefficients

    def __repr__(self):
        return f"Lighting(order={self.order}, L00={self._coefficients[0].round(4).tolist()})"

    # -- building --------------------------------------------------------------------

    @classmethod
    def from_equirect(cls, image, order):
        """Project an equirectangular linear-radiance image (H, W, 3) (orientation in the
        module docstring), each pixel a constant over its exact solid angle.

        Per pixel the integral of Y_lm separates into one over the row (polar angle, by
        Gauss–Legendre, near exact for these smooth functions) and one over the column
        (cos mφ or sin mφ, exact), so the cost is one (H·3, W) × (W, order²) product.
        """
        order = sh.check_order(order)
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
            raise LightingError("image", f"must have shape (H, W, 3), got {image.shape}")
        if not np.all(np.isfinite(image)):
            raise LightingError("image", "must be finite")
        height, width = image.shape[:2]
        rows = _row_integrals(height, order)  # (H, K)
        columns = _column_integrals(width, order)  # (W, K)
        per_row = np.einsum("hwc,wk->hkc", image.astype(np.float64, copy=False), columns)
        pole_frame = np.einsum("hkc,hk->kc", per_row, rows)
        return cls(sh.rotate_sh(pole_frame.T, _EQUIRECT_FRAME, order).T)

    @classmethod
    def from_irradiance(cls, coefficients):
        """Radiance from irradiance SH E_lm = A_l L_lm (``EXT_lights_image_based``'s
        ``irradianceCoefficients``, see the module docstring): L_lm = E_lm / A_l.

        Orders 1 to 3 only: A_3 = 0, so band 3 of the radiance is not in E at all.
        """
        e = np.array(coefficients, dtype=np.float64)
        if e.ndim != 2 or e.shape[1] != 3 or e.shape[0] not in (1, 4, 9):
            raise LightingError("coefficients", f"irradiance SH must have shape (1, 3), (4, 3) or (9, 3), "
                                                f"got {e.shape}")
        order = round(sqrt(e.shape[0]))
        return cls(e / _per_coefficient(sh.clamped_cosine_bands(order))[:, None])

    @classmethod
    def preset(cls, name, order=4, **params):
        """A built-in light: ``"sky"`` (clear sky with a sun; ``sun_direction`` towards
        the sun, ``ground_albedo``), ``"studio"`` (key, fill and rim softboxes over a dim
        backdrop), ``"overcast"`` (CIE overcast sky; ``ground_albedo``) or ``"sun"`` (a
        strong sun over a dim sky, for showing self-shadowing; as ``"sky"`` takes).

        Built from projected analytic skies and von Mises–Fisher lobes, then Hanning-
        windowed, so the radiance is non-negative at every order. Each is scaled so that
        its brightest normal gets E/π = 1 in its brightest channel (a white Lambertian
        surface facing it renders at 1.0), so one exposure suits all of them.
        """
        if name not in PRESETS:
            raise LightingError("preset", f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
        order = sh.check_order(order)
        coefficients = Lighting(_PRESET_BUILDERS[name](order, **params)).windowed().coefficients
        peak = (sh.clamped_cosine(sh.fibonacci_sphere(4096)[:, [0, 2, 1]], order) @ coefficients).max(axis=0).max() / pi
        return cls(coefficients / peak)

    # -- changing ----------------------------------------------------------------------

    def rotated(self, rotation):
        """The light turned by the proper rotation R: L'(ω) = L(Rᵀω). A turning sun is
        one call per frame."""
        r = np.asarray(rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            raise LightingError("rotation", f"must be a finite 3 × 3 matrix, got shape {r.shape}")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise LightingError("rotation", "must be a proper rotation (orthonormal, determinant +1)")
        return Lighting(sh.sh_rotation(r, self.order) @ self._coefficients)

    def rotated_about_y(self, angle):
        """``rotated`` by ``angle`` radians about +y (right-handed: +z turns towards +x)."""
        c, s = np.cos(angle), np.sin(angle)
        return self.rotated(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))

    def windowed(self, kind="hanning", width=None):
        """A copy with ringing suppressed by σ-factors per band (Sloan, "Stupid Spherical
        Harmonics Tricks", §windowing): Hanning (1 + cos(π l / w)) / 2 or Lanczos
        sinc(π l / w), zero from l = w on. The default width w = order keeps every band and
        makes the next, missing one the first zero, which for a delta light cuts the
        negative lobe from 25 % of the peak to 5 % at order 4. Band 0 is kept, so the
        total power (L00) is unchanged.
        """
        if kind not in WINDOWS:
            raise LightingError("kind", f"unknown window {kind!r}; known: {', '.join(WINDOWS)}")
        width = self.order if width is None else width
        if not np.isfinite(width) or width <= 0:
            raise LightingError("width", f"must be a positive number, got {width!r}")
        x = np.arange(self.order) / width
        if kind == "hanning":
            sigma = np.where(x < 1, (1 + np.cos(np.pi * x)) / 2, 0.0)
        else:
            sigma = np.where(x < 1, np.sinc(x), 0.0)
        return Lighting(self._coefficients * _per_coefficient(sigma)[:, None])

    def with_order(self, order):
        """Truncated to, or padded with zero bands up to, ``order``."""
        order = sh.check_order(order)
        out = np.zeros((order * order, 3))
        keep = min(order, self.order) ** 2
        out[:keep] = self._coefficients[:keep]
        return Lighting(out)

    def __add__(self, other):
        """The sum of two lights (bands missing from the lower order count as zero)."""
        if not isinstance(other, Lighting):
            return NotImplemented
        order = max(self.order, other.order)
        return Lighting(self.with_order(order).coefficients + other.with_order(order).coefficients)

    def __mul__(self, scale):
        """The light scaled by a number or an RGB triple."""
        return Lighting(self._coefficients * np.asarray(scale, dtype=np.float64))

    __rmul__ = __mul__

    # -- evaluating --------------------------------------------------------------------

    def radiance(self, directions):
        """L(ω) for unit ``directions`` (..., 3) as (..., 3)."""
        return sh.sh_basis(np.asarray(directions, dtype=np.float64), self.order) @ self._coefficients

    def irradiance(self, normals):
        """E(n) = ∫ L(ω) max(0, n·ω) dω for unit ``normals`` (..., 3) as (..., 3): what an
        unoccluded vertex receives (its shade is albedo/π · E)."""
        return sh.clamped_cosine(np.asarray(normals, dtype=np.float64), self.order) @ self._coefficients

    # -- JSON --------------------------------------------------------------------------

    def to_dict(self):
        return {"order": self.order, "convention": SH_CONVENTION, "frame": FRAME,
                "coefficients": self._coefficients.tolist()}

    @classmethod
    def from_dict(cls, doc):
        """The inverse of ``to_dict``; a LightingError names the first wrong field."""
        if not isinstance(doc, dict):
            raise LightingError("", f"lighting must be a JSON object, got {type(doc).__name__}")
        for key, expected in (("convention", SH_CONVENTION), ("frame", FRAME)):
            if key in doc and doc[key] != expected:
                raise LightingError(key, f"must be {expected!r}, got {str(doc[key])[:80]!r}")
        order = doc.get("order")
        if type(order) is not int or not 1 <= order <= sh.MAX_ORDER:
            raise LightingError("order", f"must be an integer from 1 to {sh.MAX_ORDER}, got {order!r}")
        if "coefficients" not in doc:
            raise LightingError("coefficients", "is required")
        coefficients = rgb_triplets(doc["coefficients"], "coefficients")
        if len(coefficients) != order * order:
            raise LightingError("coefficients", f"order {order} needs {order * order} RGB triplets, "
                                                f"got {len(coefficients)}")
        return cls(coefficients)

    def to_json(self):
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text):
        try:
            doc = json.loads(text, parse_constant=lambda name: float("nan"))
        except (ValueError, RecursionError) as exc:
            raise LightingError("", f"not valid JSON ({str(exc)[:80]})") from None
        return cls.from_dict(doc)

    # -- other engines -------------------------------------------------------------------

    def to_threejs(self):
        """three.js ``SphericalHarmonics3.coefficients`` as (9, 3); ``.ravel()`` is its
        ``toArray()``. Same basis and frame: a copy of bands l ≤ 2."""
        return self.with_order(ENGINE_ORDER).coefficients.copy()

    @classmethod
    def from_threejs(cls, coefficients, order=ENGINE_ORDER):
        """From three.js coefficients, (9, 3) or its flat ``toArray()`` of 27."""
        c = np.asarray(coefficients, dtype=np.float64)
        if c.size != 27:
            raise LightingError("coefficients", f"three.js SH has 9 RGB coefficients, got {c.shape}")
        return cls(c.reshape(9, 3)).with_order(order)

    def to_unity(self, mirror="x"):
        """Unity ``SphericalHarmonicsL2`` as (3, 9) ``[channel, coefficient]``, for a
        scene imported by negating ``mirror`` (module docstring)."""
        radiance = self.with_order(ENGINE_ORDER).coefficients * _mirror_signs(mirror)[:, None]
        unity = radiance * (_L2_CONSTANTS * _per_coefficient(sh.clamped_cosine_bands(ENGINE_ORDER)) / pi)[:, None]
        return unity.T.copy()

    @classmethod
    def from_unity(cls, coefficients, order=ENGINE_ORDER, mirror="x"):
        """From a Unity ``SphericalHarmonicsL2`` as (3, 9) ``[channel, coefficient]``."""
        c = np.asarray(coefficients, dtype=np.float64)
        if c.shape != (3, 9):
            raise LightingError("coefficients", f"Unity SphericalHarmonicsL2 is (3, 9), got {c.shape}")
        scale = _L2_CONSTANTS * _per_coefficient(sh.clamped_cosine_bands(ENGINE_ORDER)) / pi
        return cls(c.T / scale[:, None] * _mirror_signs(mirror)[:, None]).with_order(order)


def rgb_triplets(value, field):
    """``value`` as an (N, 3) float array of finite numbers, or a LightingError naming
    ``field[i]`` (shared with the file loaders, whose JSON has the same shape)."""
    if not isinstance(value, list) or not value:
        raise LightingError(field, "must be a non-empty array of [r, g, b] triplets")
    for i, rgb in enumerate(value):
        if (not isinstance(rgb, list) or len(rgb) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in rgb)):
            raise LightingError(f"{field}[{i}]", f"must be 3 numbers [r, g, b], got {str(rgb)[:60]}")
        if not all(np.isfinite(rgb)):
            raise LightingError(f"{field}[{i}]", "must be finite")
    return np.array(value, dtype=np.float64)


def _per_coefficient(per_band):
    """A per-band array repeated over each band's 2l + 1 coefficients."""
    return np.repeat(np.asarray(per_band, dtype=np.float64), 2 * np.arange(len(per_band)) + 1)


def _mirror_signs(axis):
    """±1 per coefficient k < 9 for a mirror that negates ``axis``: −1 where the
    polynomial is odd in it."""
    if axis not in ("x", "y", "z"):
        raise LightingError("mirror", f"must be 'x', 'y' or 'z', got {axis!r}")
    return np.array([-1.0 if p.count(axis) % 2 else 1.0 for p in _L2_POLYNOMIALS])


# -- equirectangular projection ------------------------------------------------------------

# From the image's own frame (pole z' = +y up, azimuth φ' = −φ) to the world: ω = R·d'.
_EQUIRECT_FRAME = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])


def _row_integrals(height, order):
    """∫ Θ_l|m|(θ) sin θ dθ over each row, with Θ the θ part of Y_lm (its value at φ' = 0
    for m ≥ 0): (H, order²), Gauss–Legendre in θ with order + 6 nodes per row."""
    nodes, weights = np.polynomial.legendre.leggauss(order + 6)
    edges = np.linspace(0.0, pi, height + 1)
    half = np.diff(edges)[:, None] / 2
    theta = (edges[:-1, None] + half * (nodes + 1)).ravel()  # (H·G,)
    w = (half * weights).ravel() * np.sin(theta)
    at_zero_azimuth = sh.sh_basis(np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1), order)
    theta_part = at_zero_azimuth[:, _positive_m_index(order)]  # Y_l|m| at φ' = 0 for every k
    return (w[:, None] * theta_part).reshape(height, -1, order * order).sum(axis=1)


def _column_integrals(width, order):
    """∫ cos mφ' (m > 0), sin |m|φ' (m < 0) or 1 (m = 0) over each column: (W, order²).
    Column j spans φ' ∈ [π − 2π (j+1)/W, π − 2π j/W]."""
    lo = pi - 2 * pi * (np.arange(width) + 1) / width
    hi = lo + 2 * pi / width
    m = np.concatenate([np.arange(-l, l + 1) for l in range(order)])
    a = np.maximum(np.abs(m), 1)
    cos_part = (np.sin(a * hi[:, None]) - np.sin(a * lo[:, None])) / a
    sin_part = (np.cos(a * lo[:, None]) - np.cos(a * hi[:, None])) / a
    return np.where(m > 0, cos_part, np.where(m < 0, sin_part, (hi - lo)[:, None]))


def _positive_m_index(order):
    """For each k = (l, m), the index of (l, |m|)."""
    return np.array([l * l + l + abs(m) for l in range(order) for m in range(-l, l + 1)])


# -- presets ------------------------------------------------------------------------------


def _sphere_quadrature(nodes=48, azimuths=96):
    """Directions and weights: Gauss–Legendre in y on each hemisphere (so a step at the
    horizon costs no accuracy) times uniform azimuths."""
    t, w = np.polynomial.legendre.leggauss(nodes)
    y = np.concatenate([(t - 1) / 2, (t + 1) / 2])
    wy = np.concatenate([w, w]) / 2
    phi = (np.arange(azimuths) + 0.5) * 2 * pi / azimuths
    yy, pp = np.meshgrid(y, phi, indexing="ij")
    r = np.sqrt(1 - yy**2)
    d = np.stack([r * np.cos(pp), yy, r * np.sin(pp)], axis=-1).reshape(-1, 3)
    return d, np.repeat(wy, azimuths) * (2 * pi / azimuths)


def _project(radiance_of, order):
    """SH of an RGB radiance function of unit directions, (P, 3) → (P, 3)."""
    d, weights = _sphere_quadrature()
    return sh.sh_basis(d, order).T @ (weights[:, None] * radiance_of(d))


def _integral(function_of):
    """∫ f(ω) dω of an RGB function of unit directions."""
    d, weights = _sphere_quadrature()
    return weights @ function_of(d)


def _lobe(direction, rgb, order, sharpness):
    """A light of irradiance ``rgb`` (on a surface facing it) spread as a von Mises–
    Fisher lobe exp(κ (d·ω − 1)) around ``direction``: a sun with its aureole or a
    softbox, of angular radius about 1/√κ. Its SH are E·λ_l·Y_lm(d), with λ_l the
    lobe's Legendre moments (Funk–Hecke), by 1D Gauss–Legendre in cos γ."""
    mu, w = np.polynomial.legendre.leggauss(200)
    profile = np.exp(sharpness * (mu - 1))
    profile /= 2 * pi * (w @ profile)  # ∫ lobe dω = 1
    moments = np.array([2 * pi * (w @ (profile * np.polynomial.legendre.legval(mu, np.eye(order)[l])))
                        for l in range(order)])
    y = sh.sh_basis(_unit(direction, "direction"), order) * _per_coefficient(moments)
    return y[:, None] * np.asarray(rgb, dtype=np.float64)


def _unit(vector, field):
    v = np.asarray(vector, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise LightingError(field, f"must be a non-zero 3-vector, got {vector!r}")
    return v / np.linalg.norm(v)


SUN_COLOUR = np.array([1.0, 0.93, 0.82])  # ~5500 K, slightly warm
SKY_COLOUR = np.array([0.45, 0.62, 1.0])  # Rayleigh blue
GROUND_COLOUR = np.array([1.0, 0.86, 0.7])  # earth, scales a ground albedo
SUN_SHARPNESS = 30.0  # κ: sun and aureole, angular radius ~1/√κ = 10°
SOFTBOX_SHARPNESS = 20.0  # κ: a softbox, angular radius ~13°
SUN_LOBE_SHARPNESS = 12.0  # κ: the sun preset's broad sun, angular radius ~17°


def _sky(order, sun_direction=(0.45, 0.75, 0.5), ground_albedo=0.2, sun_strength=4.0, sun_sharpness=SUN_SHARPNESS):
    """Clear day: a sun whose irradiance, facing it, is 4× what the sky gives a
    horizontal surface when it stands high (about 100 klx against 25 klx) and dims
    through more air when low, a blue dome brighter towards the horizon, and a ground
    that reflects ``ground_albedo`` of what falls on it. A sun below the horizon is
    hidden by the ground."""
    sun_dir = _unit(sun_direction, "sun_direction")
    sky_horizontal = _integral(lambda d: _clear_dome(d) * np.maximum(d[:, 1:2], 0))
    sun_irradiance = sun_strength * sky_horizontal.mean() * _sun_transmittance(sun_dir[1]) * SUN_COLOUR
    ground = ground_albedo * GROUND_COLOUR * (sky_horizontal + sun_irradiance * max(sun_dir[1], 0.0)) / pi
    environment = _project(lambda d: np.where(d[:, 1:2] > 0, _clear_dome(d), ground), order)
    return environment + _lobe(sun_dir, sun_irradiance, order, sun_sharpness)


def _clear_dome(d):
    """Clear-sky radiance above the horizon: blue, 2.5× brighter at the horizon than at
    the zenith (a simple stand-in for the haze near the horizon)."""
    return SKY_COLOUR * (1.0 + 1.5 * (1 - np.abs(d[:, 1:2])))


def _sun_transmittance(sin_elevation):
    """Direct sunlight at this elevation relative to the zenith sun: Meinel's 0.7^(AM^0.678)
    with the Kasten–Young air mass AM; 0 below the horizon."""
    if sin_elevation < 0:
        return 0.0
    degrees = np.degrees(np.arcsin(sin_elevation))
    air_mass = 1 / (sin_elevation + 0.50572 * (degrees + 6.07995) ** -1.6364)
    return 0.7 ** (air_mass**0.678) / 0.7


def _studio(order):
    """Three-point lighting for a character facing +z, seen by a camera on +z: a warm
    key high on camera left, a cool fill at half its strength low on camera right, a rim
    from behind, over a dim grey backdrop (bounce light) that keeps the radiance positive."""
    key = _lobe((-1.0, 1.1, 1.0), [1.0, 0.95, 0.88], order, SOFTBOX_SHARPNESS)
    fill = _lobe((1.0, 0.25, 0.9), [0.45, 0.48, 0.55], order, SOFTBOX_SHARPNESS)
    rim = _lobe((0.4, 0.9, -1.0), [0.8, 0.8, 0.8], order, SOFTBOX_SHARPNESS)
    backdrop = np.zeros((order * order, 3))
    backdrop[0] = 0.07 * sqrt(4 * pi)  # uniform radiance 0.07
    return key + fill + rim + backdrop


def _overcast(order, ground_albedo=0.2):
    """CIE standard overcast sky, L(θ) = Lz (1 + 2 cos θ) / 3 from the zenith, over the
    upper hemisphere, and a ground lit by it (radiance albedo · E / π, E = 7π Lz / 9)."""
    zenith = np.array([1.0, 1.0, 1.0])
    ground = ground_albedo * GROUND_COLOUR * zenith * 7 / 9
    return _project(lambda d: np.where(d[:, 1:2] > 0, zenith * (1 + 2 * d[:, 1:2]) / 3, ground), order)


def _sun(order, sun_direction=(0.25, 1.0, -0.25), ground_albedo=0.2):
    """The clear day of :func:`_sky` for showing self-shadowing: its sun high and a
    little behind a character facing +z (so a camera in front sees the side the body
    shades, lit by the dim blue sky), 16× the sky on a horizontal surface instead of 4×.
    Its lobe is wider than the sky's sun (κ = 12, about 17° across), which keeps the
    windowed radiance non-negative at every order."""
    return _sky(order, sun_direction, ground_albedo, sun_strength=16.0, sun_sharpness=SUN_LOBE_SHARPNESS)


_PRESET_BUILDERS = {"sky": _sky, "studio": _studio, "overcast": _overcast, "sun": _sun}
