"""``Character.evaluate``: shading is the transfer times the light turned into the
character frame, independent of where the character stands, and the GPU agrees."""

import tracemalloc
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artprt.runtime import Character
from artprt.runtime.character import blend_poses
from artprt.runtime.lighting import Lighting
from artprt.runtime.render import Renderer
from artprt.runtime.sh import ShRotation, rotate_sh


@pytest.fixture(scope="module")
def character(sample_asset):
    return Character.load(sample_asset[0])


def turned_pose(character, turn, t=0.6):
    """The wave pose with the whole character turned by ``turn`` about its root."""
    pose = character.clips["wave"].sample(t)
    root = character.skeleton.root_joint
    pose.rotation[root] = (turn * Rotation.from_quat(pose.rotation[root])).as_quat()
    return pose


def test_radiance_is_the_transfer_times_the_light_in_the_character_frame(character):
    light = Lighting.preset("sky", order=4)
    pose = turned_pose(character, Rotation.from_euler("y", 70, degrees=True))
    frame = character.evaluate(pose, light)
    to_scene = frame.character_frame[:3, :3]
    local = rotate_sh(light.coefficients.T, to_scene.T, 4).T  # L(R ω) as a function of ω
    expected = character.albedo / np.pi * (character.transfer(pose).astype(np.float64) @ local)
    np.testing.assert_allclose(frame.radiance, expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())
    positions, normals = character.rig.pose(pose)
    np.testing.assert_array_equal(frame.positions, positions)
    np.testing.assert_array_equal(frame.normals, normals)
    assert frame.radiance.min() > -0.1 * frame.radiance.max()  # SH ringing stays small


def test_turning_the_character_and_the_light_together_changes_nothing(character):
    light = Lighting.preset("studio", order=4)
    turn = Rotation.from_euler("yx", [120, 25], degrees=True)
    still = character.evaluate(turned_pose(character, Rotation.identity()), light)
    moved = character.evaluate(turned_pose(character, turn), light.rotated(turn.as_matrix()))
    np.testing.assert_allclose(moved.radiance, still.radiance, atol=2e-5 * np.abs(still.radiance).max())
    origin = still.character_frame[:3, 3]  # the root turned in place
    np.testing.assert_allclose(moved.positions, turn.apply(still.positions - origin) + origin, atol=1e-5)


def test_a_light_of_another_order_is_truncated_or_padded(character):
    pose = character.clips["walk"].sample(0.3)
    sky = Lighting.preset("sky", order=6)
    low = Lighting(sky.coefficients[:4])
    np.testing.assert_allclose(character.evaluate(pose, sky).radiance,
                               character.evaluate(pose, Lighting(sky.coefficients[:16])).radiance, rtol=1e-6)
    padded = np.zeros((16, 3))
    padded[:4] = low.coefficients
    np.testing.assert_allclose(character.evaluate(pose, low).radiance, character.evaluate(pose, padded).radiance,
                               rtol=1e-6)


@pytest.mark.parametrize("model", ["global basis", "joint blocks"])
def test_evaluate_reuses_the_frame_and_shading_allocates_nothing_of_mesh_size(request, model):
    character = (request.getfixturevalue("character") if model == "global basis"
                 else Character.load(request.getfixturevalue("sample_blocks_asset")))
    light, frame = Lighting.preset("sky", order=4), character.new_frame()
    pose = character.clips["wave"].sample(0.4)
    assert character.evaluate(pose, light, out=frame) is frame
    radiance = frame.radiance
    character.evaluate(pose, light, out=frame)
    assert frame.radiance is radiance

    def peak(run):
        tracemalloc.start()
        run()
        result = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return result

    skinning = peak(lambda: character.rig.pose(pose, frame.positions, frame.normals))
    whole = peak(lambda: character.evaluate(pose, light, out=frame))
    one_buffer = frame.radiance.nbytes
    assert whole - skinning < one_buffer / 8, (whole, skinning, one_buffer)


