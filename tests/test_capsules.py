"""Capsule occluders: the form factor against ray counting, the exact trace against
Embree on a tessellated capsule, the closed form against the exact trace, the fit
against a known cylinder, posing."""

from math import pi

import numpy as np
import pytest
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from artprt.exporter.capsules import fit_capsules
from artprt.runtime.capsules import (Capsules, cap_bands, cosine_visibility, hidden_directions, hidden_transfer,
                                     occluded_sh, sphere_directions, sphere_form_factor)
from artprt.runtime.sh import clamped_cosine, sh_basis
from artprt.runtime.skinning import SkinnedMesh


def cosine_directions(count, seed=0):
    """Cosine-distributed directions about +z (Malley), random."""
    u, v = np.random.default_rng(seed).random((2, count))
    r, phi = np.sqrt(u), 2 * pi * v
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u)], axis=-1)


def counted_sphere_cover(centre, radius, rays=400_000):
    """The share of cosine-weighted rays from the origin (normal +z) that meet a sphere."""
    d = cosine_directions(rays)
    along = d @ centre
    miss2 = centre @ centre - along ** 2
    return float(np.mean((along > 0) & (miss2 <= radius ** 2)))


@pytest.mark.parametrize("angle, distance", [(0, 3.0), (40, 2.0), (80, 1.5), (95, 1.3), (100, 4.0), (130, 1.2)])
def test_sphere_form_factor_is_the_share_of_cosine_weighted_rays_it_stops(angle, distance):
    theta = np.radians(angle)
    centre = distance * np.array([np.sin(theta), 0.0, np.cos(theta)])
    exact = sphere_form_factor(np.array([np.cos(theta)]), np.array([distance]))[0]
    assert exact == pytest.approx(counted_sphere_cover(centre, 1.0), abs=3e-3)


def one_capsule(start, end, radius, vertices=1, ignored=False):
    return np.array([[start, end]], dtype=float), np.array([radius]), np.full((vertices, 1), ignored)


def test_capsule_ao_of_a_point_capsule_is_one_less_its_sphere_and_ignores_what_it_should():
    ends, radii, ignored = one_capsule((0.5, 0, 1.2), (0.5, 0, 1.2), 0.6)
    position, normal = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    seen = cosine_visibility(position, normal, ends, radii, ignored)[0]
    assert seen == pytest.approx(1 - counted_sphere_cover(np.array([0.5, 0, 1.2]), 0.6), abs=3e-3)
    assert cosine_visibility(position, normal, ends, radii, ~ignored)[0] == 1.0  # its own bone's
    inside = cosine_visibility(np.array([[0.5, 0, 1.0]]), normal, ends, radii, ignored)[0]
    assert inside == 1.0  # a capsule the vertex lies inside


def test_capsule_ao_takes_the_nearest_point_of_the_segment():
    """A long capsule over the vertex covers it as the sphere straight above, not as its ends."""
    ends, radii, ignored = one_capsule((-5, 0, 2), (5, 0, 2), 1.0)
    seen = cosine_visibility(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), ends, radii, ignored)[0]
    assert seen == pytest.approx(1 - sphere_form_factor(np.array([1.0]), np.array([2.0]))[0])


def embree_hidden(origins, directions, mesh):
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32))
    rows, columns = np.meshgrid(np.arange(len(origins)), np.arange(len(directions)), indexing="ij")
    answer = scene.run(origins[rows.ravel()].astype(np.float32), directions[columns.ravel()].astype(np.float32),
                       query="OCCLUDED")
    return (answer != -1).reshape(len(origins), len(directions))


def test_traced_capsule_hides_what_embree_finds_on_its_tessellation():
    """Rays from points around a tilted capsule against Embree on a fine triangle mesh of
    it: the same directions hidden but at the silhouette (the mesh is inscribed)."""
    start, end, radius = np.array([-0.8, 0.2, 1.0]), np.array([0.9, -0.3, 1.6]), 0.5
    mesh = trimesh.creation.capsule(height=np.linalg.norm(end - start), radius=radius, count=[96, 96])
    axis = (end - start) / np.linalg.norm(end - start)
    mesh.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], axis))
    mesh.apply_translation((start + end) / 2)
    rng = np.random.default_rng(3)
    origins = rng.uniform(-1.5, 1.5, (40, 3)) * [1, 1, 0.3]
    normals = np.tile([0.0, 0.0, 1.0], (40, 1))
    directions = sphere_directions(2048)
    ends, radii, ignored = one_capsule(start, end, radius, vertices=40)
    ours = hidden_directions(origins, normals, ends, radii, ignored, directions)
    theirs = embree_hidden(origins, directions, mesh) & (directions[:, 2] > 0)
    assert ours.sum() > 0.05 * ours.size  # the capsule hides a fair share
    assert np.mean(ours != theirs) < 0.003
    assert not np.any(theirs & ~ours)  # the inscribed mesh hides nothing the capsule does not


