"""SH lighting: projection, orientation, irradiance, rotation, windowing, engine
conversions, JSON and the file loaders."""

import json
import subprocess
import sys
from math import pi, sqrt

import imagecodecs
import numpy as np
import OpenEXR
import pytest
from scipy.spatial.transform import Rotation

from artprt.exporter.gltf_document import GltfError
from artprt.exporter.light_sources import LightSourceError, load_light_source
from artprt.format.metadata import SH_CONVENTION
from artprt.runtime import sh
from artprt.runtime.lighting import PRESETS, Lighting, LightingError

BANDS_A = np.array([pi, 2 * pi / 3, 2 * pi / 3, 2 * pi / 3] + [pi / 4] * 5)  # A_l per k < 9


def unit_vectors(count, seed=0):
    d = np.random.default_rng(seed).normal(size=(count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def random_lighting(order, seed=0):
    return Lighting(np.random.default_rng(seed).normal(size=(order * order, 3)))


def delta_light(direction, order, irradiance=1.0):
    """A distant light of the given irradiance from ``direction``: E·Y_k(d)."""
    d = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    return Lighting(irradiance * np.repeat(sh.sh_basis(d, order)[:, None], 3, axis=1))


def sphere_quadrature(nodes=200, azimuths=400):
    """Gauss–Legendre in z × uniform φ over the sphere, written here from scratch."""
    z, wz = np.polynomial.legendre.leggauss(nodes)
    phi = (np.arange(azimuths) + 0.5) * 2 * pi / azimuths
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - zz**2)
    points = np.stack([r * np.cos(pp), r * np.sin(pp), zz], axis=-1).reshape(-1, 3)
    return points, np.repeat(wz, azimuths) * (2 * pi / azimuths)


def pixel_direction(row, column, height, width):
    """The documented equirect convention, written out: θ from +y, φ from −z towards +x."""
    theta = pi * (row + 0.5) / height
    phi = 2 * pi * (column + 0.5) / width - pi
    return np.array([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)])


def row_solid_angle(row, height, width):
    return (np.cos(pi * row / height) - np.cos(pi * (row + 1) / height)) * 2 * pi / width


# -- the Lighting object ------------------------------------------------------------------


def test_constructor_checks_shape_order_and_finiteness():
    assert Lighting(np.zeros((16, 3))).order == 4
    for bad in (np.zeros((15, 3)), np.zeros((16, 4)), np.zeros(16), np.zeros((81, 3)), np.zeros((0, 3))):
        with pytest.raises(ValueError, match="coefficients: must have shape"):
            Lighting(bad)
    with pytest.raises(ValueError, match="finite"):
        Lighting(np.full((4, 3), np.nan))
    light = random_lighting(2)
    with pytest.raises(ValueError):
        light.coefficients[0, 0] = 1.0  # read-only: a Lighting never changes under its users


def test_with_order_truncates_and_pads():
    light = random_lighting(4)
    np.testing.assert_array_equal(light.with_order(2).coefficients, light.coefficients[:4])
    padded = light.with_order(6).coefficients
    np.testing.assert_array_equal(padded[:16], light.coefficients)
    assert not padded[16:].any()


def test_sum_and_scale():
    a, b = random_lighting(2, seed=1), random_lighting(3, seed=2)
    np.testing.assert_allclose((a + b).coefficients, a.with_order(3).coefficients + b.coefficients)
    np.testing.assert_allclose((2 * a).coefficients, 2 * a.coefficients)
    np.testing.assert_allclose((a * [1, 0, 2]).coefficients[:, 1], 0)


# -- equirectangular projection ------------------------------------------------------------


def test_constant_image_projects_to_l00_only():
    colour = np.array([0.5, 2.0, 3.0])
    light = Lighting.from_equirect(np.broadcast_to(colour, (37, 80, 3)), order=5)
    np.testing.assert_allclose(light.coefficients[0], colour * sqrt(4 * pi), rtol=1e-12)
    np.testing.assert_allclose(light.coefficients[1:], 0, atol=1e-12)


