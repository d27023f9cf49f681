"""The capsule prior (runtime/prior.py) against FORMAT.md §3.8 written out plainly, against
directions traced at the capsules, and as assets carry it: what an export writes, what
a reader refuses, what the CPU path adds."""

from math import pi
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import eval_legendre

from artprt.format import FormatError, asset_bytes, read_asset
from artprt.runtime.capsules import hidden_directions, hidden_transfer, sphere_directions, sphere_form_factor
from artprt.runtime.prior import CHUNK, FADE, CapsulePrior
from artprt.runtime.sh import clamped_cosine, sh_basis

ORDER = 4


def skin(vertices, joint=1):
    """Every vertex skinned to ``joint`` alone."""
    return SimpleNamespace(joints=np.full((vertices, 1), joint), weights=np.ones((vertices, 1)),
                           vertex_count=vertices)


def spec_transfer(prior, positions, normals, joint_matrices, order=ORDER):
    """FORMAT.md §3.8 in float64, one vertex and one capsule at a time."""
    ends, radii = prior.capsules.posed(joint_matrices)
    lobe = clamped_cosine(normals.astype(np.float64), order)
    out = np.empty_like(lobe)
    bands = np.repeat(np.arange(order), 2 * np.arange(order) + 1)
    for v, (p, n) in enumerate(zip(positions.astype(np.float64), normals.astype(np.float64))):
        shares, terms = [], []
        for c, ((a, b), r) in enumerate(zip(ends, radii)):
            axis = b - a
            t = np.clip((p - a) @ axis / max(axis @ axis, 1e-12), 0, 1)
            to = a + t * axis - p
            d = np.linalg.norm(to)
            h = d / r
            if prior.capsules.ignored[v, c] or h <= 1:
                continue
            u = to / d
            f = sphere_form_factor(np.array([n @ u]), np.array([h]))[0] * min(1.0, (h - 1) / FADE)
            cos_a = np.sqrt(1 - 1 / h ** 2)
            g = np.array([1.0] + [(eval_legendre(l - 1, cos_a) - eval_legendre(l + 1, cos_a))
                                  / ((2 * l + 1) * (1 - cos_a)) for l in range(1, order)])
            shares.append(f)
            terms.append(g[bands] * sh_basis(u, order))
        hidden = np.zeros(order * order)
        if shares and sum(shares) > 0:
            s = (1 - np.prod(1 - np.array(shares))) / sum(shares)
            hidden = sum(pi * f * s * term for f, term in zip(shares, terms))
        out[v] = prior.occlusion[v] * (lobe[v] - hidden)
    return out


def random_scene(vertices, seed=0):
    """Vertices around three capsules carried by palette entries 1, 2, 3; the vertices
    skinned to entry 0 (or, the last third, to entry 1: those ignore its capsule)."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-2, 2, (vertices, 3))
    normals = rng.normal(size=(vertices, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    mesh = skin(vertices, joint=0)
    mesh.joints[2 * vertices // 3:] = 1
    ends = np.array([[(-1, 0, 0), (1, 0, 0)], [(0, 1.5, -1), (0, 1.5, 1)], [(1, 1, 1), (1, 1, 1)]], float)
    prior = CapsulePrior([1, 2, 3], ends, [0.4, 0.3, 0.6], rng.uniform(0.3, 1, vertices), mesh)
    matrices = np.repeat(np.eye(4)[None], 4, axis=0)
    matrices[2, :3, 3] = (0.2, -0.1, 0.3)  # a moved joint
    matrices[3, :3, :3] *= 1.5  # a scaled one: its capsule grows with it
    return prior, positions.astype(np.float32), normals.astype(np.float32), matrices


@pytest.mark.parametrize("vertices", [7, CHUNK + 13])  # one short chunk; a full one and a short one
def test_the_vertex_pass_is_format_md_written_out(vertices):
    prior, positions, normals, matrices = random_scene(vertices)
    got = prior.transfer(positions, normals, matrices, ORDER)
    want = spec_transfer(prior, positions, normals, matrices)
    assert np.abs(got - want).max() <= 2e-5 * np.abs(want).max()
    assert np.abs(want - prior.occlusion[:, None] * clamped_cosine(normals.astype(float), ORDER)).max() > 0.05


def test_a_small_far_sphere_hides_what_tracing_it_hides():
    """A sphere 5 radii above a vertex, tilted off its normal: the closed form against
    20,000 directions traced at it, every coefficient."""
    centre = 5 * np.array([np.sin(0.6), 0.0, np.cos(0.6)])
    prior = CapsulePrior([1], np.array([[centre, centre]]), [1.0], [1.0], skin(1, joint=0))
    normal = np.array([[0.0, 0.0, 1.0]], np.float32)
    closed = clamped_cosine(normal.astype(float), ORDER)[0] - prior.transfer(np.zeros((1, 3), np.float32), normal,
                                                                              np.eye(4)[None].repeat(2, 0), ORDER)[0]
    directions = sphere_directions(20_000)
    basis = sh_basis(directions, ORDER)
    hidden = hidden_directions(np.zeros((1, 3)), normal.astype(float), np.array([[centre, centre]]), np.array([1.0]),
                               np.zeros((1, 1), bool), directions)
    traced = hidden_transfer(hidden, np.maximum(directions @ normal[0].astype(float), 0)[None], basis)[0]
    assert np.abs(closed - traced).max() <= 0.05 * np.abs(traced).max()


def test_skin_entering_a_capsule_darkens_smoothly():
    """Across the capsule's surface the transfer does not jump (the fade), and a vertex
    skinned to the capsule's joint never sees it."""
    prior = CapsulePrior([1], np.array([[(0, 0, 1.0), (0, 0, 1.0)]]), [0.5], [1.0, 1.0], skin(2, joint=0))
    normal = np.array([[0.6, 0.0, 0.8]] * 2, np.float32)
    matrices = np.eye(4)[None].repeat(2, 0)
    step = 1e-4
    at = np.array([[0, 0, 0.5 - step], [0, 0, 0.5 + step]], np.float32)  # just outside, just inside
    outside, inside = prior.transfer(at, normal, matrices, ORDER)
    assert np.abs(outside - inside).max() < 1e-3
    farther = prior.transfer(np.array([[0, 0, 0.0]] * 2, np.float32), normal, matrices, ORDER)[0]
    lobe = clamped_cosine(normal[:1].astype(float), ORDER)[0]
    assert farther[0] < lobe[0] - 0.05  # the capsule does shadow it, off its surface
    own = CapsulePrior([1], np.array([[(0, 0, 1.0), (0, 0, 1.0)]]), [0.5], [1.0, 1.0], skin(2, joint=1))
    assert np.allclose(own.transfer(np.zeros((2, 3), np.float32), normal, matrices, ORDER), lobe, atol=1e-6)


