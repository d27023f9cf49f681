"""The runtime frame: shading is the transfer times the light turned into the character
frame, independent of where the character stands; a crowd is its instances evaluated
one by one; and the GPU agrees, instance by instance."""

import tracemalloc
import warnings

import numpy as np
import pytest
from scipy.ndimage import binary_dilation
from scipy.spatial.transform import Rotation

from artprt.runtime.rig import Rig
from artprt.runtime.character import blend_poses
from artprt.runtime.lighting import Lighting
from artprt.runtime.render import Renderer
from artprt.runtime.sh import rotate_sh
from artprt.preview.camera import Camera
from artprt.preview.pictures import unshadowed_radiance


def evaluated(character, pose, light):
    """One instance of ``pose`` shaded under ``light``."""
    instance = character.new_instances()
    instance.poses[0].assign(pose)
    return character.evaluate(instance, light)


def turned_pose(character, turn, t=0.6):
    """The wave pose with the whole character turned by ``turn`` about its root."""
    pose = character.clips["wave"].sample(t)
    root = character.skeleton.root_joint
    pose.rotation[root] = (turn * Rotation.from_quat(pose.rotation[root])).as_quat()
    return pose


def test_radiance_is_the_transfer_times_the_light_in_the_character_frame(character):
    light = Lighting.preset("sky", order=4)
    pose = turned_pose(character, Rotation.from_euler("y", 70, degrees=True))
    instance = evaluated(character, pose, light)
    to_scene = instance.character_frames[0, :3, :3]
    local = rotate_sh(light.coefficients.T, to_scene.T, 4).T  # L(R ω) as a function of ω
    expected = character.albedo / np.pi * (character.transfer(pose).astype(np.float64) @ local)
    radiance = instance.radiance[0]
    np.testing.assert_allclose(radiance, expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())
    positions, normals = Rig(character.skeleton, character.mesh).skin(pose)
    np.testing.assert_array_equal(instance.positions[0], positions)
    np.testing.assert_array_equal(instance.normals[0], normals)
    assert radiance.min() > -0.1 * radiance.max()  # SH ringing stays small


def test_turning_the_character_and_the_light_together_changes_nothing(character):
    light = Lighting.preset("studio", order=4)
    turn = Rotation.from_euler("yx", [120, 25], degrees=True)
    still = evaluated(character, turned_pose(character, Rotation.identity()), light)
    moved = evaluated(character, turned_pose(character, turn), light.rotated(turn.as_matrix()))
    np.testing.assert_allclose(moved.radiance, still.radiance, atol=2e-5 * np.abs(still.radiance).max())
    origin = still.character_frames[0, :3, 3]  # the root turned in place
    np.testing.assert_allclose(moved.positions[0], turn.apply(still.positions[0] - origin) + origin, atol=1e-5)


@pytest.mark.parametrize("model", ["global basis", "joint blocks"])
def test_a_placed_and_turned_instance_under_a_light_turned_with_it_is_shaded_the_same(request, model):
    """An instance's placement moves its vertices, and the light is seen relative to it."""
    character = request.getfixturevalue("character" if model == "global basis" else "blocks_character")
    light, turn = Lighting.preset("sky", order=4), Rotation.from_euler("y", 80, degrees=True)
    crowd = character.new_instances(2)
    character.sample(crowd, "wave", 0.9)
    crowd.placements[1, :3, :3] = turn.as_matrix()
    crowd.placements[1, :3, 3] = (3.0, 0.0, -1.0)
    character.evaluate(crowd, [light, light.rotated(turn.as_matrix())])
    np.testing.assert_allclose(crowd.positions[1], turn.apply(crowd.positions[0]) + (3.0, 0.0, -1.0), atol=1e-5)
    np.testing.assert_allclose(crowd.radiance[1], crowd.radiance[0], atol=2e-5 * np.abs(crowd.radiance).max())


def test_a_light_of_another_order_is_truncated_or_padded(character):
    pose = character.clips["walk"].sample(0.3)
    sky = Lighting.preset("sky", order=6)
    low = Lighting(sky.coefficients[:4])
    np.testing.assert_allclose(evaluated(character, pose, sky).radiance,
                               evaluated(character, pose, Lighting(sky.coefficients[:16])).radiance, rtol=1e-6)
    padded = np.zeros((16, 3))
    padded[:4] = low.coefficients
    np.testing.assert_allclose(evaluated(character, pose, low).radiance, evaluated(character, pose, padded).radiance,
                               rtol=1e-6)


