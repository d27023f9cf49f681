"""The runtime as an engine uses it: read-only character data shared by threads, the
runtime's own BLAS thread policy, clips that loop and blend per instance, CPU buffers
only for the CPU path, and every stage refusing wrong input with a ValueError that
names the argument (and the instance)."""

import threading
import tracemalloc
from types import MappingProxyType

import numpy as np
import pytest
from threadpoolctl import ThreadpoolController

from artprt.runtime import Character, Clip, Lighting, blend_poses
from artprt.runtime.frozen import Frozen
from artprt.runtime.threads import blas_threads, runtime_threads, set_blas_threads
from artprt.runtime.transfer_model import BlockTransferModel


def reachable(value, path="character", seen=None):
    """Every (path, part) of a character's data, depth first."""
    seen = set() if seen is None else seen
    if id(value) in seen or isinstance(value, (str, bytes, int, float, bool, type(None), np.generic)):
        return
    seen.add(id(value))
    yield path, value
    if isinstance(value, Frozen):
        for name, item in vars(value).items():
            yield from reachable(item, f"{path}.{name}", seen)
    elif isinstance(value, (dict, MappingProxyType)):
        for key, item in value.items():
            yield from reachable(item, f"{path}[{key!r}]", seen)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            yield from reachable(item, f"{path}[{i}]", seen)


@pytest.mark.parametrize("model", ["global basis", "joint blocks"])
def test_every_array_attribute_and_mapping_of_a_loaded_character_refuses_to_change(request, model):
    character = request.getfixturevalue("character" if model == "global basis" else "blocks_character")
    kinds = {"array": 0, "attribute": 0, "mapping": 0, "list": 0}
    for path, part in reachable(character):
        if isinstance(part, np.ndarray):
            kinds["array"] += 1
            if part.size:
                with pytest.raises(ValueError, match="read-only"):
                    part.flat[0] = part.flat[0]
                with pytest.raises(ValueError, match="read-only"):
                    part *= 1
        elif isinstance(part, Frozen):
            for name in list(vars(part)):
                kinds["attribute"] += 1
                with pytest.raises(AttributeError, match="cannot be rebound"):
                    setattr(part, name, None)
                with pytest.raises(AttributeError, match="cannot be deleted"):
                    delattr(part, name)
            with pytest.raises(AttributeError):
                part.added = 1
        elif isinstance(part, dict) or isinstance(part, MappingProxyType):
            kinds["mapping"] += 1
            with pytest.raises(TypeError):
                part["added"] = 1
            for mutate in ("clear", "popitem", "update", "setdefault"):
                if hasattr(part, mutate):
                    with pytest.raises(TypeError):
                        getattr(part, mutate)({}) if mutate == "update" else getattr(part, mutate)(*(
                            ["added"] if mutate == "setdefault" else []))
        elif isinstance(part, list):
            kinds["list"] += 1
            with pytest.raises(TypeError):
                part.append(1)
            with pytest.raises(TypeError):
                part[:0] = [1]
        else:
            assert isinstance(part, tuple), (path, type(part))
    assert kinds["array"] > 60 and kinds["attribute"] > 100 and kinds["mapping"] > 5, kinds
    # what got in the way before: halving the basis halved every instance's radiance
    basis = character.model.basis if model == "joint blocks" else character.model.vertex_basis
    with pytest.raises(ValueError, match="read-only"):
        basis *= 0.5
    with pytest.raises(TypeError):
        character.clips["walk"] = character.clips["wave"]
    with pytest.raises(TypeError):
        character.metadata["source"]["file"] = "other.glb"
    assert isinstance(character.metadata["training_clips"], list)  # still JSON to the tools that read it


def test_threads_evaluating_separate_instances_give_the_serial_results_bit_for_bit(blocks_character):
    character, light = blocks_character, Lighting.preset("sky", order=4)
    names, frames, count = list(blocks_character.clips), 12, 4
    lights = [light.rotated_about_y(a) for a in np.linspace(0, 6, frames)]

    def run(seed, results):
        crowd = character.new_instances(3)
        for k in range(frames):
            character.sample(crowd, [names[(seed + i) % len(names)] for i in range(3)], 0.1 * k + 0.3 * seed,
                             wrap="loop")
            character.evaluate(crowd, lights[k])
            results.append((crowd.radiance.copy(), crowd.positions.copy(), crowd.weights.copy()))

    serial = []
    for seed in range(count):
        serial.append([])
        run(seed, serial[-1])
    threaded = [[] for _ in range(count)]
    workers = [threading.Thread(target=run, args=(seed, threaded[seed])) for seed in range(count)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=300)
    for seed in range(count):
        assert len(threaded[seed]) == frames
        for alone, together in zip(serial[seed], threaded[seed]):
            for a, b in zip(alone, together):
                assert np.array_equal(a, b)