def test_traced_sphere_projects_to_the_form_factor_and_an_open_vertex_to_the_lobe():
    order, directions = 4, sphere_directions(4096)
    basis = sh_basis(directions, order)
    normal = np.array([[0.0, 0.0, 1.0]])
    lobe = clamped_cosine(normal, order)
    for centre in (np.array([0.3, 0.2, 2.0]), np.array([1.5, 0.0, 0.2])):  # above, and across the horizon
        ends, radii, ignored = one_capsule(centre, centre, 1.0)
        hidden = hidden_directions(np.zeros((1, 3)), normal, ends, radii, ignored, directions)
        taken = hidden_transfer(hidden, np.maximum(normal @ directions.T, 0), basis)
        cover = sphere_form_factor(np.array([centre[2] / np.linalg.norm(centre)]), np.array([np.linalg.norm(centre)]))
        assert taken[0, 0] / lobe[0, 0] == pytest.approx(cover[0], abs=4e-3)
    far = one_capsule((0, 0, -3), (0, 0, -2), 0.5)  # below the horizon
    assert not hidden_directions(np.zeros((1, 3)), normal, *far, directions).any()


def traced_sh(normal, ends, radii, ignored, count=65536):
    """What the capsules hide of a vertex at the origin's lobe, traced over ``count`` directions."""
    directions = sphere_directions(count)
    hidden = hidden_directions(np.zeros((1, 3)), normal, ends, radii, ignored, directions)
    return hidden_transfer(hidden, np.maximum(normal @ directions.T, 0), sh_basis(directions, 4))[0]


def uniform_cap_sh(normal, centre, radius):
    """The first closed form's one sphere: its exact share, a uniform cap about its direction."""
    distance = np.linalg.norm(centre)
    factor = sphere_form_factor(np.array([normal[0] @ centre / distance]), np.array([distance / radius]))
    bands = cap_bands(np.sqrt(1 - (radius / distance) ** 2), 4)[np.repeat(np.arange(4), 2 * np.arange(4) + 1)]
    return pi * factor[0] * bands * sh_basis(centre / distance, 4)


@pytest.mark.parametrize("angle, distance", [(0, 1.1), (20, 1.5), (50, 3.0), (70, 1.3), (85, 3.0), (100, 2.0)])
def test_closed_form_of_one_sphere_is_exact_above_the_horizon_and_capsule_ao_in_band_0(angle, distance):
    """Above the horizon the clamped cosine is n·ω, so the cap's SH is exact; a cap across
    it is clipped, closer to the trace than a uniform cap about the sphere's direction."""
    theta, normal = np.radians(angle), np.array([[0.0, 0.0, 1.0]])
    centre = distance * np.array([np.sin(theta), 0.0, np.cos(theta)])
    ends, radii, ignored = one_capsule(centre, centre, 1.0)
    ours = occluded_sh(np.zeros((1, 3)), normal, ends, radii, ignored, 4)[0]
    traced = traced_sh(normal, ends, radii, ignored)
    occlusion = 1 - cosine_visibility(np.zeros((1, 3)), normal, ends, radii, ignored)[0]
    assert ours[0] == pytest.approx(occlusion * clamped_cosine(normal, 4)[0, 0], rel=1e-9)
    miss = np.linalg.norm(ours - traced) / np.linalg.norm(traced)
    if np.cos(theta) >= 1 / distance:  # wholly above the horizon
        assert miss < 3e-3
    else:
        assert miss < 0.2
        assert miss < np.linalg.norm(uniform_cap_sh(normal, centre, 1.0) - traced) / np.linalg.norm(traced)