@pytest.mark.parametrize("rows, columns, direction", [
    ((89, 91), (179, 181), (0, 0, -1)),  # centre of the image looks along −z
    ((89, 91), (269, 271), (1, 0, 0)),   # three quarters across: +x
    ((89, 91), (89, 91), (-1, 0, 0)),    # a quarter across: −x
    ((89, 91), (0, 1), (0, 0, 1)),       # left edge: +z (with the right edge below)
    ((0, 1), (0, 360), (0, 1, 0)),       # top row: +y
    ((179, 180), (0, 360), (0, -1, 0)),  # bottom row: −y
])
def test_bright_spot_projects_to_the_sh_of_its_direction(rows, columns, direction):
    """A small patch centred on a known direction (of a 180 × 360 image) projects to
    ΔΩ·Y(d), to second order in the patch size: the orientation convention."""
    height, width, order = 180, 360, 4
    image = np.zeros((height, width, 3))
    image[rows[0]:rows[1], columns[0]:columns[1]] = [1.0, 2.0, 3.0]
    if columns == (0, 1):
        image[rows[0]:rows[1], width - 1] = [1.0, 2.0, 3.0]
    solid_angle = sum(row_solid_angle(r, height, width) for r in range(*rows)) * np.count_nonzero(image[rows[0], :, 0])
    light = Lighting.from_equirect(image, order)
    expected = sh.sh_basis(np.array(direction, dtype=np.float64), order)
    np.testing.assert_allclose(light.coefficients / (solid_angle * np.array([1.0, 2.0, 3.0])),
                               np.repeat(expected[:, None], 3, axis=1), atol=3e-3)


def test_single_pixel_matches_supersampled_integral():
    height, width, order = 24, 48, 6
    row, column = 5, 31
    image = np.zeros((height, width, 3))
    image[row, column] = 1.0
    light = Lighting.from_equirect(image, order)
    n = 120  # midpoint supersampling: its own error is ~1e-6 of the value
    theta = pi * (row + (np.arange(n) + 0.5) / n) / height
    phi = 2 * pi * (column + (np.arange(n) + 0.5) / n) / width - pi
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(pp) * np.sin(tt), np.cos(tt), -np.cos(pp) * np.sin(tt)], axis=-1).reshape(-1, 3)
    weights = (np.sin(tt) * (pi / height / n) * (2 * pi / width / n)).ravel()
    np.testing.assert_allclose(light.coefficients[:, 0], weights @ sh.sh_basis(d, order), atol=2e-8)
    centre = pixel_direction(row, column, height, width)
    np.testing.assert_allclose(light.coefficients[:, 0] / row_solid_angle(row, height, width),
                               sh.sh_basis(centre, order), atol=0.02)


def test_equirect_input_is_checked():
    with pytest.raises(ValueError, match=r"image: must have shape \(H, W, 3\)"):
        Lighting.from_equirect(np.zeros((4, 8)), 3)
    with pytest.raises(ValueError, match="image: must be finite"):
        Lighting.from_equirect(np.full((4, 8, 3), np.inf), 3)


# -- irradiance -----------------------------------------------------------------------------


@pytest.mark.parametrize("order", [1, 3, 5, 8])
def test_irradiance_matches_brute_force_integration(order):
    light = random_lighting(order, seed=order)
    normals = unit_vectors(6, seed=order)
    points, weights = sphere_quadrature()
    radiance = light.radiance(points)
    brute = np.stack([(weights * np.maximum(points @ n, 0)) @ radiance for n in normals])
    np.testing.assert_allclose(light.irradiance(normals), brute, atol=2e-4 * np.abs(brute).max())


def test_radiance_and_irradiance_keep_batch_shape():
    light = random_lighting(3)
    grid = unit_vectors(12).reshape(3, 4, 3)
    assert light.radiance(grid).shape == (3, 4, 3) and light.irradiance(grid).shape == (3, 4, 3)