@pytest.mark.parametrize("model", ["global basis", "joint blocks"])
def test_a_crowd_equals_its_instances_evaluated_one_by_one(request, model):
    """Each instance with its own clip, time, placement and light, in one call."""
    character = request.getfixturevalue("character" if model == "global basis" else "blocks_character")
    count, names = 7, list(character.clips)
    clips, times = [names[i % len(names)] for i in range(count)], np.linspace(0.05, 1.6, count)
    lights = [Lighting.preset("sky", order=4).rotated_about_y(a) for a in np.linspace(0, 5, count)]
    crowd = character.new_instances(count)
    crowd.placements[:, :3, 3] = np.arange(count)[:, None] * (1.5, 0.0, 0.5)
    character.sample(crowd, clips, times)
    character.evaluate(crowd, lights)
    one = character.new_instances()
    for i in range(count):
        character.clips[clips[i]].sample(times[i], out=one.poses[0])
        one.placements[0] = crowd.placements[i]
        character.evaluate(one, lights[i])
        for name in ("positions", "normals", "radiance"):
            single, batched = getattr(one, name)[0], getattr(crowd, name)[i]
            assert np.abs(batched - single).max() <= 1e-5 * np.abs(single).max(), (name, i)
        for name in ("palette", "features", "weights"):
            single, batched = getattr(one, name)[..., 0, :, :] if name == "weights" else getattr(one, name)[0], \
                (getattr(crowd, name)[:, i] if name == "weights" else getattr(crowd, name)[i])
            assert np.abs(batched - single).max() <= 1e-5 * max(np.abs(single).max(), 1e-12), (name, i)


@pytest.mark.parametrize("model", ["global basis", "joint blocks"])
def test_evaluate_reuses_the_instances_and_shading_allocates_nothing_of_mesh_size(request, model):
    character = request.getfixturevalue("character" if model == "global basis" else "blocks_character")
    light, crowd = Lighting.preset("sky", order=4), character.new_instances(4)
    character.sample(crowd, "wave", [0.1, 0.4, 0.7, 1.0])
    radiance = crowd.radiance
    assert character.evaluate(crowd, light) is crowd and crowd.radiance is radiance

    def peak(run):
        tracemalloc.start()
        run()
        result = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return result

    def skinning():
        character.joint_matrices(crowd)
        character.skin(crowd)

    skinned, whole = peak(skinning), peak(lambda: character.evaluate(crowd, light))
    one_buffer = crowd.radiance[0].nbytes
    assert whole - skinned < one_buffer / 8, (whole, skinned, one_buffer)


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
    assert np.isfinite(evaluated(character, built, Lighting.preset("overcast", order=4)).radiance).all()


@pytest.mark.parametrize("change, message", [
    (lambda p: setattr(p, "rotation", p.rotation[:, :-1]), r"instances.poses.rotation: must have shape"),
    (lambda p: p.translation.__setitem__((0, 0, 0), np.nan), r"instances.poses.translation of node 0 \(.*\) of instance 0: has a value that is not finite"),
    (lambda p: p.scale.__setitem__((0, 1, slice(0, 2)), (np.inf, -np.inf)),
     r"instances.poses.scale of node 1 \(.*\) of instance 0: has a value that is not finite"),
    (lambda p: p.rotation.__setitem__((1, 3), [0, 0, 0, 2.0]), r"instances.poses.rotation of node 3 \(.*\) of instance 1: is not a unit quaternion"),
])
def test_bad_poses_say_what_is_wrong(character, change, message):
    """Each in one line, and without a numpy warning before it (the fast check of a
    good pose takes bounds, which carry NaN and infinities without complaint)."""
    crowd = character.new_instances(2)
    change(crowd.poses)
    with pytest.raises(ValueError, match=message), warnings.catch_warnings():
        warnings.simplefilter("error")
        character.evaluate(crowd, Lighting.preset("sky"))