def test_poses_from_anywhere_and_blends(character):
    walk, wave = character.clips["walk"].sample(0.25), character.clips["wave"].sample(1.0)
    half = blend_poses(walk, wave, 0.5)
    np.testing.assert_allclose(np.linalg.norm(half.rotation, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(blend_poses(walk, wave, 0.0).rotation, walk.rotation, atol=1e-12)
    elbow = Rotation.from_euler("z", 60, degrees=True).as_quat()
    name = "forearm.L"
    built = character.pose(rotations={name: elbow}, base=walk)
    index = character.skeleton.names.index(name)
    np.testing.assert_allclose(built.rotation[index], elbow)
    assert np.allclose(np.delete(built.rotation, index, axis=0), np.delete(walk.rotation, index, axis=0))
    frame = character.evaluate(built, Lighting.preset("overcast", order=4))
    assert np.isfinite(frame.radiance).all()


@pytest.mark.parametrize("change, message", [
    (lambda p: setattr(p, "rotation", p.rotation[:-1]), r"pose.rotation must have shape"),
    (lambda p: p.translation.__setitem__((0, 0), np.nan), r"pose.translation has a value that is not finite"),
    (lambda p: p.scale.__setitem__((1, slice(0, 2)), (np.inf, -np.inf)), r"pose.scale has a value that is not finite"),
    (lambda p: p.rotation.__setitem__(3, [0, 0, 0, 2.0]), r"node 3 is not a unit quaternion"),
])
def test_bad_poses_say_what_is_wrong(character, change, message):
    """Each in one line, and without a numpy warning before it (the fast check of a
    good pose takes bounds, which carry NaN and infinities without complaint)."""
    pose = character.rest_pose()
    change(pose)
    with pytest.raises(ValueError, match=message), warnings.catch_warnings():
        warnings.simplefilter("error")
        character.evaluate(pose, Lighting.preset("sky"))


def test_bad_lighting_frames_and_joint_names_say_what_is_wrong(character):
    pose = character.rest_pose()
    with pytest.raises(ValueError, match=r"lighting must be a Lighting or RGB SH coefficients of shape"):
        character.evaluate(pose, np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"lighting has a coefficient that is not finite"), warnings.catch_warnings():
        warnings.simplefilter("error")
        character.evaluate(pose, np.array([[np.inf, 0, 0], [-np.inf, 0, 0], [0, 0, 0], [0, 0, 0]]))
    frame = character.new_frame()
    frame.radiance = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError, match=r"frame.radiance must have shape"):
        character.evaluate(pose, Lighting.preset("sky"), out=frame)
    with pytest.raises(ValueError, match=r"no skeleton node 'tail'"):
        character.pose(rotations={"tail": [0, 0, 0, 1]})


def test_sh_rotation_buffers_match_rotate_sh_at_random_turns_and_the_poles():
    rotation = ShRotation(5)
    coefficients = np.random.default_rng(3).normal(size=(25, 3))
    turns = list(Rotation.random(20, random_state=4).as_matrix()) + [np.eye(3), np.diag([-1.0, 1.0, -1.0])]
    for turn in turns:
        out = np.empty_like(coefficients)
        rotation.rotate(coefficients, turn, out)
        np.testing.assert_allclose(out, rotate_sh(coefficients.T, turn, 5).T, atol=1e-10)


def test_the_gpu_skins_and_shades_each_vertex_as_the_cpu_does(character):
    renderer = Renderer(character, size=(64, 48))
    try:
        for clip, t, light in (("wave", 0.7, "sky"), ("crouch", 1.2, "studio")):
            pose = character.clips[clip].sample(t)
            frame = character.evaluate(pose, Lighting.preset(light, order=4))
            renderer.set_pose(pose)
            renderer.set_weights(frame.weights)
            positions, normals, radiance = renderer.capture()
            np.testing.assert_allclose(positions, frame.positions, atol=1e-5)
            np.testing.assert_allclose(normals, frame.normals, atol=1e-4)
            relative = np.abs(radiance - frame.radiance) / np.maximum(np.abs(frame.radiance), 1e-3)
            assert relative.max() <= 1e-3
        image = renderer.render(np.eye(4))
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    finally:
        renderer.release()