@pytest.mark.parametrize("tilt", [0, 60])
def test_closed_form_covers_a_long_capsule_beside_a_vertex_more_nearly_than_its_nearest_sphere(tilt):
    normal = np.array([[np.sin(np.radians(tilt)), 0.0, np.cos(np.radians(tilt))]])
    ends, radii, ignored = one_capsule((-3, 0, 1.0), (3, 0, 1.0), 0.5)
    ours = occluded_sh(np.zeros((1, 3)), normal, ends, radii, ignored, 4)[0]
    traced = traced_sh(normal, ends, radii, ignored)
    nearest = uniform_cap_sh(normal, np.array([0.0, 0.0, 1.0]), 0.5)
    assert nearest[0] < 0.55 * traced[0] < 0.8 * ours[0] <= 0.8 * traced[0]  # the nearest sphere covers half
    assert np.linalg.norm(ours - traced) < 0.5 * np.linalg.norm(nearest - traced)


def test_closed_form_ignores_what_capsule_ao_ignores_and_takes_overlaps_between_nested_and_independent():
    normal, position = np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 3))
    ends, radii, ignored = one_capsule((0.5, 0, 1.2), (0.5, 0, 1.2), 0.6)
    assert not occluded_sh(position, normal, ends, radii, ~ignored, 4).any()  # its own bone's
    assert not occluded_sh(np.array([[0.5, 0, 1.0]]), normal, ends, radii, ignored, 4).any()  # inside it
    assert not occluded_sh(position, normal, ends[:0], radii[:0], ignored[:, :0], 4).any()  # none
    share = 1 - cosine_visibility(position, normal, ends, radii, ignored)[0]
    twice = occluded_sh(position, normal, np.concatenate([ends, ends]), np.r_[radii, radii],
                        np.zeros((1, 2), bool), 4)[0]
    once = occluded_sh(position, normal, ends, radii, ignored, 4)[0]
    union = (1 - (1 - share) ** 2 + share) / 2  # halfway between the product rule and the larger
    assert twice == pytest.approx(once * union / share, rel=1e-9)


def cylinder_mesh(radius=0.5, half_length=2.0, count=4000, seed=0):
    """Points on a cylinder along x, the left half on joint 0, the right on joint 1, a
    band in the middle on both."""
    rng = np.random.default_rng(seed)
    x, phi = rng.uniform(-half_length, half_length, count), rng.uniform(0, 2 * pi, count)
    positions = np.stack([x, radius * np.cos(phi), radius * np.sin(phi)], axis=-1)
    right = (x > 0).astype(np.int32)
    joints = np.stack([right, 1 - right], axis=-1)
    share = np.where(np.abs(x) < 0.2, 0.3, 0.0)
    weights = np.stack([1 - share, share], axis=-1)
    return SkinnedMesh(positions, positions * [0, 1, 1] / radius, np.zeros((0, 3)), joints, weights,
                       np.array([0, 1]), np.tile(np.eye(4), (2, 1, 1)))


def test_fit_gives_each_half_of_a_cylinder_its_axis_radius_and_length():
    mesh = cylinder_mesh()
    capsules = fit_capsules(mesh, min_vertices=16)
    assert list(capsules.joints) == [0, 1]
    assert capsules.radii == pytest.approx([0.5, 0.5], rel=0.01)
    for ends in capsules.ends:
        axis = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
        assert abs(axis[0]) == pytest.approx(1.0, abs=1e-3)
        assert np.sort(np.abs(ends[:, 0])) == pytest.approx([0.5, 1.5], abs=0.05)  # each half's extent less a radius
    x = mesh.positions[:, 0]
    band = np.abs(x) < 0.2
    assert np.all(capsules.ignored[band])  # both bones carry the band
    assert not np.any(capsules.ignored[x < -0.2, 1]) and np.all(capsules.ignored[x < -0.2, 0])
    assert fit_capsules(mesh, min_vertices=len(x)).count == 0  # no joint carries every vertex


def test_capsules_move_and_scale_with_their_joint():
    capsules = Capsules([1], [[[0, 0, 0], [1, 0, 0]]], [0.25], np.zeros((1, 1), bool))
    matrices = np.tile(np.eye(4), (2, 1, 1))
    matrices[1, :3, :3] = 2 * np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # a quarter turn about z, scale 2
    matrices[1, :3, 3] = (1, 2, 3)
    ends, radii = capsules.posed(matrices)
    assert ends[0] == pytest.approx(np.array([[1, 2, 3], [1, 4, 3]]))
    assert radii == pytest.approx([0.5])
