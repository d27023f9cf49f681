"""Real characters: the three in ../shared/assets and the committed sample character."""

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.samples.sample_character import SAMPLE_PATH, build_sample_character
from helpers import shared_asset
from gltf_reference import Reference

EXPECTED = {  # vertices, joints, clips — from ../shared/assets/ATTRIBUTION.md
    "Fox.glb": (1728, 24, 3),
    "RobotExpressive.glb": (7214, 43, 14),
    "BrainStem.glb": (34159, 18, 1),
}


def test_shared_characters_load_and_every_clip_poses(shared_character_path):
    c = load_character(shared_character_path)
    vertices, joints, clips = EXPECTED[shared_character_path.name]
    assert (c.mesh.vertex_count, c.joint_count(), len(c.clips)) == (vertices, joints, clips)
    skeleton = c.skeleton  # the character frame's joint: a skin joint nearest the scene root
    assert skeleton.root_joint in skeleton.joints
    assert skeleton.depth[skeleton.root_joint] == skeleton.depth[skeleton.joints].min()
    positions, normals = c.rig.empty_vertices(), c.rig.empty_vertices()
    pose = c.skeleton.rest_pose()
    for clip in c.clips.values():
        for t in np.linspace(0, clip.duration, 7):
            c.rig.skin(clip.sample(t, out=pose), positions, normals)
            assert np.isfinite(positions).all() and np.isfinite(normals).all(), (clip.name, t)
            assert np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-5)


@pytest.mark.parametrize("name, clip, time", [
    ("Fox.glb", "Walk", 0.3), ("RobotExpressive.glb", "Wave", 0.8), ("BrainStem.glb", "animation_0", 5.0)])
def test_posing_agrees_with_an_independent_gltf_implementation(name, clip, time):
    path = shared_asset(name)
    c = load_character(path)
    ours, _ = c.rig.skin(c.clip(clip).sample(time))
    theirs = Reference(path).posed_positions(clip, time)
    diagonal = np.linalg.norm(theirs.max(0) - theirs.min(0))
    assert np.abs(ours - theirs).max() <= 1e-4 * diagonal


def test_sample_character_agrees_with_the_reference_too():
    c = load_character(SAMPLE_PATH)
    for clip in c.clips.values():
        ours, _ = c.rig.skin(clip.sample(clip.duration * 0.4))
        theirs = Reference(SAMPLE_PATH).posed_positions(clip.name, clip.duration * 0.4)
        assert np.abs(ours - theirs).max() <= 1e-4 * np.linalg.norm(np.ptp(theirs, axis=0))


def bind_pose_is_rest_pose(c, part):
    """True when every joint matrix of the part's vertices is, at rest, the mesh node's
    own global transform — the file's bind pose is then its rest pose."""
    rest = c.skeleton.rest_pose()
    palette = c.mesh.palette_matrices(c.rig.global_matrices(rest))
    node = c.rig.global_matrices(rest)[list(c.skeleton.node_ids).index(part.node)]
    used = np.unique(c.mesh.joints[part.first_vertex:part.first_vertex + part.vertex_count])
    return np.allclose(palette[used], node, atol=1e-5)


@pytest.mark.parametrize("name", ["Fox.glb", "RobotExpressive.glb", "BrainStem.glb", "sample"])
def test_rest_pose_skinning_reproduces_the_scene_space_mesh(name):
    path = SAMPLE_PATH if name == "sample" else shared_asset(name)
    c = load_character(path)
    rest = c.skeleton.rest_pose()
    skinned, _ = c.rig.skin(rest)
    globals_ = c.rig.global_matrices(rest)
    checked = 0
    for part in c.parts:
        if not bind_pose_is_rest_pose(c, part):
            continue
        m = globals_[list(c.skeleton.node_ids).index(part.node)]
        span = slice(part.first_vertex, part.first_vertex + part.vertex_count)
        expected = c.mesh.positions[span] @ m[:3, :3].T + m[:3, 3]
        assert np.allclose(skinned[span], expected, atol=1e-5 * np.ptp(skinned, axis=0).max())
        checked += 1
    if name in ("Fox.glb", "sample"):  # both are bound in their rest pose
        assert checked == len(c.parts)


def test_sample_character_is_committed_deterministic_and_rich_enough():
    assert SAMPLE_PATH.read_bytes() == build_sample_character(), \
        "samples/sample_character.glb is stale: run python -m artprt.samples.sample_character"
    c = load_character(SAMPLE_PATH)
    assert c.joint_count() >= 12 and list(c.clips) == ["walk", "wave", "crouch", "reach"]
    assert 3000 <= c.mesh.vertex_count <= 6000  # the test suite and the demo bake it often
    # Welded: no two vertices share a position.
    assert len(np.unique(c.mesh.positions, axis=0)) == c.mesh.vertex_count
    # Smooth weights: a good share of vertices blend two joints.
    assert (np.count_nonzero(c.mesh.weights > 0, axis=1) > 1).mean() > 0.1
    # The character frame follows the hips: root translation moves it.
    crouch = c.clip("crouch")
    low = c.rig.character_frame(crouch.sample(1.0))
    assert c.skeleton.names[c.skeleton.root_joint] == "hips"
    assert low[1, 3] < c.rig.character_frame(crouch.sample(0.0))[1, 3] - 0.2
