"""Joint frames (FORMAT.md §3.6): the exporter turns baked transfer into each vertex's
joint frame, the runtime turns the light there instead, and the two agree; the format
carries each block's frame and refuses one that is not a palette entry."""

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.bake_cache import BakeCache
from artprt.exporter.blocks import joint_block_rows
from artprt.exporter.frames import PoseSample, pose_of
from artprt.exporter.joint_frames import frame_entries, strongest_entries, to_joint_frames
from artprt.exporter.metrics import transfer_error
from artprt.format import FormatError, read_asset, validate_asset, write_asset
from artprt.runtime import Character, Lighting
from artprt.runtime.joint_frames import JointLighting, joint_rotations
from artprt.runtime.sh import clamped_cosine, rotate_sh
from artprt.runtime.transfer_model import model_from_tensors
from artprt.samples.sample_character import SAMPLE_PATH
from prt_assets import block_tensors, joint_block_tensors, tiny_metadata, tiny_tensors


def test_a_joint_frame_is_the_rotation_of_a_scaled_rigid_matrix_and_always_a_rotation():
    turns = Rotation.random(5, random_state=3).as_matrix()
    matrices = np.tile(np.eye(4), (5, 1, 1))
    matrices[:, :3, :3] = turns * np.array([0.01, 1.0, 3.0, 7.0, 100.0])[:, None, None]
    matrices[:, :3, 3] = np.arange(15).reshape(5, 3)
    np.testing.assert_allclose(joint_rotations(matrices, np.empty((5, 3, 3))), turns.transpose(0, 2, 1), atol=1e-12)
    sheared = matrices.copy()
    sheared[:, :3, :3] = np.random.default_rng(1).normal(size=(5, 3, 3))
    axes = joint_rotations(sheared, np.empty((5, 3, 3)))
    np.testing.assert_allclose(axes @ axes.transpose(0, 2, 1), np.tile(np.eye(3), (5, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(axes), 1.0)
    first = sheared[:, :3, 0] / np.linalg.norm(sheared[:, :3, 0], axis=1, keepdims=True)
    np.testing.assert_allclose(axes[:, 0], first, atol=1e-12)
    hidden = matrices.copy()
    hidden[0, :3, :3] = 0.0  # scaled to nothing
    hidden[1, :3, 1] = hidden[1, :3, 0]  # collinear columns
    axes = joint_rotations(hidden, np.empty((5, 3, 3)))
    np.testing.assert_array_equal(axes[:2], np.tile(np.eye(3), (2, 1, 1)))
    np.testing.assert_allclose(axes[2:], turns[2:].transpose(0, 2, 1), atol=1e-12)


@pytest.fixture(scope="module")
def sample():
    return load_character(SAMPLE_PATH)


@pytest.mark.parametrize("size", [64, 512])
def test_joint_blocks_hold_one_frame_each(sample, size):
    rows, frames = joint_block_rows(sample.rig, size)
    entries = frame_entries(sample.rig)
    assert len(np.unique(rows)) == len(rows) and rows.max() < len(frames) * size
    np.testing.assert_array_equal(frames[rows // size], entries)  # each vertex in its own frame's block
    assert len(frames) == sum(-(-np.sum(entries == e) // size) for e in np.unique(entries))  # no block to spare


def test_small_joints_lend_their_vertices_to_an_ancestor(sample):
    """A joint that is the strongest influence of few vertices gives them the frame of
    its nearest ancestor entry that has enough (the sample's smallest joints have 129)."""
    strongest = strongest_entries(sample.mesh)
    np.testing.assert_array_equal(frame_entries(sample.rig, smallest=1), strongest)
    merged = frame_entries(sample.rig, smallest=200)
    counts = np.bincount(strongest, minlength=sample.mesh.palette_size)
    nodes, parents = list(sample.mesh.palette_nodes), sample.skeleton.parents

    def ancestor_entries(entry):  # nearest first
        node = parents[nodes[entry]]
        while node >= 0:
            if node in nodes:
                yield nodes.index(node)
            node = parents[node]

    assert len(np.unique(merged)) < len(np.unique(strongest))
    for entry in np.unique(strongest):
        (frame,) = np.unique(merged[strongest == entry])  # a joint's vertices stay together
        chain = [entry, *ancestor_entries(entry)]
        assert frame == next((e for e in chain if counts[e] >= 200), chain[-1])  # or the topmost


def test_a_rigid_vertex_lobe_stands_still_in_its_joint_frame(sample):
    """The direction of the turn: the unshadowed lobe of a vertex bound to one joint
    only is the same in every pose once in its joint's frame, and not in the character
    frame (both sides sharing joint_rotations cannot hide a reversed convention here)."""
    rig = sample.rig
    own_frame = frame_entries(rig) == strongest_entries(sample.mesh)  # not lent to an ancestor
    rigid = np.flatnonzero((sample.mesh.weights.max(axis=1) > 0.999) & own_frame)
    lobes, turned = [], []
    for clip, t in (("walk", 0.2), ("wave", 0.9)):
        pose = sample.clip(clip).sample(t)
        _, normals = rig.skin(pose)
        lobe = clamped_cosine(normals @ rig.character_frame(pose)[:3, :3], 4).astype(np.float32)  # Rcᵀ n
        lobes.append(lobe[rigid])
        turned.append(to_joint_frames(sample, [PoseSample("posed", 0.0, pose=pose)], lobe[None], np.empty((1,) + lobe.shape))[0][rigid])
    assert len(rigid) > 100 and np.abs(lobes[0] - lobes[1]).max() > 0.3
    np.testing.assert_allclose(turned[0], turned[1], atol=2e-3)


def test_shading_in_joint_frames_is_shading_in_the_character_frame(sample):
    """The exporter's turn of the transfer (to_joint_frames) and the runtime's turn of the
    light (JointLighting) cancel: T_joint · L_joint = T_char · L_char, vertex by vertex."""
    pose = sample.clip("wave").sample(0.6)
    pose.rotation[3] = Rotation.from_euler("xz", [40, -70], degrees=True).as_quat()  # a joint the clip never turns so
    frames = [PoseSample("posed", 0.0, pose=pose)]
    baked = bake(sample, frames, BakeSettings(rays=16), progress=False).transfer
    joint = to_joint_frames(sample, frames, baked, np.empty_like(baked))[0]
    assert transfer_error(joint, baked[0]) > 0.1  # the frames do turn the transfer
    world = Lighting.preset("sky", order=4).rotated_about_y(0.8).coefficients
    lighting = JointLighting(frame_entries(sample.rig), 4, sample.mesh.palette_size)  # one "block" per vertex
    rig = sample.rig
    rig.skin(pose_of(sample, frames[0], sample.skeleton.rest_pose()))
    character_frame = rig.character_frame(pose)
    per_vertex, in_character = turned_lights(lighting, rig.joint_matrices, character_frame, world)
    np.testing.assert_allclose(in_character, rotate_sh(world.T, character_frame[:3, :3].T, 4).T, atol=1e-5)
    np.testing.assert_allclose(np.einsum("vc,vjc->vj", joint, per_vertex), baked[0] @ in_character, atol=1e-4)


def turned_lights(lighting, joint_matrices, character_frame, world):
    """One instance's block lights ``(B, 3, n²)`` and character-frame light ``(n², 3)``."""
    blocks, _, size = lighting.block_lights_shape
    out_blocks, out_character = np.empty((blocks, 1, 3, size), np.float32), np.empty((1, size, 3), np.float32)
    lighting.update(joint_matrices[None].copy(), character_frame[None], world[None], out_blocks, out_character,
                    lighting.new_work(1))
    return out_blocks[:, 0], out_character[0]


def test_an_exported_joint_model_gives_the_baked_transfer_in_the_character_frame(sample_blocks_asset, sample_asset):
    character = Character.load(sample_blocks_asset)
    assert character.model.frames is not None and character.metadata["fit"]["blocks"]["joint_frames"]
    frame = PoseSample("wave", 0.5)
    pose = character.clips["wave"].sample(0.5)
    baked = bake(load_character(SAMPLE_PATH), [frame], BakeSettings(rays=32), cache=BakeCache(sample_asset[1]),
                 progress=False).transfer[0]
    turned = transfer_error(character.transfer(pose), baked)
    as_stored = transfer_error(character.model.evaluate(character.features.compute(pose)), baked)
    assert turned < 0.15 and turned < as_stored / 2, (turned, as_stored)


def test_the_runtime_reproduces_the_joint_frame_fit_in_the_character_frame(sample_blocks_asset, sample_asset):
    """The export measures its training E in joint frames (on the frames' sketches); the
    runtime's transfer, turned into the character frame, against the character-frame bake
    gives the same E (to the sketch's few percent)."""
    from artprt.exporter.frames import parse_clip_list, select_samples

    character, source = Character.load(sample_blocks_asset), load_character(SAMPLE_PATH)
    frames = select_samples(source, parse_clip_list(",".join(character.metadata["training_clips"])))
    baked = bake(source, frames, BakeSettings(rays=32), cache=BakeCache(sample_asset[1]), progress=False).transfer
    pose = character.rest_pose()
    transfer = np.array([character.transfer(pose_of(source, f, pose)) for f in frames])
    assert transfer_error(transfer, baked) == pytest.approx(character.metadata["errors"]["training_error"], rel=0.03)


def test_a_joint_block_model_round_trips_and_needs_its_frames_in_the_palette(tmp_path):
    path = tmp_path / "joints.prt"
    write_asset(path, joint_block_tensors(), tiny_metadata())
    assert validate_asset(path) == []
    model = model_from_tensors(read_asset(path).tensors)
    np.testing.assert_array_equal(model.frames, [1, 0])
    np.testing.assert_array_equal(model.vertex_frames(), [0, 1, 1, 0])  # rows 4, 0, 1, 3 with W = 3
    tensors = joint_block_tensors()
    tensors["joint_blocks/frames"] = np.array([1, 2], np.uint16)  # two palette entries
    with pytest.raises(FormatError, match=re.escape("joint_blocks/frames: index 2 is out of range for 2 palette "
                                                    "entries")):
        write_asset(tmp_path / "bad.prt", tensors, tiny_metadata())
    del tensors["joint_blocks/frames"]
    with pytest.raises(FormatError, match="joint_blocks/frames"):
        write_asset(tmp_path / "none.prt", tensors, tiny_metadata())


def test_joint_lighting_above_order_four_turns_the_light_exactly(sample):
    """Orders above 4 take the exact batched rotation instead of the polynomials."""
    pose = sample.clip("wave").sample(0.3)
    rig = sample.rig
    rig.skin(pose)
    frame_matrix = rig.character_frame(pose)
    lighting = JointLighting(np.array([0, 3, 3, 1]), 5, rig.mesh.palette_size)
    world = np.random.default_rng(5).normal(size=(25, 3))
    blocks, in_character = turned_lights(lighting, rig.joint_matrices, frame_matrix, world)
    axes = joint_rotations(rig.joint_matrices[[0, 3, 3, 1]], np.empty((4, 3, 3)))
    for block, rotation in enumerate(axes):
        np.testing.assert_allclose(blocks[block].T, rotate_sh(world.T, rotation, 5).T, atol=1e-4)
    np.testing.assert_allclose(in_character, rotate_sh(world.T, frame_matrix[:3, :3].T, 5).T, atol=1e-4)


def test_a_crowd_turns_its_lights_in_chunks_as_each_instance_alone(sample, monkeypatch):
    """The crowd's rotation turns a few instances at a time in one scratch, the last
    chunk overlapping the one before; every instance's block and character lights are
    those it gets alone (and the scratch is the chunk's, not the crowd's)."""
    rig, count = sample.rig, 7
    lighting = JointLighting(frame_entries(rig), 4, rig.mesh.palette_size)
    joints, frames = [], []
    for t in np.linspace(0.0, 1.2, count):
        pose = sample.clip("wave").sample(t)
        rig.skin(pose)
        joints.append(rig.joint_matrices.copy())
        frames.append(rig.character_frame(pose))
    joints, frames = np.array(joints), np.array(frames)
    worlds = np.array([Lighting.preset("sky", order=4).rotated_about_y(0.9 * i).coefficients for i in range(count)])
    one = lighting.new_work(1).chunks[0][1].nbytes
    monkeypatch.setattr("artprt.runtime.joint_frames.ROTATION_CHUNK_BYTES", 3 * one)
    monkeypatch.setattr("artprt.runtime.joint_frames.ROTATION_CHUNK_LIGHTS", 1)
    work = lighting.new_work(count)
    assert [(chunk.start, chunk.stop) for chunk, _ in work.chunks] == [(0, 3), (3, 6), (4, 7)]
    assert work.chunks[0][1].nbytes == 3 * one
    blocks, _, size = lighting.block_lights_shape
    out_blocks, out_character = np.empty((blocks, count, 3, size), np.float32), np.empty((count, size, 3), np.float32)
    lighting.update(joints, frames, worlds, out_blocks, out_character, work)
    for i in range(count):
        alone_blocks, alone_character = turned_lights(lighting, joints[i], frames[i], worlds[i])
        np.testing.assert_allclose(out_blocks[:, i], alone_blocks, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out_character[i], alone_character, rtol=0, atol=1e-6)
    assert np.abs(out_blocks[:, 0] - out_blocks[:, 6]).max() > 0.1  # the instances differ


@pytest.mark.parametrize("other", ["model", "blocks"])
def test_joint_blocks_are_the_one_model_of_an_asset(tmp_path, other):
    others = tiny_tensors() if other == "model" else block_tensors()
    tensors = {**joint_block_tensors(), **{n: a for n, a in others.items() if n.startswith(f"{other}/")}}
    with pytest.raises(FormatError, match="an asset holds one transfer model"):
        write_asset(tmp_path / "both.prt", tensors, tiny_metadata())
