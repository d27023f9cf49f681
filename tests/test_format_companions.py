"""Floats that enter through a .prt's side doors: the ``.scale`` / ``.offset`` companions
of int8 tensors (finite, and decoding within float32) and numbers under any metadata
key (strict JSON, as a browser reads it). ``validate`` lists them (exit 1); a verified
read, as the runtime and ``play`` load, refuses them."""

import hashlib
import subprocess
import sys
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from prt_assets import block_tensors, joint_block_tensors, tiny_metadata, tiny_tensors

from artprt.format import FormatError, asset_bytes, encode, read_asset, validate_asset
from artprt.format.asset import PLACEHOLDER
from artprt.format.container import container_bytes
from artprt.format.metadata import CHECKSUM_KEY, DOCUMENT_KEY, dumps
from artprt.format.schema import match
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import artprt
from helpers import assert_one_line, rewritten

MODELS = {"model": (tiny_tensors, "model/vertex_basis"), "blocks": (block_tensors, "blocks/basis"),
          "joint_blocks": (joint_block_tensors, "joint_blocks/basis")}
FLOAT32_MAX = float(np.finfo(np.float32).max)


def with_companion(model, suffix, index, value):
    make, name = MODELS[model]
    tensors = make()
    companion = tensors[f"{name}{suffix}"].copy()
    companion.reshape(-1)[index % companion.size] = value
    tensors[f"{name}{suffix}"] = companion
    return tensors, f"{name}{suffix}"


def write(tmp_path, tensors, doc=None, name="case.prt"):
    path = tmp_path / name
    path.write_bytes(asset_bytes(tensors, doc or {**tiny_metadata(), "schema_version": "1.2"}))
    return path


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("suffix, value", [(".scale", np.inf), (".offset", -np.inf), (".offset", np.nan),
                                           (".scale", np.nan)])
def test_non_finite_companions_are_listed_and_refused(tmp_path, model, suffix, value):
    tensors, name = with_companion(model, suffix, 1, value)
    path = write(tmp_path, tensors)
    assert validate_asset(path) == [f"{path}: {name}: holds NaN or infinite values"]
    with pytest.raises(FormatError, match=f"{name}: holds NaN or infinite values"):
        read_asset(path, verify=True)


@pytest.mark.parametrize("model", MODELS)
def test_finite_companions_that_decode_beyond_float32_are_listed(tmp_path, model):
    tensors, name = with_companion(model, ".scale", 0, 3e36)  # 127 × 3e36 is past float32's 3.4e38
    base = name[:-len(".scale")]
    path = write(tmp_path, tensors)
    assert validate_asset(path) == [f"{path}: {name}: decodes {base} to values beyond float32's range (up to 3.81e+38)"]
    tensors, _ = with_companion(model, ".scale", 0, 2e36)  # 2.54e38 decodes finite: fine
    assert validate_asset(write(tmp_path, tensors, name="fine.prt")) == []


@settings(max_examples=150, deadline=timedelta(seconds=2), suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(model=st.sampled_from(list(MODELS)), suffix=st.sampled_from([".scale", ".offset"]), index=st.integers(0, 8),
       value=st.floats(width=32, allow_nan=True, allow_infinity=True))
def test_any_companion_value_is_used_only_when_it_decodes_finite(tmp_path_factory, model, suffix, index, value):
    tensors, name = with_companion(model, suffix, index, value)
    base = name.rsplit(".", 1)[0]
    with np.errstate(invalid="ignore", over="ignore"):
        scale, offset = (tensors[f"{base}{s}"].astype(np.float64) for s in (".scale", ".offset"))
        usable = bool(np.isfinite(scale).all() and np.isfinite(offset).all()
                      and (np.abs(offset) + 127 * np.abs(scale)).max() <= FLOAT32_MAX)
    path = write(tmp_path_factory.mktemp("companion"), tensors)
    assert (validate_asset(path) == []) == usable
    if usable:
        decoded = read_asset(path, verify=True).float32(base)
        assert np.isfinite(decoded).all()
    else:
        with pytest.raises(FormatError, match=name.replace(".", r"\.")):
            read_asset(path, verify=True)


def with_document_text(tensors, text):
    """Asset bytes around a metadata text written by hand (asset_bytes writes no NaN), with
    a valid checksum."""
    data = container_bytes(tensors, {DOCUMENT_KEY: text, CHECKSUM_KEY: PLACEHOLDER})
    key = f'"{CHECKSUM_KEY}":"'.encode()
    at = data.index(key + PLACEHOLDER.encode()) + len(key)
    return data[:at] + hashlib.sha256(data).hexdigest().encode() + data[at + 64:]


@pytest.mark.parametrize("number, problem", [("NaN", "NaN is not allowed"), ("-Infinity", "-Infinity is not allowed"),
                                             ("2e308", "number 2e308 is beyond float64's range"),
                                             (str(10**400), "integer " + "1" + "0" * 23 + "... is beyond")],
                         ids=["nan", "infinity", "float", "integer"])
def test_numbers_no_float64_holds_are_refused_under_unknown_keys_too(tmp_path, number, problem):
    doc = {**tiny_metadata(), "schema_version": "1.2", "notes": {"written by": "another tool", "gain": 12345.5}}
    text = dumps(doc).replace("12345.5", number)
    path = tmp_path / "notes.prt"
    path.write_bytes(with_document_text(tiny_tensors(), text))
    expected = f"{path}: __metadata__.{DOCUMENT_KEY}: is not valid JSON ({problem}"
    (line,) = validate_asset(path)
    assert line.startswith(expected), line
    with pytest.raises(FormatError, match=r"is not valid JSON"):
        read_asset(path)
    path.write_bytes(with_document_text(tiny_tensors(), dumps(doc)))  # the same document, finite: fine
    assert validate_asset(path) == []


def int8_model(tensors, scale=None):
    """The sample asset's first quantizable model tensor stored as int8, its scale's
    first entry set to ``scale``; returns the companion's name."""
    name = next(n for n in sorted(tensors) if match(n) and match(n)[0].quantizable and tensors[n].dtype == np.float32)
    tensors.update(encode(name, tensors.pop(name), "I8", per_block=match(name)[0].block_scales))
    if scale is not None:
        tensors[f"{name}.scale"].reshape(-1)[0] = scale
    return f"{name}.scale"


@pytest.mark.parametrize("scale, problem", [(np.inf, "holds NaN or infinite values"),
                                            (1e37, "decodes model/")], ids=["infinite", "overflowing"])
def test_validate_and_play_end_in_one_line_for_a_bad_companion(sample_asset, tmp_path, scale, problem):
    asset = rewritten(sample_asset[0], tmp_path / "sound.prt", int8_model)
    played = artprt("play", SAMPLE_PATH, asset, "--clip", "walk", "--max-frames", "1", "--size", "32x32",
                    "-o", tmp_path / "sound.png")
    assert played.returncode == 0, played.stderr  # int8 with sound companions plays
    names = []
    asset = rewritten(sample_asset[0], tmp_path / "bad.prt", lambda t: names.append(int8_model(t, scale)))
    validated = subprocess.run([sys.executable, "-m", "artprt", "validate", str(asset)], capture_output=True,
                               text=True, timeout=120)
    assert_one_line(validated, f"{asset}: {names[0]}: {problem}", code=1)
    played = artprt("play", SAMPLE_PATH, asset, "--clip", "walk", "--max-frames", "1", "-o", tmp_path / "x.png")
    assert_one_line(played, f"{asset}: {names[0]}: {problem}")
    assert not (tmp_path / "x.png").exists()