def test_bad_lighting_instances_clips_and_joint_names_say_what_is_wrong(character, blocks_character):
    crowd = character.new_instances(2)
    with pytest.raises(ValueError, match=r"lighting: must be a Lighting or RGB SH coefficients of shape"):
        character.evaluate(crowd, np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"or \(2, n², 3\) for one per instance, got shape \(3, 16, 3\)"):
        character.evaluate(crowd, np.zeros((3, 16, 3)))
    with pytest.raises(ValueError, match=r"lighting: has a coefficient that is not finite"), warnings.catch_warnings():
        warnings.simplefilter("error")
        character.evaluate(crowd, np.array([[np.inf, 0, 0], [-np.inf, 0, 0], [0, 0, 0], [0, 0, 0]]))
    crowd.radiance = np.zeros((2, 3, 3), np.float32)
    with pytest.raises(ValueError, match=r"instances.radiance: must have shape"):
        character.evaluate(crowd, Lighting.preset("sky"))
    crowd = character.new_instances(2)
    crowd.radiance = np.zeros(crowd.radiance.shape, np.float32)  # the right shape, not vertex-major
    with pytest.raises(ValueError, match=r"instances.radiance: must be the buffer it was made with"):
        character.evaluate(crowd, Lighting.preset("sky"))
    with pytest.raises(ValueError, match=r"instances: belong to .*, not to this character"):
        blocks_character.evaluate(character.new_instances(2), Lighting.preset("sky"))
    crowd = character.new_instances(2)
    with pytest.raises(ValueError, match=r"clips: .* has no clip 'fly'"):
        character.sample(crowd, "fly", 0.0)
    with pytest.raises(ValueError, match=r"clips\[1\]: clip index 7 is not one of this character's \(instance 1\): indices run from 0 to 3"):
        character.sample(crowd, [0, 7], 0.0)
    with pytest.raises(ValueError, match=r"times: give one time .* one per instance \(2\), got shape \(3,\)"):
        character.sample(crowd, "walk", [0.0, 0.1, 0.2])
    crowd.placements[1, 0, 3] = np.inf
    with pytest.raises(ValueError, match=r"instances.placements\[1\]: has a value that is not finite \(instance 1\)"):
        character.evaluate(crowd, Lighting.preset("sky"))
    crowd = character.new_instances(2)
    crowd.poses = character.rest_pose().stacked(1)
    with pytest.raises(ValueError, match=r"instances.poses: must be 2 stacked float64 poses"):
        character.evaluate(crowd, Lighting.preset("sky"))
    crowd = character.new_instances(2)
    with pytest.raises(ValueError, match=r"clips: give one clip .* one per instance \(2\), got 3"):
        character.sample(crowd, ["walk"] * 3, 0.0)
    with pytest.raises(ValueError, match=r"times\[1\] \(instance 1\): nan is not finite"):
        character.sample(crowd, "walk", [0.0, np.nan])
    with pytest.raises(ValueError, match=r"rotations\['tail'\]: .* has no skeleton node 'tail'"):
        character.pose(rotations={"tail": [0, 0, 0, 1]})
    with pytest.raises(ValueError, match=r"count: an instance count must be a positive integer"):
        character.new_instances(0)


FIXTURES = {"global basis": "character", "joint blocks": "blocks_character", "no prior": "plain_character"}


def prior_radiance(character, crowd):
    """``(I, V, 3)``: what the capsule prior adds to each instance's radiance (CPU)."""
    part = np.zeros((character.mesh.vertex_count, crowd.count, 3), np.float32)
    character.prior.add_radiance(crowd.positions, crowd.normals, crowd.palette, crowd.world_lights, part)
    return part.transpose(1, 0, 2) * character.albedo_over_pi


@pytest.mark.parametrize("model", FIXTURES)
def test_the_gpu_skins_and_shades_every_instance_as_the_cpu_does(request, model):
    """One instanced draw: per-vertex results read back (transform feedback) equal the
    CPU's for every instance, PRT (the capsule prior included, or an asset without one)
    and unshadowed shading alike."""
    character = request.getfixturevalue(FIXTURES[model])
    assert (character.prior is None) == (model == "no prior")
    crowd = character.new_instances(3)
    crowd.placements[:, :3, 3] = [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 1.0, -2.0)]
    character.sample(crowd, ["wave", "crouch", "walk"], [0.7, 1.2, 0.4])
    lights = [Lighting.preset(name, order=4) for name in ("sky", "studio", "overcast")]
    character.evaluate(crowd, lights)
    renderer = Renderer(character, size=(64, 48), instances=3)
    try:
        renderer.show(crowd)
        positions, normals, radiance = renderer.capture()
        np.testing.assert_allclose(positions, crowd.positions, atol=1e-5)
        np.testing.assert_allclose(normals, crowd.normals, atol=1e-4)
        # relative, but not below 1e-2: where the model cancels the prior, float32 rounding
        # of either (a few 1e-6 of their size) is all that is left
        error = np.abs(radiance - crowd.radiance) / np.maximum(np.abs(crowd.radiance), 1e-2)
        assert error.max() <= 1e-3
        if character.prior is not None:  # a shader that left the prior out would be this far off
            assert np.abs(prior_radiance(character, crowd)).max() > 100 * np.abs(radiance - crowd.radiance).max()
        renderer.set_unshadowed(crowd.world_lights)
        unshadowed = np.stack([unshadowed_radiance(character, crowd, i) for i in range(3)])
        assert (np.abs(renderer.capture()[2] - unshadowed) / np.maximum(np.abs(unshadowed), 1e-3)).max() <= 1e-3
        image = renderer.render(np.eye(4))
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    finally:
        renderer.release()


