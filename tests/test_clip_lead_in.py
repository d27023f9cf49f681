"""A clip whose keys start late: the seconds before its first key all hold that key's
pose, so only the last frame before it is kept and the keyed seconds are baked."""

import numpy as np
import pygltflib
import pytest

from artprt.exporter import load_character
from artprt.exporter.frames import ClipSpan, select_samples
from rigs import two_bone_rig, write
from helpers import artprt

FIRST_KEY = 20_000.0  # 600,000 frames of one pose at 30 fps before it, more than one run takes


def late_rig(tmp_path, other_channel_from=None):
    b = two_bone_rig(times=(FIRST_KEY, FIRST_KEY + 1.0))
    if other_channel_from is not None:  # a second channel, on the root, keyed from another time
        sampler = pygltflib.AnimationSampler(
            input=b.accessor(np.float32([[other_channel_from], [FIRST_KEY + 1.0]]), bounds=True),
            output=b.accessor(np.float32([[0, 0, 0], [0, 0.5, 0]])))
        b.gltf.animations[0].samplers.append(sampler)
        b.gltf.animations[0].channels.append(pygltflib.AnimationChannel(
            sampler=1, target=pygltflib.AnimationChannelTarget(node=0, path="translation")))
    return write(tmp_path, b)


def test_frames_before_the_first_key_are_dropped_but_the_last(tmp_path):
    character = load_character(late_rig(tmp_path))
    frames = select_samples(character, None, fps=30.0)
    times = np.array([f.time for f in frames])
    assert len(frames) == 32 and times[0] < FIRST_KEY <= times[1]
    assert times[-1] == pytest.approx(FIRST_KEY + 1.0)
    clip = character.clip("bend")
    lead, first = clip.sample(times[0]), clip.sample(FIRST_KEY)
    np.testing.assert_array_equal(lead.rotation, first.rotation)  # the lead-in holds the first key's pose


def test_a_span_inside_the_keys_is_kept_as_named(tmp_path):
    character = load_character(late_rig(tmp_path))
    frames = select_samples(character, [ClipSpan("bend", FIRST_KEY + 0.5)], fps=10.0)
    offsets = [round(f.time - FIRST_KEY, 3) for f in frames]  # START compares within 10⁻⁶ of the clip's length
    assert offsets[-1] == 1.0 and 0.25 <= offsets[0] <= 0.5 and len(offsets) == round(10 * (1.0 - offsets[0])) + 1


def test_a_channel_keyed_from_earlier_keeps_its_frames(tmp_path):
    character = load_character(late_rig(tmp_path, other_channel_from=FIRST_KEY - 40.0))
    frames = select_samples(character, None, fps=30.0)
    assert len(frames) == 30 * 41 + 2 and frames[1].time >= FIRST_KEY - 40.0 > frames[0].time


def test_bake_of_a_late_clip_bakes_its_keyed_second(tmp_path):
    output = tmp_path / "late.npz"
    result = artprt("bake", late_rig(tmp_path), "--rays", "8", "--no-cache", "--fps", "10", "-o", output)
    assert result.returncode == 0, result.stderr
    with np.load(output) as baked:
        assert len(baked["times"]) == 12 and baked["times"][1] == pytest.approx(FIRST_KEY)
