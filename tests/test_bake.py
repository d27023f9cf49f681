"""The baker on scenes with analytic transfer, and its determinism, threads, cluster and cache."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.special import eval_legendre

from artprt.exporter import load_character
from artprt.exporter.bake import (BakeSettings, SampleTracer, bake, frame_angles, hemisphere_directions,
                                  tangent_bases, trace_sample)
from artprt.exporter.bake_cache import BakeCache, sample_key, settings_digest
from artprt.exporter.frames import ClipSpan, PoseSample, select_samples
from artprt.exporter.metrics import transfer_error
from artprt.runtime.sh import clamped_cosine, sh_basis, sh_rotation
from artprt.samples.sample_character import SAMPLE_PATH

UP = np.array([0.0, 0.0, 1.0])


def grid_plane(normal, size=2.0, cells=4):
    """A square of (cells + 1)² vertices through the origin, facing ``normal``."""
    t = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    t /= np.linalg.norm(t)
    b = np.cross(normal, t)
    g = np.linspace(-size / 2, size / 2, cells + 1)
    u, v = np.meshgrid(g, g, indexing="ij")
    positions = u.reshape(-1, 1) * t + v.reshape(-1, 1) * b
    k = np.arange(cells * cells)
    a = (k // cells) * (cells + 1) + k % cells
    triangles = np.concatenate([np.stack([a, a + 1, a + cells + 1], 1),
                                np.stack([a + 1, a + cells + 2, a + cells + 1], 1)])
    return positions, np.tile(normal, (len(positions), 1)), triangles


def merge(*parts):
    positions, normals, triangles, offset = [], [], [], 0
    for p, n, t in parts:
        positions.append(p)
        normals.append(n)
        triangles.append(np.asarray(t) + offset)
        offset += len(p)
    return np.concatenate(positions), np.concatenate(normals), np.concatenate(triangles)


def quad(corners, normal):
    return np.asarray(corners, float), np.tile(normal, (4, 1)), [[0, 1, 2], [0, 2, 3]]


def hemisphere_quadrature(phi_range=(0.0, 2 * np.pi), z_range=(0.0, 1.0), points=48):
    """Gauss–Legendre over a (z, φ) box of the sphere: directions and weights."""
    z, wz = np.polynomial.legendre.leggauss(points)
    p, wp = np.polynomial.legendre.leggauss(points)
    z = z_range[0] + (z + 1) / 2 * (z_range[1] - z_range[0])
    wz = wz / 2 * (z_range[1] - z_range[0])
    p = phi_range[0] + (p + 1) / 2 * (phi_range[1] - phi_range[0])
    wp = wp / 2 * (phi_range[1] - phi_range[0])
    zz, pp = np.meshgrid(z, p, indexing="ij")
    r = np.sqrt(1 - zz**2)
    d = np.stack([r * np.cos(pp), r * np.sin(pp), zz], -1).reshape(-1, 3)
    return d, np.outer(wz, wp).ravel()


@pytest.mark.parametrize("directions", ["shared", "rotated"])
@pytest.mark.parametrize("rays", [64, 256, 1024])
def test_open_plane_is_the_clamped_cosine_lobe(directions, rays):
    normal = np.array([0.36, 0.48, 0.8])
    positions, normals, triangles = grid_plane(normal)
    settings = BakeSettings(order=6, rays=rays, directions=directions)
    transfer = trace_sample(positions, normals, triangles, settings)
    # low discrepancy: an open vertex's error falls like 1/N, not 1/√N
    np.testing.assert_allclose(transfer, clamped_cosine(normals, 6), atol=8.0 / rays)


def test_vertices_inside_a_closed_box_see_nothing_and_its_corners_see_everything():
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
             [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    inner = np.array([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])
    inner_normal = np.tile(np.ones(3) / np.sqrt(3), (3, 1))
    positions, normals, triangles = merge(
        (corners, corners / np.sqrt(3), faces), (inner, inner_normal, [[0, 1, 2]]))
    transfer = trace_sample(positions, normals, triangles, BakeSettings(rays=256))
    assert np.all(transfer[8:] == 0)
    np.testing.assert_allclose(transfer[:8], clamped_cosine(normals[:8], 4), atol=4.0 / 256)


def test_bottom_of_a_deep_cylinder_sees_the_analytic_cone():
    radius, depth, sides = 0.25, 1.0, 256
    angle = np.arange(sides) * 2 * np.pi / sides
    ring = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(sides)], 1)
    positions = np.concatenate([[[0, 0, 0]], ring, ring + [0, 0, depth]])
    k, k1 = np.arange(sides), (np.arange(sides) + 1) % sides
    bottom = np.stack([np.zeros(sides, int), 1 + k, 1 + k1], 1)
    walls = np.concatenate([np.stack([1 + k, 1 + sides + k, 1 + k1], 1),
                            np.stack([1 + k1, 1 + sides + k, 1 + sides + k1], 1)])
    normals = np.concatenate([[UP], -ring / radius, -ring / radius])
    settings = BakeSettings(order=6, rays=1024)
    transfer = trace_sample(positions, normals, np.concatenate([bottom, walls]), settings)[0]
    # T_l0 = 2π K_l ∫_{cos α}^{1} z P_l(z) dz inside the cone of half-angle α; m ≠ 0 vanish
    cos_alpha = depth / np.hypot(depth, radius)
    z, w = np.polynomial.legendre.leggauss(30)
    z, w = cos_alpha + (z + 1) / 2 * (1 - cos_alpha), w / 2 * (1 - cos_alpha)
    expected = np.zeros(36)
    for l in range(6):
        expected[l * l + l] = 2 * np.pi * np.sqrt((2 * l + 1) / (4 * np.pi)) * np.sum(w * z * eval_legendre(l, z))
    assert expected[0] > 0.05  # the cone is a small part of the hemisphere: a real test
    np.testing.assert_allclose(transfer, expected, atol=2e-3)


@pytest.mark.parametrize("directions", ["shared", "rotated"])
@pytest.mark.parametrize("turn", [np.eye(3), Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix()])
def test_vertex_under_a_half_space_occluder_matches_the_analytic_value(directions, turn):
    h, far = 1.0, 2000.0
    ground = quad([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], UP)
    roof = quad([[0, -far, h], [far, -far, h], [far, far, h], [0, far, h]], -UP)
    centre = (np.zeros((1, 3)), UP[None], np.zeros((0, 3), int))
    positions, normals, triangles = merge(centre, ground, roof)
    settings = BakeSettings(order=5, rays=1024, directions=directions)
    # the whole scene turned by R: the transfer is the upright one turned by R
    transfer = trace_sample(positions @ turn.T, normals @ turn.T, triangles, settings)[0]
    # the roof hides every upward direction with x > 0: the rest is the half-lobe x < 0
    d, w = hemisphere_quadrature(phi_range=(np.pi / 2, 3 * np.pi / 2))
    expected = sh_rotation(turn, 5) @ ((w * d[:, 2]) @ sh_basis(d, 5))
    np.testing.assert_allclose(transfer, expected, atol=5e-3)
    assert transfer[0] < 0.6 * clamped_cosine(turn[:, 2], 5)[0]  # the roof does hide half the sky


def test_direction_sets_are_cosine_distributed_and_frames_orthonormal():
    d = hemisphere_directions(4096, seed=3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-12)
    assert d[:, 2].min() > 0
    # E[cos θ] under cos θ / π is 2/3; E[x] = E[y] = 0
    np.testing.assert_allclose(d.mean(0), [0, 0, 2 / 3], atol=2e-3)
    assert not np.array_equal(d, hemisphere_directions(4096, seed=4))
    n = np.random.default_rng(0).normal(size=(100, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[0], n[1], n[2] = (0, 0, -1), (0, 0, 1), (0.6, 0.8, 0)
    for azimuths in (None, np.linspace(0, 6, 100)):
        f = tangent_bases(*frame_angles(n, azimuths))
        np.testing.assert_allclose(f.transpose(0, 2, 1) @ f, np.broadcast_to(np.eye(3), f.shape), atol=1e-12)
        np.testing.assert_allclose(f[:, :, 2], n, atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(f), 1, atol=1e-12)


@pytest.fixture(scope="module")
def sample():
    return load_character(SAMPLE_PATH)


def sample_frames(sample, count=2):
    return select_samples(sample, [ClipSpan("wave", 0.0, 1.0)], fps=30, max_frames=count)  # distinct poses


def test_error_falls_with_rays(sample):
    frames = sample_frames(sample, 1)
    truth = bake(sample, frames, BakeSettings(rays=4096, seed=1), jobs=2, progress=False).transfer
    errors = [transfer_error(bake(sample, frames, BakeSettings(rays=r), jobs=2, progress=False).transfer,
                             truth) for r in (32, 128, 512)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < errors[0] / 4  # at least the 1/√N of plain Monte Carlo over 16× the rays


@pytest.mark.parametrize("directions", ["shared", "rotated"])
def test_same_seed_same_bytes_at_any_thread_count(sample, directions):
    frames = sample_frames(sample)
    settings = BakeSettings(rays=128, directions=directions)
    assert len(SampleTracer(*_posed(sample, frames[0]), sample.mesh.triangles, settings).chunks) > 1
    one = bake(sample, frames, settings, jobs=1, progress=False)
    two = bake(sample, frames, settings, jobs=2, progress=False)
    assert one.transfer.tobytes() == two.transfer.tobytes()
    other_seed = bake(sample, frames, BakeSettings(rays=128, seed=1, directions=directions), progress=False)
    assert one.transfer.tobytes() != other_seed.transfer.tobytes()
    assert one.rays_traced == len(frames) * sample.mesh.vertex_count * 128


def _posed(character, frame):
    from artprt.exporter.bake import posed_samples

    return next(posed_samples(character, [frame]))


def test_a_dask_cluster_of_two_processes_gives_the_same_bytes(sample):
    distributed = pytest.importorskip("distributed")
    frames = sample_frames(sample, 3)
    settings = BakeSettings(rays=32, directions="rotated")
    local = bake(sample, frames, settings, jobs=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = bake(sample, frames, settings, executor=client.get_executor(), progress=False)
    assert remote.transfer.tobytes() == local.transfer.tobytes()


def test_cache_resumes_an_interrupted_bake_and_never_recomputes(sample, tmp_path, monkeypatch):
    frames = sample_frames(sample, 4)
    settings = BakeSettings(rays=32)
    uninterrupted = bake(sample, frames, settings, progress=False)
    cache = BakeCache(tmp_path / "cache")
    store, stored = cache.store, []

    def store_then_stop(key, transfer):
        store(key, transfer)
        stored.append(key)
        if len(stored) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(cache, "store", store_then_stop)
    with pytest.raises(KeyboardInterrupt):
        bake(sample, frames, settings, jobs=2, cache=cache, progress=False)
    monkeypatch.undo()
    assert sorted(p.name for p in cache.folder.iterdir()) == sorted(f"{k}.bake" for k in stored)
    resumed = bake(sample, frames, settings, jobs=2, cache=cache, progress=False)
    assert resumed.cached_frames == 2
    assert resumed.rays_traced == 2 * sample.mesh.vertex_count * 32
    assert resumed.transfer.tobytes() == uninterrupted.transfer.tobytes()
    again = bake(sample, frames, settings, cache=cache, progress=False)
    assert again.cached_frames == 4 and again.rays_traced == 0


def test_a_damaged_cache_entry_is_baked_again(sample, tmp_path):
    frames = sample_frames(sample, 1)
    settings = BakeSettings(rays=16)
    cache = BakeCache(tmp_path)
    first = bake(sample, frames, settings, cache=cache, progress=False)
    (entry,) = tmp_path.iterdir()
    entry.write_bytes(entry.read_bytes()[:200])
    second = bake(sample, frames, settings, cache=cache, progress=False)
    assert second.cached_frames == 0
    assert second.transfer.tobytes() == first.transfer.tobytes()
    assert bake(sample, frames, BakeSettings(rays=16, order=3), cache=cache, progress=False).cached_frames == 0


def test_settings_are_checked():
    for bad in ({"rays": 0}, {"rays": 70000}, {"rays": True}, {"order": 9}, {"order": 2.5},
                {"directions": "random"}, {"seed": -1}, {"offset": 0.5}):
        with pytest.raises(ValueError):
            BakeSettings(**bad)


def test_saved_bake_has_the_documented_arrays(sample, tmp_path):
    frames = sample_frames(sample, 2)
    result = bake(sample, frames, BakeSettings(rays=16, order=3), progress=False)
    result.save(tmp_path / "bake.npz")
    with np.load(tmp_path / "bake.npz", allow_pickle=False) as saved:
        assert saved["transfer"].shape == (2, sample.mesh.vertex_count, 9)
        assert saved["transfer"].dtype == np.float32
        np.testing.assert_array_equal(saved["times"], [f.time for f in frames])
        assert list(saved["clips"]) == ["wave", "wave"]
        assert int(saved["rays_traced"]) == 2 * sample.mesh.vertex_count * 16
        assert float(saved["seconds"]) > 0 and int(saved["order"]) == 3


def test_a_pose_that_comes_back_is_traced_once(sample):
    loop = [PoseSample("wave", 0.0), PoseSample("wave", 1.0), PoseSample("wave", 2.0)]  # wave ends where it starts
    result = bake(sample, loop, BakeSettings(rays=16), progress=False)
    assert result.repeated_frames == 1 and result.cached_frames == 0
    assert result.rays_traced == 2 * sample.mesh.vertex_count * 16
    assert result.transfer[2].tobytes() == result.transfer[0].tobytes()
    assert result.transfer[1].tobytes() != result.transfer[0].tobytes()


def test_a_cached_pose_that_comes_back_behind_a_frame_still_tracing_is_its_own_bake(sample, tmp_path):
    """The repeat's first frame is finished (from the cache) but not yet given out."""
    settings, cache = BakeSettings(rays=16), BakeCache(tmp_path / "cache")
    held = PoseSample("wave", 0.5)
    alone = bake(sample, [held], settings, cache=cache, progress=False).transfer[0]
    result = bake(sample, [PoseSample("walk", 0.3), held, held], settings, jobs=1, cache=cache, progress=False)
    assert result.cached_frames == 1 and result.repeated_frames == 1
    assert result.transfer[2].tobytes() == result.transfer[1].tobytes() == alone.tobytes()