def blas():
    return ThreadpoolController().select(user_api="blas")


def blas_counts():
    return [info["num_threads"] for info in blas().info()]


def test_the_runtime_runs_its_stages_on_one_blas_thread_and_gives_the_callers_count_back(blocks_character,
                                                                                       monkeypatch):
    character, seen = blocks_character, []
    fold = BlockTransferModel.fold

    def watched(self, *args):
        seen.append(blas_counts())
        return fold(self, *args)

    monkeypatch.setattr(BlockTransferModel, "fold", watched)
    crowd = character.new_instances(2)
    with blas().limit(limits=3):  # the caller's environment: more than one thread
        character.evaluate(crowd, Lighting.preset("sky"))
        character.block_weights(crowd)
        assert blas_counts() == [3] * len(blas_counts())  # restored after each call
        previous = set_blas_threads(None)  # an engine that manages threads itself
        try:
            character.block_weights(crowd)
        finally:
            set_blas_threads(previous)
    assert blas_threads() == 1
    assert seen[0] == seen[1] == [1] * len(seen[0]) and seen[2] == [3] * len(seen[0])


def test_stages_in_several_threads_at_once_never_restore_each_others_setting():
    """The count is set when the first stage starts and restored when the last ends: a
    stage that ends in another thread while this one runs leaves it alone."""
    inside = []

    def stage():
        with runtime_threads():
            inside.append(blas_counts())

    with blas().limit(limits=2):
        with runtime_threads():
            worker = threading.Thread(target=stage)
            worker.start()
            worker.join(timeout=30)
            assert blas_counts() == [1] * len(blas_counts())  # the other stage ended: still one thread
        assert blas_counts() == [2] * len(blas_counts()) and inside[0] == [1] * len(inside[0])
    with pytest.raises(ValueError, match="blas threads must be a positive integer or None"):
        set_blas_threads(0)


def test_a_looping_crowd_returns_to_its_first_pose_after_one_period_and_ping_pong_turns_back(character):
    names = list(character.clips)
    count = 2 * len(names)
    clips = [names[i % len(names)] for i in range(count)]
    durations = np.array([character.clips[name].duration for name in clips])
    phases = np.linspace(0.0, 0.9, count) * durations
    crowd, later = character.new_instances(count), character.new_instances(count)
    character.sample(crowd, clips, phases, wrap="loop")
    character.sample(later, clips, phases + durations, wrap="loop")
    for path in ("translation", "rotation", "scale"):
        np.testing.assert_allclose(getattr(later.poses, path), getattr(crowd.poses, path), atol=1e-6)
    character.sample(later, clips, 3 * durations, wrap="loop")  # a whole number of periods: the first pose
    character.sample(crowd, clips, 0.0)
    np.testing.assert_allclose(later.poses.rotation, crowd.poses.rotation, atol=1e-6)
    before, after = character.new_instances(count), character.new_instances(count)
    character.sample(before, clips, durations - 0.2 * durations, wrap="ping-pong")
    character.sample(after, clips, durations + 0.2 * durations, wrap="ping-pong")
    np.testing.assert_allclose(after.poses.rotation, before.poses.rotation, atol=1e-6)
    character.sample(after, clips, 1.7 * durations, wrap=["clamp", "loop"] * len(names))
    character.sample(before, clips, [d if i % 2 == 0 else 0.7 * d for i, d in enumerate(durations)])
    np.testing.assert_allclose(after.poses.rotation, before.poses.rotation, atol=1e-6)
    one = character.clips[clips[1]].sample(phases[1] + 2 * durations[1], wrap="loop")
    np.testing.assert_allclose(one.rotation, crowd_pose(character, clips, phases, "loop")[1].rotation, atol=1e-6)


def crowd_pose(character, clips, times, wrap):
    crowd = character.new_instances(len(clips))
    character.sample(crowd, clips, times, wrap=wrap)
    return crowd.poses


def same_rotations(a, b, atol=1e-9):
    """Quaternions equal up to sign, row by row."""
    return np.allclose(np.abs(np.einsum("...i,...i->...", a, b)), 1.0, atol=atol)


