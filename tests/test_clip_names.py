"""Clip names with @, , and \\ in --clips, and frame selections counted before they are made."""

import time
from types import SimpleNamespace

import numpy as np
import pytest

from artprt.exporter.frames import MAX_SAMPLES, ClipSpan, SpanError, parse_clip_list, parse_clip_span, select_samples
from artprt.samples.playback import PlaybackError, clip_times

HOSTILE_NAMES = ["Hit,Heavy", "Run@Fast", "a\\b", "ends\\", "\\@,", "x@y@1:2", "tab\there"]


def clips(**durations):
    """A stand-in for a character: clips by name and duration, as select_samples reads them."""
    found = {name: SimpleNamespace(name=name, duration=d) for name, d in durations.items()}
    return SimpleNamespace(clips=found, clip=found.__getitem__)


@pytest.mark.parametrize("text, name", [
    ("Hit\\,Heavy", "Hit,Heavy"), ("Run\\@Fast", "Run@Fast"), ("a\\\\b", "a\\b"), ("a\\b", "a\\b"),
    ("Run\\@Fast@0:1", "Run@Fast"), ("a@b@0:1", "a@b"), ("walk", "walk")])
def test_a_backslash_puts_at_comma_and_backslash_into_a_name(text, name):
    assert parse_clip_span(text).name == name


def test_lists_split_at_commas_that_are_not_escaped():
    spans = parse_clip_list("Hit\\,Heavy@0:1, Run\\@Fast,walk@50%:")
    assert [(s.name, s.start, s.end, s.percent) for s in spans] == [
        ("Hit,Heavy", 0.0, 1.0, False), ("Run@Fast", 0.0, None, False), ("walk", 50.0, None, True)]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
@pytest.mark.parametrize("start, end, percent", [(0.0, None, False), (0.5, 2.0, False), (10.0, 60.0, True)])
def test_every_name_prints_as_a_span_that_parses_back(name, start, end, percent):
    """Assets record their training clips as text; evaluate parses them back."""
    span = ClipSpan(name, start, end, percent)
    assert parse_clip_list(",".join([str(span), str(span)])) == [span, span]


def test_an_unescaped_at_without_a_span_says_how_to_escape():
    with pytest.raises(SpanError, match=r"a \\ before @ or , makes it part of NAME"):
        parse_clip_span("Run@Fast")


def test_frames_of_a_huge_clip_are_counted_not_made():
    character = clips(long=1e7)
    start = time.perf_counter()
    frames = select_samples(character, None, fps=30, max_frames=3)
    assert [f.time for f in frames] == pytest.approx([0.0, 5e6, 1e7], rel=1e-5)
    assert time.perf_counter() - start < 0.5
    with pytest.raises(SpanError, match=f"300,000,[0-9,]+ frames at 30 fps, more than the {MAX_SAMPLES:,}.*'long'"):
        select_samples(character, None, fps=30)
    with pytest.raises(SpanError, match="too many frames to count"):
        select_samples(clips(endless=3e38), None, fps=1000, max_frames=2)


def test_counted_frames_are_the_frames_the_time_grid_gives():
    """The old selection made every time k / fps and kept the span's; the count must agree."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        duration, fps = float(np.float32(rng.uniform(0.01, 5))), float(rng.choice([7, 24, 30, 60, 29.97]))
        start, end = sorted(rng.uniform(0, duration, 2))
        span = ClipSpan("c", float(start), float(end) if rng.random() < 0.7 else None)
        eps = 1e-6 * max(1.0, duration)
        every = np.arange(np.floor(fps * (duration + eps)) + 1) / fps
        end = duration if span.end is None else span.end
        keep = (every >= span.start - eps) & ((every < end - eps) | (end >= duration - eps))
        if not keep.any():
            with pytest.raises(SpanError):
                span.times(duration, fps)
            continue
        np.testing.assert_array_equal(span.times(duration, fps), every[keep])


def test_playback_times_are_counted_too():
    np.testing.assert_allclose(clip_times(1e7, 30, 3), [0.0, 5e6, 1e7 - 1 / 30])
    np.testing.assert_allclose(clip_times(1.0, 4), [0, 0.25, 0.5, 0.75])
    assert clip_times(0.0, 30).tolist() == [0.0]  # a still clip: one frame
    with pytest.raises(PlaybackError, match="give --max-frames"):
        clip_times(1e7, 30)