def test_a_stream_holds_few_finished_frames_behind_one_still_tracing(sample, tmp_path, monkeypatch):
    from artprt.exporter import bake as bake_module

    settings, cache = BakeSettings(rays=16), BakeCache(tmp_path / "cache")
    frames = sample_frames(sample, 12)
    bake(sample, frames[1:], settings, cache=cache, progress=False)  # all but the first are cached
    monkeypatch.setattr(bake_module, "AHEAD", 4)
    loads, load = [], cache.load
    monkeypatch.setattr(cache, "load", lambda key, shape: loads.append(key) or load(key, shape))
    given, loaded_before_first = [], None
    for index, _ in bake_module.BakedSamples(sample, frames, settings, jobs=1, cache=cache, progress=False):
        if not given:
            loaded_before_first = len(loads) - 1  # the first frame's own look
        given.append(index)
    assert given == list(range(len(frames)))
    assert loaded_before_first <= 4 < len(frames) - 1


def test_turning_and_moving_the_whole_character_leaves_its_transfer(sample):
    frames = [PoseSample("walk", 0.4)]
    settings = BakeSettings(rays=64, directions="shared")
    upright = bake(sample, frames, settings, progress=False).transfer
    turned = load_character(SAMPLE_PATH)
    hips = turned.skeleton.root_joint
    assert hips not in turned.clip("walk").groups[1].nodes  # the clip does not set its rotation
    turned.skeleton.rest.rotation[hips] = Rotation.from_rotvec([0.3, 0.9, -0.4]).as_quat()
    moved = bake(turned, frames, settings, progress=False).transfer
    assert transfer_error(moved, upright) < 1e-3  # only rays grazing an edge may flip