def test_a_blended_instance_at_weight_0_and_1_equals_each_clip_alone(character):
    crowd = character.new_instances(3)
    character.sample(crowd, "walk", [0.2, 0.5, 1.3], wrap="loop")
    character.blend(crowd, ["wave", "crouch", "reach"], [0.4, 0.9, 2.5], [0.0, 1.0, 0.5], wrap="loop")
    walk = crowd_pose(character, ["walk"] * 3, [0.2, 0.5, 1.3], "loop")
    other = crowd_pose(character, ["wave", "crouch", "reach"], [0.4, 0.9, 2.5], "loop")
    np.testing.assert_allclose(crowd.poses[0].rotation, walk[0].rotation, atol=1e-12)
    np.testing.assert_array_equal(crowd.poses[0].translation, walk[0].translation)
    assert same_rotations(crowd.poses[1].rotation, other[1].rotation)
    np.testing.assert_array_equal(crowd.poses[1].translation, other[1].translation)
    halfway = blend_poses(walk[2], other[2], 0.5)
    np.testing.assert_allclose(crowd.poses[2].rotation, halfway.rotation, atol=1e-12)
    assert not same_rotations(halfway.rotation, walk[2].rotation, 1e-3)
    character.evaluate(crowd, Lighting.preset("sky"))  # and the blend is a pose to draw
    alone = character.new_instances()
    alone.poses[0].assign(other[1])
    character.evaluate(alone, Lighting.preset("sky"))
    np.testing.assert_allclose(crowd.positions[1], alone.positions[0], atol=1e-6)
    ragdoll = character.pose(rotations={"forearm.L": [0.0, 0.0, 0.5, 0.8660254]}, base=walk[0])
    character.sample(crowd, "walk", [0.2, 0.5, 1.3], wrap="loop")
    character.blend_toward(crowd, ragdoll, [1.0, 0.0, 0.0])
    assert same_rotations(crowd.poses[0].rotation, ragdoll.rotation)
    np.testing.assert_allclose(crowd.poses[1].rotation, walk[1].rotation, atol=1e-12)


def test_a_gpu_path_crowd_makes_no_cpu_vertex_buffers_until_a_cpu_stage_asks(blocks_character):
    character, light = blocks_character, Lighting.preset("sky")
    warm = character.new_instances(8)
    character.sample(warm, "walk", 0.3)
    character.evaluate_weights(warm, light)
    tracemalloc.start()
    crowd = character.new_instances(8)
    character.sample(crowd, "walk", np.linspace(0, 1, 8), wrap="loop")
    character.evaluate_weights(crowd, light)
    held = tracemalloc.get_traced_memory()[0]
    assert not crowd.has_vertex_buffers
    character.skin(crowd)
    assert crowd.has_vertex_buffers and crowd.positions.shape == (8, character.mesh.vertex_count, 3)
    character.shade(crowd)
    grown = tracemalloc.get_traced_memory()[0] - held
    tracemalloc.stop()
    vertex_bytes = 8 * character.mesh.vertex_count * 3 * 4  # one (I, V, 3) float32 buffer
    assert grown > 3 * vertex_bytes, (grown, vertex_bytes)  # what the GPU path did not hold
    whole = character.new_instances(8)
    character.sample(whole, "walk", np.linspace(0, 1, 8), wrap="loop")
    character.evaluate(whole, light)
    np.testing.assert_array_equal(crowd.radiance, whole.radiance)
    assert crowd.vertex_radiance.flags.c_contiguous and crowd.vertex_radiance.shape == (
        character.mesh.vertex_count, 8, 3)


def two_loads(sample_asset):
    return Character.load(sample_asset[0]), Character.load(sample_asset[0])


@pytest.mark.parametrize("stage", ["sample", "blend", "joint_matrices", "pose_features", "light", "block_weights",
                                   "skin", "shade", "evaluate_weights", "evaluate"])
def test_each_stage_called_alone_refuses_another_characters_instances_and_what_is_not_instances(
        sample_asset, stage):
    character, again = two_loads(sample_asset)
    arguments = {"sample": ("walk", 0.0), "blend": ("walk", 0.0, 0.5), "light": (Lighting.preset("sky"),),
                 "evaluate_weights": (Lighting.preset("sky"),), "evaluate": (Lighting.preset("sky"),)}
    run = getattr(character, stage)
    with pytest.raises(ValueError, match=r"^instances: belong to another load of sample_character.glb, not to this character"):
        run(again.new_instances(2), *arguments.get(stage, ()))
    with pytest.raises(ValueError, match=r"^instances: must be made by character.new_instances\(count\), got Pose"):
        run(character.rest_pose(), *arguments.get(stage, ()))