def test_from_irradiance_inverts_the_cosine_convolution():
    light = random_lighting(3, seed=4)
    e = light.coefficients * BANDS_A[:, None]
    back = Lighting.from_irradiance(e)
    np.testing.assert_allclose(back.coefficients, light.coefficients, rtol=1e-12)
    normals = unit_vectors(20, seed=5)
    np.testing.assert_allclose(back.irradiance(normals), sh.sh_basis(normals, 3) @ e, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Lighting.from_irradiance(e[:4]).coefficients, light.coefficients[:4])
    with pytest.raises(ValueError, match=r"\(9, 3\)"):
        Lighting.from_irradiance(np.zeros((16, 3)))  # A_3 = 0: band 3 is not in E


# -- rotation and windowing ---------------------------------------------------------------------


def test_rotated_evaluates_radiance_at_rotated_directions():
    light = random_lighting(5, seed=6)
    r = Rotation.from_euler("zyx", [0.3, -1.1, 2.0]).as_matrix()
    omega = unit_vectors(50, seed=7)
    np.testing.assert_allclose(light.rotated(r).radiance(omega), light.radiance(omega @ r), atol=1e-10)


def test_rotated_about_y_turns_z_towards_x():
    light = delta_light([0, 0, 1], 4).rotated_about_y(pi / 2)
    np.testing.assert_allclose(light.coefficients, delta_light([1, 0, 0], 4).coefficients, atol=1e-12)


