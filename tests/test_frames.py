"""Clip spans and the frames they give (EVALUATION.md's sampling)."""

import numpy as np
import pytest

from artprt.exporter import GltfError, load_character
from artprt.exporter.frames import ClipSpan, SpanError, parse_clip_list, parse_clip_span, select_samples
from artprt.exporter.options import OptionError
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import shared_asset


@pytest.fixture(scope="module")
def sample():
    return load_character(SAMPLE_PATH)


def times(character, text, **options):
    return np.array([f.time for f in select_samples(character, parse_clip_list(text), **options)])


def test_a_whole_clip_is_sampled_at_k_over_fps_with_both_ends(sample):
    np.testing.assert_allclose(times(sample, "wave"), np.arange(61) / 30)  # 2 s clip
    np.testing.assert_allclose(times(sample, "wave", fps=10), np.arange(21) / 10)


def test_percent_spans_split_a_clip_without_gap_or_overlap(sample):
    train, held_out = times(sample, "wave@0%:60%"), times(sample, "wave@60%:100%")
    assert train.max() < 1.2 <= held_out.min()
    np.testing.assert_allclose(np.concatenate([train, held_out]), times(sample, "wave"))
    assert held_out[-1] == 2.0  # END = 100 % keeps t = d


def test_second_spans_keep_start_up_to_before_end(sample):
    np.testing.assert_allclose(times(sample, "wave@0.5:1.0"), np.arange(15, 30) / 30)
    np.testing.assert_allclose(times(sample, "wave@1.5:"), np.arange(45, 61) / 30)
    frames = select_samples(sample, parse_clip_list("walk, wave@0:0.1"))
    assert [f.clip for f in frames] == ["walk"] * 31 + ["wave"] * 3


def test_stride_and_cap(sample):
    np.testing.assert_allclose(times(sample, "wave", stride=10), np.arange(0, 61, 10) / 30)
    both = select_samples(sample, parse_clip_list("walk,wave"), stride=10)
    assert [f.time for f in both if f.clip == "wave"][:2] == [0.0, 1 / 3]  # counted per clip
    capped = times(sample, "wave", max_frames=5)
    np.testing.assert_allclose(capped, [0, 0.5, 1.0, 1.5, 2.0])
    assert len(select_samples(sample, None)) == 31 + 61 + 61 + 61  # every clip by default


@pytest.mark.parametrize("text, message", [
    ("wave@1", "NAME@START:END"), ("@0:1", "NAME@START:END"), ("wave@1%:2", "both be seconds or both percent"),
    ("wave@2:1", "START < END"), ("wave@0%:150%", "END <= 100%"), ("wave@150%:", "START < 100%"),
    ("wave@a:1", "'a' is not a number"),
    ("wave@0:inf", "finite"), (" , ", "no clips"),
])
def test_bad_spans_say_what_is_wrong(text, message):
    with pytest.raises(ValueError, match=message):
        parse_clip_list(text)


@pytest.mark.parametrize("text, message", [
    ("wave@5:", "holds no frame at 30 fps"), ("wave@0:100", "END 100 s is past the clip's end"),
    ("wave@1.99:1.999", "holds no frame")])
def test_spans_that_cannot_mean_what_they_say_are_refused(sample, text, message):
    with pytest.raises(SpanError, match=message):
        select_samples(sample, parse_clip_list(text))


@pytest.mark.parametrize("options, message", [
    ({"fps": float("inf")}, "fps must be"), ({"fps": 0}, "fps must be"), ({"stride": 0}, "stride must be"),
    ({"max_frames": 0}, "max_frames must be")])
def test_frame_options_are_checked(sample, options, message):
    with pytest.raises(OptionError, match=message):
        select_samples(sample, None, **options)


def test_a_float32_clip_length_keeps_its_last_frame():
    duration = float(np.float32(10 / 3))  # 3.33333325: 30·d is 99.9999976
    span_times = ClipSpan("dance").times(duration, 30)
    assert len(span_times) == 101 and span_times[-1] == 100 / 30
    assert len(ClipSpan("dance", 50.0, 100.0, percent=True).times(duration, 30)) == 51


def test_unknown_clip_lists_the_clips(sample):
    with pytest.raises(GltfError, match="clips: walk, wave, crouch"):
        select_samples(sample, [ClipSpan("run")])


def test_spans_print_as_written():
    for text in ("wave", "wave@0.5:1", "animation_0@60%:100%", "a@b@1:"):
        assert str(parse_clip_span(text)) == text


def test_brainstem_standard_split():
    character = load_character(shared_asset("BrainStem.glb"))
    train = select_samples(character, parse_clip_list("animation_0@0%:60%"))
    held_out = select_samples(character, parse_clip_list("animation_0@60%:100%"))
    duration = character.clip("animation_0").duration
    assert len(train) + len(held_out) == int(np.floor(30 * duration)) + 1
    assert max(f.time for f in train) < 0.6 * duration <= min(f.time for f in held_out)


def test_robot_expressive_clips_keep_both_ends():
    character = load_character(shared_asset("RobotExpressive.glb"))
    dance = select_samples(character, parse_clip_list("Dance"))
    assert len(dance) == 101 and dance[-1].time >= character.clip("Dance").duration - 1e-6