@pytest.mark.parametrize("stage, array, message", [
    ("joint_matrices", "palette", r"instances.palette: must have shape \(2, \d+, 4, 4\), got \(2, 3\)"),
    ("skin", "palette", r"instances.palette: must have shape"),
    ("pose_features", "features", r"instances.features: must have shape"),
    ("light", "block_lights", r"instances.block_lights: must have shape"),
    ("block_weights", "weights", r"instances.weights: must have shape"),
    ("shade", "weights", r"instances.weights: must have shape"),
])
def test_each_stage_called_alone_names_a_wrong_array(character, stage, array, message):
    crowd = character.new_instances(2)
    setattr(crowd, array, np.zeros((2, 3)))
    extra = (Lighting.preset("sky"),) if stage == "light" else ()
    with pytest.raises(ValueError, match=message):
        getattr(character, stage)(crowd, *extra)


def test_every_misuse_an_engine_met_ends_in_a_value_error_naming_the_argument(character):
    crowd = character.new_instances(2)
    with pytest.raises(ValueError, match=r"^rotations\[1 \('.*'\)\]: \[0.0, 0.0, 0.0, 0.0\] is no rotation"):
        character.pose(rotations={1: [0, 0, 0, 0]})
    with pytest.raises(ValueError, match=r"^rotations\['hips'\]: .* not finite"):
        character.pose(rotations={"hips": [0, 0, np.nan, 1]})
    with pytest.raises(ValueError, match=r"^clips\[1\]: 1.5 is not a clip \(instance 1\): give a name, a Clip or"):
        character.sample(crowd, [0, 1.5], 0.0)
    with pytest.raises(ValueError, match=r"^clips: give a clip .* got float 1.5"):
        character.sample(crowd, 1.5, 0.0)
    with pytest.raises(ValueError, match=r"^clips\[0\]: clip index -1 is not one of this character's "
                                         r"\(instance 0\): indices run from 0 to 3"):
        character.sample(crowd, [-1, 0], 0.0)
    with pytest.raises(ValueError, match=r"^clips\[0\]: clip 'Walk' is not one of sample_character.glb.s clips"):
        character.sample(crowd, [Clip("Walk", [], character.skeleton.rest), 0], 0.0)
    with pytest.raises(ValueError, match=r"^times\[1\] \(instance 1\): inf is not finite"):
        character.sample(crowd, "walk", [0.0, np.inf])
    with pytest.raises(ValueError, match=r"^times: must be numbers"):
        character.sample(crowd, "walk", "now")
    with pytest.raises(ValueError, match=r"^wrap: must be one of clamp, loop, ping-pong"):
        character.sample(crowd, "walk", 0.0, wrap="repeat")
    with pytest.raises(ValueError, match=r"^wrap\[1\]: must be one of .*, got 'bounce' \(instance 1\)"):
        character.sample(crowd, "walk", 0.0, wrap=["loop", "bounce"])
    with pytest.raises(ValueError, match=r"^weights\[1\] \(instance 1\): 1.5 is not a weight from 0 to 1"):
        character.blend(crowd, "wave", 0.0, [0.5, 1.5])
    with pytest.raises(ValueError, match=r"^weights: give one weight"):
        character.blend(crowd, "wave", 0.0, [0.5, 0.5, 0.5])
    crowd.poses.scale[1, 3] = 1e30  # finite, but no vertex skinned by it is
    with pytest.raises(ValueError, match=r"^instances.poses and instances.placements of instance 1: give joint "
                                         r"matrices with entries up to 1e\+30"):
        character.evaluate(crowd, Lighting.preset("sky"))
    crowd = character.new_instances(2)
    crowd.placements[1, 3, 0] = 0.5  # a projection, not a placement
    with pytest.raises(ValueError, match=r"^instances.placements\[1\]: is not affine: its last row must be 0, 0, 0, 1"):
        character.joint_matrices(crowd)
    crowd = character.new_instances(2)
    with pytest.raises(ValueError, match=r"^lighting: .* got the string 'sky': use Lighting.preset\('sky'\) or "
                                         r"load_lighting\('sky'\)"):
        character.evaluate(crowd, "sky")
    with pytest.raises(ValueError, match=r"^lighting: .* got NoneType"):
        character.light(crowd, None)
    with pytest.raises(ValueError, match=r"^lighting: has a coefficient that is not finite of instance 1"):
        character.evaluate(crowd, np.stack([np.zeros((16, 3)), np.full((16, 3), np.nan)]))
    crowd.poses.rotation[0, 2] = (0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"^instances.poses.rotation of node 2 \(.*\) of instance 0: is not a unit"):
        character.pose_features(crowd)
    crowd = character.new_instances(2)
    crowd.palette[0, 0, 0, 0] = np.nan  # an engine's own palette, skinned alone
    with pytest.raises(ValueError, match=r"^instances.palette of instance 0: give joint matrices with entries up to"):
        character.skin(crowd)
    with pytest.raises(ValueError, match=r"^pose: give one pose or 2 stacked"):
        character.blend_toward(crowd, character.rest_pose().stacked(3), 0.5)