def test_rotation_must_be_proper():
    light = random_lighting(2)
    with pytest.raises(ValueError, match="rotation: must be a proper rotation"):
        light.rotated(np.diag([-1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="rotation: must be a finite 3 × 3"):
        light.rotated(np.eye(4))


@pytest.mark.parametrize("kind", ["hanning", "lanczos"])
def test_windowing_shrinks_the_negative_lobes_of_a_delta_and_keeps_l00(kind):
    dense = unit_vectors(20000, seed=8)
    for order in (3, 4, 6, 8):
        light = delta_light([0.2, 0.9, -0.3], order)
        smooth = light.windowed(kind)
        assert smooth.radiance(dense).min() > 0.5 * light.radiance(dense).min()
        np.testing.assert_array_equal(smooth.coefficients[0], light.coefficients[0])
    narrow = delta_light([0, 1, 0], 4).windowed(width=2)
    assert not narrow.coefficients[4:].any()  # bands from l = width on are zero
    with pytest.raises(ValueError, match="kind: unknown window"):
        light.windowed("gauss")
    with pytest.raises(ValueError, match="width: must be a positive number"):
        light.windowed(width=0)


# -- presets ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESETS)
def test_presets_are_non_negative_at_every_order(name):
    dense = unit_vectors(20000, seed=9)
    for order in range(1, sh.MAX_ORDER + 1):
        light = Lighting.preset(name, order=order)
        assert light.order == order
        assert light.radiance(dense).min() >= 0, (name, order)


@pytest.mark.parametrize("sun", [(0, 1, 0), (1, 0.05, 0), (1, 0.176, 0), (-0.3, 0.4, -1), (0.2, -0.3, 1)])
def test_sky_is_non_negative_for_any_sun(sun):
    dense = unit_vectors(20000, seed=10)
    for order in (2, 4, 8):
        assert Lighting.preset("sky", order=order, sun_direction=sun).radiance(dense).min() >= 0


def test_presets_have_comparable_brightness_and_their_sun_where_asked():
    dense = unit_vectors(20000, seed=11)
    peak, mean = [], []
    for name in PRESETS:
        shade = Lighting.preset(name).irradiance(dense).max(axis=-1) / pi  # white Lambertian, brightest channel
        peak.append(shade.max())
        mean.append(shade.mean())
    np.testing.assert_allclose(peak, 1.0, atol=0.01)
    assert max(mean) < 2 * min(mean)
    sun = np.array([0.6, 0.5, -0.6]) / np.linalg.norm([0.6, 0.5, -0.6])
    sky = Lighting.preset("sky", sun_direction=sun)
    brightest = dense[np.argmax(sky.radiance(dense).sum(axis=-1))]
    assert brightest @ sun > 0.97


def test_overcast_is_brighter_at_the_zenith_than_the_horizon_and_the_ground():
    light = Lighting.preset("overcast", order=8)
    zenith, horizon, ground = light.radiance(np.array([[0, 1, 0], [1, 0.15, 0], [0, -1, 0]])).mean(axis=-1)
    assert zenith > horizon > ground > 0
    assert 1.5 < zenith / horizon < 3.5  # CIE: (1 + 2) / (1 + 2 · 0.15) = 2.3 before smoothing


def test_preset_arguments_are_checked():
    with pytest.raises(ValueError, match="preset: unknown preset 'noon'"):
        Lighting.preset("noon")
    with pytest.raises(ValueError, match="sun_direction: must be a non-zero 3-vector"):
        Lighting.preset("sky", sun_direction=(0, 0, 0))
    with pytest.raises(TypeError):
        Lighting.preset("studio", sun_direction=(0, 1, 0))


# -- JSON ------------------------------------------------------------------------------------


def test_json_round_trip():
    light = random_lighting(4, seed=12)
    doc = json.loads(light.to_json())
    assert doc["order"] == 4 and doc["convention"] == SH_CONVENTION and doc["frame"] == "world, glTF (+y up)"
    np.testing.assert_array_equal(Lighting.from_json(light.to_json()).coefficients, light.coefficients)
    np.testing.assert_array_equal(Lighting.from_dict(light.to_dict()).coefficients, light.coefficients)


@pytest.mark.parametrize("change, message", [
    ({"order": 9}, "order: must be an integer from 1 to 8"),
    ({"order": "2"}, "order: must be an integer"),
    ({"convention": "real, Condon-Shortley"}, "convention: must be 'real orthonormal"),
    ({"frame": "unity"}, "frame: must be 'world, glTF"),
    ({"coefficients": [[1, 2, 3]] * 3}, "coefficients: order 2 needs 4 RGB triplets, got 3"),
    ({"coefficients": [[1, 2, 3], [1, 2], [0, 0, 0], [0, 0, 0]]}, r"coefficients\[1\]: must be 3 numbers"),
    ({"coefficients": [[1, 2, 3], [1, 2, "x"], [0, 0, 0], [0, 0, 0]]}, r"coefficients\[1\]: must be 3 numbers"),
    ({"coefficients": [[1, 2, 3], [0, 0, 0], [0, float("nan"), 0], [0, 0, 0]]}, r"coefficients\[2\]: must be finite"),
    ({"coefficients": None}, "coefficients: must be a non-empty array"),
])
def test_bad_json_names_the_field(change, message):
    doc = random_lighting(2).to_dict() | change
    with pytest.raises(LightingError, match=message):
        Lighting.from_json(json.dumps(doc))


def test_json_that_is_not_a_lighting_object():
    with pytest.raises(ValueError, match="not valid JSON"):
        Lighting.from_json("{order: 2")
    with pytest.raises(ValueError, match="must be a JSON object"):
        Lighting.from_json("[1, 2]")
    with pytest.raises(ValueError, match="coefficients: is required"):
        Lighting.from_json('{"order": 1}')


# -- three.js and Unity ------------------------------------------------------------------------------


def test_threejs_round_trip_truncates_and_pads():
    light = random_lighting(4, seed=13)
    three = light.to_threejs()
    assert three.shape == (9, 3)
    np.testing.assert_array_equal(three, light.coefficients[:9])
    np.testing.assert_array_equal(Lighting.from_threejs(three.ravel()).coefficients, light.coefficients[:9])
    padded = Lighting.from_threejs(three, order=4).coefficients
    np.testing.assert_array_equal(padded[:9], three)
    assert not padded[9:].any()
    with pytest.raises(ValueError, match="9 RGB coefficients"):
        Lighting.from_threejs(np.zeros((4, 3)))


def test_threejs_hand_checked_directional_light_along_x():
    """What three.js's LightProbeGenerator would sum for all light from +x (getBasisAt at
    +x), and its getIrradianceAt's own constants reproduce our irradiance."""
    three = delta_light([1, 0, 0], 3).to_threejs()[:, 0]
    np.testing.assert_allclose(three, [0.282095, 0, 0, 0.488603, 0, 0, -0.315392, 0, 0.546274], atol=1e-6)
    light = random_lighting(3, seed=14)
    c = light.to_threejs()
    for x, y, z in unit_vectors(10, seed=15):
        three_irradiance = (c[0] * 0.886227 + 2 * 0.511664 * (c[1] * y + c[2] * z + c[3] * x)
                            + 2 * 0.429043 * (c[4] * x * y + c[5] * y * z + c[7] * x * z)
                            + c[6] * (0.743125 * z * z - 0.247708) + c[8] * 0.429043 * (x * x - y * y))
        np.testing.assert_allclose(light.irradiance(np.array([x, y, z])), three_irradiance, rtol=2e-5, atol=1e-5)


def shade_sh9(unity, normal):
    """Unity's ShadeSH9 with unity_SHA/B/C packed from SphericalHarmonicsL2 as Unity does."""
    x, y, z = normal
    c = unity.T  # (9, 3)
    return (c[0] - c[6] + c[3] * x + c[1] * y + c[2] * z
            + c[4] * x * y + c[5] * y * z + 3 * c[6] * z * z + c[7] * x * z + c[8] * (x * x - y * y))


@pytest.mark.parametrize("mirror", ["x", "z"])
def test_unity_round_trip_and_shade_sh9_gives_irradiance_over_pi(mirror):
    light = random_lighting(4, seed=16)
    unity = light.to_unity(mirror=mirror)
    assert unity.shape == (3, 9)
    np.testing.assert_allclose(Lighting.from_unity(unity, mirror=mirror).coefficients, light.coefficients[:9],
                               rtol=1e-12, atol=1e-14)
    flip = np.array([-1.0 if axis == mirror else 1.0 for axis in "xyz"])
    for n in unit_vectors(10, seed=17):
        np.testing.assert_allclose(shade_sh9(unity, n * flip), light.with_order(3).irradiance(n) / pi, atol=1e-12)
    assert not Lighting.from_unity(unity, order=5).coefficients[9:].any()


def test_unity_hand_checked_values():
    """A white glTF light from +x of irradiance π (Unity intensity 1) comes from −x in
    Unity: c0 = 1/4, c3 = −1/2, c6 = −5/64, c8 = 15/64 (Y-constant² · A_l); and uniform
    radiance c is AddAmbientLight(c): c0 = c."""
    unity = delta_light([1, 0, 0], 3, irradiance=pi).to_unity()
    np.testing.assert_allclose(unity, np.tile([0.25, 0, 0, -0.5, 0, 0, -5 / 64, 0, 15 / 64], (3, 1)), atol=1e-12)
    ambient = Lighting(np.array([[0.2, 0.4, 0.6]]) * sqrt(4 * pi)).to_unity()
    np.testing.assert_allclose(ambient[:, 0], [0.2, 0.4, 0.6])
    assert not ambient[:, 1:].any()
    with pytest.raises(ValueError, match=r"\(3, 9\)"):
        Lighting.from_unity(np.zeros((9, 3)))
    with pytest.raises(ValueError, match="mirror: must be"):
        delta_light([1, 0, 0], 3).to_unity(mirror="w")


def test_the_runtime_and_its_light_files_stay_lean(tmp_path):
    """The runtime's public surface loads a character and a JSON light with none of the
    offline side's libraries, the image codecs or moderngl."""
    light = tmp_path / "light.json"
    light.write_text(json.dumps(Lighting.preset("studio").to_dict()))
    code = ("import sys, artprt.runtime as r; r.load_lighting(sys.argv[1]); "
            "print(sorted(m for m in ('scipy', 'imagecodecs', 'OpenEXR', 'trimesh', 'pygltflib', 'moderngl', "
            "'artprt.exporter', 'artprt.preview') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code, str(light)], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


# -- files -------------------------------------------------------------------------------------


def synthetic_equirect(height=32, width=64):
    image = np.full((height, width, 3), [0.2, 0.3, 0.5], dtype=np.float32)
    image[6:9, 40:44] = [8.0, 6.0, 4.0]
    return image


def test_load_hdr(tmp_path):
    image = synthetic_equirect()
    path = tmp_path / "sky.hdr"
    path.write_bytes(imagecodecs.rgbe_encode(image))
    light = load_light_source(path, order=4)
    expected = Lighting.from_equirect(image, 4).coefficients
    np.testing.assert_allclose(light.coefficients, expected, atol=0.01 * np.abs(expected).max())  # RGBE: 8-bit mantissa
    path.write_bytes(b"#?RADIANCE\nnot an image")
    with pytest.raises(LightSourceError, match=r"sky\.hdr: not a readable Radiance \.hdr image"):
        load_light_source(path)


def test_load_exr(tmp_path):
    image = synthetic_equirect()
    path = tmp_path / "sky.exr"
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"RGB": image}) as f:
        f.write(str(path))
    np.testing.assert_allclose(load_light_source(str(path), order=3).coefficients,
                               Lighting.from_equirect(image, 3).coefficients, rtol=1e-12)
    depth = tmp_path / "depth.exr"
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Z": image[..., 0]}) as f:
        f.write(str(depth))
    with pytest.raises(LightSourceError, match=r"depth\.exr: channels: needs R, G and B \(or Y\); has Z"):
        load_light_source(depth)
    path.write_bytes(b"not an exr")
    with pytest.raises(LightSourceError, match=r"sky\.exr: not a readable OpenEXR image"):
        load_light_source(path)


def test_load_json_forms(tmp_path):
    light = random_lighting(3, seed=18)
    full = tmp_path / "light.json"
    full.write_text(light.to_json())
    np.testing.assert_array_equal(load_light_source(full, order=3).coefficients, light.coefficients)
    assert load_light_source(full).order == 4  # padded to the order asked for
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps(light.coefficients[:4].tolist()))
    np.testing.assert_array_equal(load_light_source(plain, order=2).coefficients, light.coefficients[:4])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(light.to_dict() | {"order": 0}))
    with pytest.raises(LightSourceError, match=r"bad\.json: order: must be an integer"):
        load_light_source(bad)
    plain.write_text(json.dumps([[1, 2, 3], [4, 5, 6]]))
    with pytest.raises(LightSourceError, match=r"plain\.json: a plain array needs n² \[r, g, b\] triplets, got 2"):
        load_light_source(plain)
    plain.write_text(json.dumps([[1, 2, 3], [4, 5]]))
    with pytest.raises(LightSourceError, match=r"plain\.json: \[1\]: must be 3 numbers"):
        load_light_source(plain)
    plain.write_text("{")
    with pytest.raises(LightSourceError, match=r"plain\.json: not valid JSON"):
        load_light_source(plain)


