"""A primitive without NORMAL: what the importer gives it, and where skinned rest normals
and the posed triangles' normals agree (benchmarks/missing_normals.py measures where
they do not).

Skinning a rest normal with the cofactor of a matrix A is exact for a triangle whose
corners all move by A: (A a) × (A b) = cof(A) (a × b). So the two choices can differ only
on triangles whose corners are weighted differently, and are equal everywhere else.
"""

from dataclasses import replace

import numpy as np
import pytest
from gltf_files import without_normals
from helpers import shared_asset

from artprt.exporter import load_character
from artprt.exporter.bake import posed_samples
from artprt.exporter.frames import PoseSample
from artprt.exporter.gltf_import import vertex_normals
from artprt.runtime.rig import Rig
from artprt.samples.sample_character import SAMPLE_PATH


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def degrees(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), axis=-1), -1.0, 1.0)))


def rigid_triangles(mesh):
    """Triangles whose three corners have the same skin weights (to 1e-6)."""
    dense = np.zeros((mesh.vertex_count, mesh.palette_size))
    np.add.at(dense, (np.arange(mesh.vertex_count)[:, None], mesh.joints), mesh.weights)
    corners = dense[mesh.triangles]
    return np.all(np.abs(corners - corners[:, :1]).sum(-1) < 1e-6, axis=1)


def frames_of(character, count=4):
    return [PoseSample(clip.name, t) for clip in character.clips.values() for t in np.linspace(0, clip.duration, count)]


def test_missing_normal_is_area_weighted_rest_normal(tmp_path):
    character = load_character(without_normals(SAMPLE_PATH, tmp_path))
    mesh = character.mesh
    expected = unit(vertex_normals(mesh.positions.astype(np.float64), mesh.triangles))
    assert np.max(degrees(mesh.normals, expected)) < 0.05  # float32 normals


def test_indexed_choices_agree_where_the_one_ring_moves_rigidly(tmp_path):
    character = load_character(without_normals(SAMPLE_PATH, tmp_path))
    mesh = character.mesh
    rigid = rigid_triangles(mesh)
    ring_rigid = np.ones(mesh.vertex_count, bool)
    for k in range(3):
        np.logical_and.at(ring_rigid, mesh.triangles[:, k], rigid)
    assert ring_rigid.sum() > 200  # enough rigid one-rings (hands, head, feet, mid-limbs) to test
    for positions, skinned in posed_samples(character, frames_of(character)):
        posed = vertex_normals(positions.astype(np.float64), mesh.triangles)
        assert np.max(degrees(skinned[ring_rigid], posed[ring_rigid])) < 0.05


def test_unindexed_fox_differs_only_on_triangles_spanning_joints():
    """Skinned rest normals (what Fox had before its triangles were flat) against the
    posed triangles' normals (what it has now)."""
    character = load_character(shared_asset("Fox.glb"))
    mesh = character.mesh
    assert np.array_equal(mesh.triangles.ravel(), np.arange(mesh.vertex_count))  # every corner its own vertex
    skinned_rest = replace(character, rig=Rig(character.skeleton, replace(mesh, flat_triangles=None)))
    rigid = rigid_triangles(mesh)
    largest = np.zeros(len(mesh.triangles))
    for positions, skinned in posed_samples(skinned_rest, frames_of(character)):
        face = np.cross(*(positions[mesh.triangles[:, k]] - positions[mesh.triangles[:, 0]] for k in (1, 2)))
        angle = degrees(skinned.reshape(-1, 3, 3), face[:, None].astype(np.float64)).max(axis=1)
        largest = np.maximum(largest, angle)
    assert largest[rigid].max() < 0.05
    assert largest[~rigid].max() > 90  # some triangle spanning a joint is turned over by the blend


if __name__ == "__main__":
    pytest.main([__file__])