def test_every_setting_and_every_vertex_is_in_the_cache_key(sample):
    positions, normals = _posed(sample, PoseSample("walk", 0.2))
    triangles = sample.mesh.triangles
    base = BakeSettings()
    key = sample_key(settings_digest(base, triangles), positions, normals)
    changed = [BakeSettings(order=3), BakeSettings(rays=255), BakeSettings(seed=1),
               BakeSettings(directions="shared"), BakeSettings(offset=2e-4)]
    keys = {sample_key(settings_digest(s, triangles), positions, normals) for s in changed}
    moved, turned = positions.copy(), normals.copy()
    moved[1234, 1] += 1e-6
    turned[3210] = turned[3210, ::-1]
    keys |= {sample_key(settings_digest(base, triangles), moved, normals),
             sample_key(settings_digest(base, triangles), positions, turned),
             sample_key(settings_digest(base, triangles[::-1]), positions, normals)}
    assert key not in keys and len(keys) == len(changed) + 3


def test_rotated_sets_turn_with_each_frame_and_shared_sets_do_not(sample):
    positions, normals = _posed(sample, PoseSample("walk", 0.2))
    for directions, differs in (("rotated", True), ("shared", False)):
        settings = BakeSettings(rays=8, directions=directions)
        a, b, again = (SampleTracer(positions, normals, sample.mesh.triangles, settings, seed).frames
                       for seed in (1, 2, 1))
        assert np.array_equal(a, again) and (not np.allclose(a, b)) == differs


def test_transfer_error_is_the_band_weighted_relative_rms():
    truth = np.zeros((2, 3, 4))
    truth[..., 0], truth[..., 1] = 2.0, 1.0  # energy 4 + 1/4 per vertex and frame
    estimate = truth.copy()
    estimate[..., 2] += 1.0  # band 1: weight 1/4
    assert transfer_error(estimate, truth) == pytest.approx(np.sqrt(0.25 / 4.25))
    assert transfer_error(truth, truth) == 0.0
    with pytest.raises(ValueError, match="differ in shape"):
        transfer_error(truth[0], truth)