def test_load_presets_and_unknown_specs(tmp_path):
    np.testing.assert_array_equal(load_light_source("studio", order=3).coefficients,
                                  Lighting.preset("studio", order=3).coefficients)
    with pytest.raises(LightSourceError, match="neither a preset"):
        load_light_source("sunset")
    with pytest.raises(LightSourceError, match=r"missing\.exr: cannot read file"):
        load_light_source(tmp_path / "missing.exr")
    with pytest.raises(LightSourceError, match="only a glTF file holds numbered lights"):
        load_light_source("x.json", light=1)


def write_ibl_gltf(path, lights, scene_light=None):
    doc = {"asset": {"version": "2.0"}, "extensionsUsed": ["EXT_lights_image_based"],
           "extensions": {"EXT_lights_image_based": {"lights": lights}}, "scenes": [{"nodes": []}], "scene": 0}
    if scene_light is not None:
        doc["scenes"][0]["extensions"] = {"EXT_lights_image_based": {"light": scene_light}}
    path.write_text(json.dumps(doc))
    return path


def ibl(light, **fields):
    irradiance = light.with_order(3).coefficients * BANDS_A[:, None]
    return {"irradianceCoefficients": irradiance.tolist(), "specularImageSize": 16, "specularImages": []} | fields


def test_load_gltf_image_based_light(tmp_path):
    first, second = random_lighting(3, seed=19), random_lighting(3, seed=20)
    quarter_turn = [0.0, sqrt(0.5), 0.0, sqrt(0.5)]  # 90° about +y
    lights = [ibl(first), ibl(second, intensity=2.0, rotation=quarter_turn)]
    path = write_ibl_gltf(tmp_path / "ibl.gltf", lights)
    np.testing.assert_allclose(load_light_source(path, order=3).coefficients, first.coefficients, rtol=1e-12)
    expected = (second * 2.0).rotated_about_y(pi / 2)
    np.testing.assert_allclose(load_light_source(f"{path}#1", order=3).coefficients, expected.coefficients, atol=1e-12)
    np.testing.assert_allclose(load_light_source(path, order=3, light=1).coefficients, expected.coefficients, atol=1e-12)
    by_scene = write_ibl_gltf(tmp_path / "scene.gltf", lights, scene_light=1)
    np.testing.assert_allclose(load_light_source(by_scene, order=3).coefficients, expected.coefficients, atol=1e-12)
    assert load_light_source(path).order == 4


