"""``artprt evaluate`` reads the clips an asset records; a garbled record is one line
naming the asset and the metadata key, not a bare span error or a traceback."""

import re
from types import SimpleNamespace

import pytest

from artprt.exporter.evaluate import EvaluateOptions, EvaluationError, evaluate, recorded_spans
from artprt.exporter.frames import ClipSpan
from artprt.format import read_asset, write_asset
from artprt.samples.sample_character import SAMPLE_PATH


def recorded(value, key="training_clips"):
    return recorded_spans(SimpleNamespace(metadata={key: value}), key, "a.prt")


def test_a_recorded_list_parses_back_to_its_spans():
    spans = [ClipSpan("walk"), ClipSpan("crouch", 0.0, 50.0, True), ClipSpan("a,b@c")]
    assert recorded([str(s) for s in spans]) == spans


@pytest.mark.parametrize("value", [None, []])
def test_no_record_means_none(value):
    assert recorded(value) is None


@pytest.mark.parametrize("key, value, message", [
    ("training_clips", ["walk@x:1"], r"^a\.prt: metadata\.training_clips: clip 'walk@x:1': 'x' is not a number$"),
    ("validation_clips", ["crouch@50%:10%"],
     r"^a\.prt: metadata\.validation_clips: clip 'crouch@50%:10%': the span must have 0 <= START < END$"),
    ("training_clips", [" , "], r"^a\.prt: metadata\.training_clips: no clips given$"),
    ("training_clips", "walk", r"^a\.prt: metadata\.training_clips: must be a list of clip spans, got str$"),
    ("validation_clips", ["walk", 3],
     r"^a\.prt: metadata\.validation_clips\[1\]: must be a clip span \(a string\), got int$"),
])
def test_a_garbled_record_names_the_asset_and_the_key(key, value, message):
    with pytest.raises(EvaluationError, match=message):
        recorded(value, key)


def test_evaluate_refuses_an_asset_whose_training_clips_are_garbled(sample_asset, tmp_path):
    asset = read_asset(sample_asset[0])
    garbled = tmp_path / "garbled.prt"
    write_asset(garbled, dict(asset.tensors), {**asset.metadata, "training_clips": ["walk@0:x"]})
    with pytest.raises(EvaluationError, match=rf"^{re.escape(str(garbled))}: metadata\.training_clips: clip 'walk@0:x': 'x' is not"):
        evaluate(SAMPLE_PATH, garbled, tmp_path / "r", EvaluateOptions(progress=False))
    assert not (tmp_path / "r").exists()
