"""Spherical harmonics: the convention, against scipy's complex SH and exact quadrature."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artprt.runtime.sh import (MAX_ORDER, check_order, clamped_cosine, clamped_cosine_bands,
                               light_rotations, rotate_sh, sh_basis, sh_rotation,
                               zyz_angles)
from sh_reference import scipy_real_sh


def unit_vectors(count, seed=0):
    d = np.random.default_rng(seed).normal(size=(count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def sphere_quadrature(degree):
    """Gauss–Legendre in z × uniform in φ: exact for polynomials up to ``degree``."""
    z, wz = np.polynomial.legendre.leggauss(degree // 2 + 1)
    phi = np.arange(degree + 1) * 2 * np.pi / (degree + 1)
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - zz**2)
    points = np.stack([r * np.cos(pp), r * np.sin(pp), zz], axis=-1).reshape(-1, 3)
    weights = np.repeat(wz, len(phi)) * (2 * np.pi / len(phi))
    return points, weights


@pytest.mark.parametrize("order", range(1, MAX_ORDER + 1))
def test_basis_matches_scipy_without_condon_shortley(order):
    d = unit_vectors(500, seed=order)
    np.testing.assert_allclose(sh_basis(d, order), scipy_real_sh(d, order), atol=1e-12)


def test_low_bands_are_the_three_js_polynomials():
    d = unit_vectors(50)
    x, y, z = d.T
    expected = np.stack([np.full_like(x, 0.282095), 0.488603 * y, 0.488603 * z, 0.488603 * x,
                         1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3 * z * z - 1),
                         1.092548 * x * z, 0.546274 * (x * x - y * y)], axis=-1)
    np.testing.assert_allclose(sh_basis(d, 3), expected, atol=2e-6)


def test_basis_is_orthonormal_and_keeps_shape_and_dtype():
    points, weights = sphere_quadrature(2 * MAX_ORDER)
    y = sh_basis(points, MAX_ORDER)
    np.testing.assert_allclose((y * weights[:, None]).T @ y, np.eye(MAX_ORDER**2), atol=1e-12)
    grid = unit_vectors(12).reshape(3, 4, 3).astype(np.float32)
    assert sh_basis(grid, 4).shape == (3, 4, 16) and sh_basis(grid, 4).dtype == np.float32


def test_order_is_checked():
    for bad in (0, 9, 2.5):
        with pytest.raises(ValueError, match="SH order"):
            check_order(bad)


def test_clamped_cosine_is_the_analytic_lobe():
    np.testing.assert_allclose(clamped_cosine_bands(5), [np.pi, 2 * np.pi / 3, np.pi / 4, 0, -np.pi / 24])
    # ∫ max(0, n·ω) Y(ω) dω over the upper hemisphere, exact by Gauss–Legendre in z ∈ [0, 1]
    z, wz = np.polynomial.legendre.leggauss(40)
    z, wz = (z + 1) / 2, wz / 2
    phi = np.arange(64) * 2 * np.pi / 64
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - zz**2)
    points = np.stack([r * np.cos(pp), r * np.sin(pp), zz], axis=-1).reshape(-1, 3)
    weights = np.repeat(wz, len(phi)) * (2 * np.pi / len(phi)) * points[:, 2]
    lobe_up = weights @ sh_basis(points, MAX_ORDER)
    np.testing.assert_allclose(lobe_up, clamped_cosine(np.array([0.0, 0, 1]), MAX_ORDER), atol=1e-12)
    # any other normal is the same lobe turned
    normal = np.array([0.48, -0.6, 0.64])
    turn = Rotation.align_vectors([normal], [[0, 0, 1]])[0].as_matrix()
    np.testing.assert_allclose(sh_rotation(turn, MAX_ORDER) @ lobe_up,
                               clamped_cosine(normal, MAX_ORDER), atol=1e-12)


@pytest.mark.parametrize("order", [2, 4, MAX_ORDER])
def test_rotation_matches_reprojection(order):
    rng = np.random.default_rng(order)
    c = rng.normal(size=order * order)
    turn = Rotation.random(random_state=order).as_matrix()
    points, weights = sphere_quadrature(2 * order)
    turned_values = sh_basis(points @ turn, order) @ c  # f(Rᵀω), ω as rows
    reprojected = (weights * turned_values) @ sh_basis(points, order)
    np.testing.assert_allclose(sh_rotation(turn, order) @ c, reprojected, atol=1e-12)


def test_rotation_is_a_representation():
    a, b = Rotation.random(2, random_state=3).as_matrix()
    da, db, dab = sh_rotation(a, 5), sh_rotation(b, 5), sh_rotation(a @ b, 5)
    np.testing.assert_allclose(da @ db, dab, atol=1e-12)
    np.testing.assert_allclose(da @ da.T, np.eye(25), atol=1e-12)
    off_band = np.ones((25, 25), bool)
    for l in range(5):
        off_band[l * l:(l + 1) ** 2, l * l:(l + 1) ** 2] = False
    assert np.abs(da[off_band]).max() < 1e-12


def test_batched_rotation_equals_one_at_a_time():
    turns = Rotation.random(6, random_state=4).as_matrix()
    c = np.random.default_rng(5).normal(size=(6, 16))
    batched = rotate_sh(c, turns, 4)
    for i in range(6):
        np.testing.assert_allclose(batched[i], sh_rotation(turns[i], 4) @ c[i], atol=1e-12)
    np.testing.assert_allclose(rotate_sh(c, turns[0], 4), c @ sh_rotation(turns[0], 4).T, atol=1e-12)


@pytest.mark.parametrize("turn", [Rotation.from_euler("z", 0.7), Rotation.from_euler("zyz", [0.3, np.pi, 0.2]),
                                  Rotation.from_euler("zyz", [0.3, 1e-12, 0.2]), Rotation.identity()])
def test_rotation_on_the_poles_of_the_euler_angles(turn):
    """β = 0 or π, where only α ± γ is defined, still gives the exact rotation."""
    r = turn.as_matrix()
    alpha, beta, gamma = zyz_angles(r)
    rebuilt = Rotation.from_euler("ZYZ", [alpha, beta, gamma]).as_matrix()
    np.testing.assert_allclose(rebuilt, r, atol=1e-9)
    c = np.random.default_rng(7).normal(size=36)
    points, weights = sphere_quadrature(12)
    reprojected = (weights * (sh_basis(points @ r, 6) @ c)) @ sh_basis(points, 6)
    np.testing.assert_allclose(sh_rotation(r, 6) @ c, reprojected, atol=1e-9)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_batched_light_rotations_match_one_at_a_time(order):
    """The runtime turns one light into every joint's frame at once: polynomial up to
    order 4, Z-Y-Z products above; both equal sh_rotation, the poles included."""
    turns = np.concatenate([Rotation.random(30, random_state=order).as_matrix(),
                            [np.eye(3), np.diag([-1.0, -1.0, 1.0]), np.diag([1.0, -1.0, -1.0])]])
    light = np.random.default_rng(order).normal(size=(order * order, 3))
    rotation = light_rotations(order, len(turns))
    assert (type(rotation).__name__ == "_PolynomialRotations") == (order <= 4)
    out = np.empty((len(turns), order * order, 3))
    rotation.rotate(light, turns, out)
    for turn, turned in zip(turns, out):
        np.testing.assert_allclose(turned, sh_rotation(turn, order) @ light, atol=1e-10)