@pytest.mark.parametrize("lights, message", [
    ([], r"extensions\.EXT_lights_image_based\.lights: has no lights"),
    ([{"specularImages": []}], r"lights\[0\]\.irradianceCoefficients: is required"),
    ([{"irradianceCoefficients": [[0, 0, 0]] * 8}], r"lights\[0\]\.irradianceCoefficients: must be an array of 9"),
    ([{"irradianceCoefficients": [[0, 0, 0]] * 4 + [[0, "a", 0]] + [[0, 0, 0]] * 4}],
     r"lights\[0\]\.irradianceCoefficients\[4\]: must be 3 numbers"),
    ([{"irradianceCoefficients": [[0, 0, 0]] * 9, "intensity": -1}], r"lights\[0\]\.intensity: must be a non-negative"),
    ([{"irradianceCoefficients": [[0, 0, 0]] * 9, "rotation": [0, 0, 0, 2]}], r"lights\[0\]\.rotation: must be a unit"),
    ([{"irradianceCoefficients": [[0, 0, 0]] * 9, "rotation": [0, 0, 1]}], r"lights\[0\]\.rotation: must be an array of 4"),
])
def test_bad_gltf_lights_name_the_json_path(tmp_path, lights, message):
    path = write_ibl_gltf(tmp_path / "bad.gltf", lights)
    with pytest.raises(GltfError, match=message) as caught:
        load_light_source(path)
    assert str(caught.value).startswith(f"{path}: extensions.EXT_lights_image_based.lights")


def test_gltf_without_the_extension_or_with_a_bad_index(tmp_path):
    path = tmp_path / "plain.gltf"
    path.write_text(json.dumps({"asset": {"version": "2.0"}}))
    with pytest.raises(GltfError, match=r"plain\.gltf: extensions\.EXT_lights_image_based: is missing"):
        load_light_source(path)
    one = write_ibl_gltf(tmp_path / "one.gltf", [ibl(random_lighting(3))])
    with pytest.raises(GltfError, match="has 1 lights; light 3 was asked for"):
        load_light_source(f"{one}#3")


def test_the_sun_preset_shines_from_high_and_a_little_behind_unless_told():
    """The demo's light: a character facing +z, lit from above its back, shows its shadows."""
    dense = unit_vectors(20000, seed=12)
    default = dense[np.argmax(Lighting.preset("sun").radiance(dense).sum(axis=-1))]
    assert default[1] > 0.8 and default[2] < 0
    sun = np.array([0.5, 0.6, 0.6]) / np.linalg.norm([0.5, 0.6, 0.6])
    brightest = dense[np.argmax(Lighting.preset("sun", sun_direction=sun).radiance(dense).sum(axis=-1))]
    assert brightest @ sun > 0.97
