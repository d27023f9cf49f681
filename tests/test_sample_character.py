"""The sample character is one closed, smoothly skinned surface that bends without tearing."""

import json
import struct

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from artprt.exporter import load_character
from artprt.samples.sample_character import JOINTS, NAMES, SAMPLE_PATH, SAMPLE_VERSION, joint_positions


@pytest.fixture(scope="module")
def sample():
    return load_character(SAMPLE_PATH)


def edges(triangles):
    """Every directed edge of the triangles, (3T, 2)."""
    t = triangles.astype(np.int64)
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])


def test_the_body_is_one_closed_outward_surface(sample):
    mesh = sample.mesh
    assert len(sample.parts) == 1
    directed = edges(mesh.triangles)
    # Closed and consistently wound: each directed edge once, and its reverse once.
    assert len(np.unique(directed, axis=0)) == len(directed)
    undirected, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    graph = coo_matrix((np.ones(len(undirected)), undirected.T), shape=(mesh.vertex_count,) * 2)
    assert connected_components(graph, directed=False)[0] == 1
    a, b, c = (mesh.positions[mesh.triangles[:, k]].astype(np.float64) for k in range(3))
    assert np.einsum("ij,ij->", a, np.cross(b, c)) / 6 > 0.03  # outward, and a body's volume in m³


def test_weights_are_a_partition_of_unity_that_blends_across_every_joint(sample):
    weights, joints = sample.mesh.weights, sample.mesh.joints
    assert np.all(weights >= 0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    at, shares = joint_positions(), []
    for k, (name, parent, _) in enumerate(JOINTS):
        if parent is None:
            continue
        nearest = np.argsort(np.linalg.norm(sample.mesh.positions - at[name], axis=1))[:40]
        influence = [np.where(joints[nearest] == j, weights[nearest], 0).sum(axis=1) for j in (k, NAMES.index(parent))]
        shares.append(np.mean((influence[0] > 0.1) & (influence[1] > 0.1)))
    # The skin nearest each joint is moved by the joint and its parent together.
    assert min(shares) >= 0.2 and np.median(shares) >= 0.7


def test_no_edge_tears_in_any_clip(sample):
    """A vertex bound to the wrong joint would stretch its edges many times over."""
    directed = edges(sample.mesh.triangles)
    rest = np.linalg.norm(np.subtract(*sample.mesh.positions[directed.T]), axis=1)
    for clip in sample.clips.values():
        for t in np.linspace(0.0, clip.duration, 9):
            posed, _ = sample.rig.skin(clip.sample(t))
            stretch = np.linalg.norm(np.subtract(*posed[directed.T]), axis=1) / rest
            assert stretch.max() < 10, (clip.name, t)
            assert np.percentile(stretch, 99) < 3, (clip.name, t)


def test_the_file_records_its_version():
    data = SAMPLE_PATH.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + length])
    assert document["asset"]["extras"] == {"sample_character_version": SAMPLE_VERSION}