def test_an_export_writes_the_prior_that_the_runtime_reads(sample_asset):
    from artprt.runtime import Character

    asset = read_asset(sample_asset[0], verify=True)
    assert asset.metadata["prior"]["capsules"] == len(asset.tensors["prior/capsule_radii"]) > 0
    character = Character.load(sample_asset[0])
    assert character.prior.capsule_count == asset.metadata["prior"]["capsules"]
    assert 0 <= character.prior.occlusion.min() and character.prior.occlusion.max() <= 1
    errors = asset.metadata["errors"]
    assert errors["held_out_clip_cv_error"] > errors["cross_validation_error"] > 0  # a clip left out is harder


@pytest.mark.parametrize("change, message", [
    (lambda t: t.__setitem__("prior/capsule_radii", -t["prior/capsule_radii"]), "radii must be above 0"),
    (lambda t: t.__setitem__("prior/occlusion", t["prior/occlusion"] * 3), "occlusion must be within [0, 1]"),
    (lambda t: t.__setitem__("prior/capsule_joints", t["prior/capsule_joints"] + 999), "out of range"),
    (lambda t: t.pop("prior/capsule_ends"), "prior/capsule_ends: is required but missing"),
    (lambda t: [t.pop(n) for n in list(t) if n.split("/")[0] in ("model", "blocks", "joint_blocks")],
     "there is none"),
])
def test_a_reader_refuses_a_broken_prior(sample_asset, tmp_path, change, message):
    asset = read_asset(sample_asset[0])
    tensors = dict(asset.tensors)
    change(tensors)
    path = tmp_path / "broken.prt"  # written unchecked, with a valid checksum
    path.write_bytes(asset_bytes(tensors, dict(asset.metadata)))
    with pytest.raises(FormatError, match=message.replace("[", r"\[").replace("]", r"\]")):
        read_asset(path, verify=True)


def test_an_export_without_the_prior_is_the_model_alone(sample_asset, tmp_path):
    """``prior="none"``: no prior group, and the report's held-out-clip estimate is the
    model's alone; with the prior both forms are reported, the chosen one first."""
    from artprt.exporter.bake_cache import BakeCache
    from artprt.exporter.export import ExportOptions, export
    from artprt.exporter.frames import parse_clip_list
    from artprt.samples.sample_character import SAMPLE_PATH

    cache = BakeCache(sample_asset[1])
    reports = {}
    for prior in ("none", "capsules"):
        options = ExportOptions(train=parse_clip_list("walk,wave,crouch@0%:50%"), rays=32, pca=(8, 32), augment=0,
                                prior=prior)
        reports[prior] = export(SAMPLE_PATH, tmp_path / f"{prior}.prt", options, cache=cache, progress=False)
    assert not any(name.startswith("prior/") for name in read_asset(tmp_path / "none.prt").tensors)
    assert "form_held_out_clip_cv_errors" not in reports["none"]
    forms = reports["capsules"]["form_held_out_clip_cv_errors"]
    assert forms["no prior"] == pytest.approx(reports["none"]["held_out_clip_cv_error"], rel=1e-6)
    assert reports["capsules"]["held_out_clip_cv_error"] == forms["capsule prior"] < forms["no prior"]