def test_the_gpu_adds_the_prior_to_the_full_models_per_vertex_shading(tmp_path):
    """The full linear model (no vertex basis: per-vertex weights drawn as they are) with a
    capsule prior, on a rig of flat triangles: transform feedback reads back the CPU's
    radiance, the prior included."""
    from rigs import bend_rig

    from artprt.exporter.export import ExportOptions, export
    from artprt.runtime import Character

    export(bend_rig(tmp_path), tmp_path / "bend.prt", ExportOptions(rays=16, fps=10, augment=0, pca="none"),
           progress=False)
    character = Character.load(tmp_path / "bend.prt")
    assert character.prior is not None and character.model.vertex_components == character.mesh.vertex_count
    crowd = character.new_instances(2)
    crowd.placements[1, :3, 3] = (1.0, 0.0, 0.0)
    character.sample(crowd, "bend", [0.3, 0.7])
    character.evaluate(crowd, [Lighting.preset("sky", order=4), Lighting.preset("studio", order=4)])
    renderer = Renderer(character, size=(32, 32), instances=2)
    try:
        renderer.show(crowd)
        radiance = renderer.capture()[2]
    finally:
        renderer.release()
    error = np.abs(radiance - crowd.radiance)
    assert (error / np.maximum(np.abs(crowd.radiance), 1e-2)).max() <= 1e-3
    assert np.abs(prior_radiance(character, crowd)).max() > 100 * error.max()


def test_evaluate_weights_poses_every_instances_capsules_as_the_prior_poses_one(character, plain_character):
    """The GPU path's posed capsules (one batched call for the crowd) are each instance's
    ``Capsules.posed``, a placement's scale scaling the radii; an asset without a prior
    has none."""
    crowd = character.new_instances(4)
    crowd.placements[:, :3, :3] *= np.array([1.0, 2.0, 0.5, 1.0])[:, None, None]
    crowd.placements[:, :3, 3] = np.arange(4)[:, None] * (1.0, 0.0, -0.5)
    character.sample(crowd, ["wave", "wave", "crouch", "walk"], [0.5, 0.5, 0.9, 1.3])
    character.evaluate_weights(crowd, Lighting.preset("sky", order=4))
    packed = crowd.posed_capsules.packed
    assert packed.shape == (4, character.prior.capsule_count, 8) and packed.dtype == np.float32
    for i in range(4):
        ends, radii = character.prior.capsules.posed(crowd.palette[i])
        np.testing.assert_allclose(packed[i, :, :3], ends[:, 0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(packed[i, :, 4:7], ends[:, 1], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(packed[i, :, 3], radii, rtol=1e-6)
        np.testing.assert_array_equal(packed[i, :, 7], character.prior.capsules.joints)
    np.testing.assert_allclose(packed[1, :, 3], 2.0 * packed[0, :, 3], rtol=1e-6)  # the same pose, scaled by 2
    assert plain_character.new_instances(2).posed_capsules is None


def test_an_instance_at_a_known_offset_renders_where_the_cpu_puts_it(character):
    """Two instances a known distance apart, drawn in one flat colour: the pixels drawn
    are those the CPU's positions project to (within a pixel), for each instance."""
    crowd = character.new_instances(2)
    crowd.placements[1, :3, 3] = (1.6, 0.0, 0.0)
    character.sample(crowd, "walk", 0.3)
    character.evaluate(crowd, Lighting.preset("studio", order=4))
    size = (160, 90)
    view = Camera.around(crowd.positions, size).view_projection(0.0)
    renderer = Renderer(character, size=size, instances=2, samples=1)
    try:
        renderer.set_palette(crowd.palette)
        renderer.set_vertex_radiance(np.ones((character.mesh.vertex_count, 3)))
        drawn = renderer.render(view, background=(0.0, 0.0, 0.0), textured=False).max(axis=2) > 0
    finally:
        renderer.release()
    projected = [projected_pixels(points, view, size) for points in crowd.positions]
    assert projected[0].any() and projected[1].any() and not (projected[0] & projected[1]).any()
    near = binary_dilation(projected[0] | projected[1], iterations=2)
    assert not (drawn & ~near).any()  # nothing is drawn where no vertex lies
    for pixels in projected:
        assert binary_dilation(drawn)[pixels].mean() > 0.99  # and each instance's vertices are drawn


def projected_pixels(points, view, size):
    """The pixels ``(H, W)`` that scene-space ``points`` project to (first row at the top)."""
    clip = np.c_[points, np.ones(len(points))] @ view.T
    x, y = (clip[:, :2] / clip[:, 3:] * 0.5 + 0.5).T * np.array(size)[:, None]
    mask = np.zeros(size[::-1], bool)
    inside = (0 <= x) & (x < size[0]) & (0 <= y) & (y < size[1])
    mask[size[1] - 1 - y[inside].astype(int), x[inside].astype(int)] = True
    return mask
