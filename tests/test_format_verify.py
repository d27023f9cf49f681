"""A verified read refuses what validate flags, and the runtime loads only so."""

import numpy as np
import pytest
from prt_assets import tiny_metadata, tiny_tensors
from prt_mutations import flip

from artprt.format import SCHEMA_VERSION, FormatError, asset_bytes, read_asset, validate_asset, write_asset
from artprt.runtime import Character


def written(path, tensors, doc=None):
    """A file with a valid checksum holding exactly these tensors (unchecked)."""
    path.write_bytes(asset_bytes(tensors, {**(doc or tiny_metadata()), "schema_version": SCHEMA_VERSION}))
    return path


def with_value(name, row, value):
    tensors = tiny_tensors()
    tensors[name] = tensors[name].copy()
    tensors[name][row] = value
    return tensors


@pytest.mark.parametrize("name, row, value, message", [
    ("skeleton/rest_rotation", 1, [np.nan, 0, 0, 1], "holds NaN or infinite values"),
    ("skeleton/rest_rotation", 2, [0, 0, 0, 2], "row 2 is not a unit quaternion (squared length 4)"),
    ("clips/0/rotation/values", 3, [0, 0, 0, 0], "row 3 is not a unit quaternion (squared length 0)"),
    ("skeleton/rest_translation", 0, [np.inf, 0, 0], "holds NaN or infinite values"),
    ("skin/inverse_binds", 0, np.full((4, 4), np.nan), "holds NaN or infinite values"),
    ("model/coefficients", (1, 2, 0), np.inf, "holds NaN or infinite values"),  # float16: checked by its bits
    ("model/coefficients", (2, 0, 1), -np.nan, "holds NaN or infinite values"),
])
def test_a_verified_read_refuses_bad_values_the_fast_read_lets_through(tmp_path, name, row, value, message):
    path = written(tmp_path / "bad.prt", with_value(name, row, value))
    read_asset(path)
    with pytest.raises(FormatError) as refused:
        read_asset(path, verify=True)
    assert str(refused.value) == f"{path}: {name}: {message}"
    assert validate_asset(path) == [str(refused.value)]


def test_a_verified_read_refuses_a_wrong_checksum(tmp_path):
    path = tmp_path / "tiny.prt"
    write_asset(path, tiny_tensors(), tiny_metadata())
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))
    read_asset(path)
    with pytest.raises(FormatError, match="checksum: mismatch"):
        read_asset(path, verify=True)


def test_a_verified_read_refuses_every_flipped_bit_with_validates_first_problem(tmp_path):
    """Any flip breaks the checksum, if nothing before it: the fast read loads some
    of these files, the verified read none."""
    path = tmp_path / "tiny.prt"
    write_asset(path, tiny_tensors(), tiny_metadata())
    base, rng, fast_loads = path.read_bytes(), np.random.default_rng(0), 0
    for _ in range(200):
        path.write_bytes(flip(base, rng.integers(0, 8 * len(base), size=int(rng.integers(1, 4))).tolist()))
        problems = validate_asset(path)
        with pytest.raises(FormatError) as refused:
            read_asset(path, verify=True)
        assert problems and str(refused.value) == problems[0]
        try:
            read_asset(path)
            fast_loads += 1
        except FormatError:
            pass
    assert fast_loads > 20


@pytest.mark.parametrize("key, value", [("fps", float("nan")), ("fps", 0), ("rays", 0), ("rays", "256"),
                                        ("directions", "random"), ("augment", -1)])
def test_recorded_bake_settings_are_checked(tmp_path, key, value):
    doc = {**tiny_metadata(), "bake": {"rays": 256, key: value}}
    with pytest.raises(FormatError, match=rf"metadata\.bake\.{key}: must be"):
        write_asset(tmp_path / "bad.prt", tiny_tensors(), doc)


def test_the_runtime_loads_only_a_verified_asset(tmp_path):
    path = written(tmp_path / "nan.prt", with_value("skeleton/rest_rotation", 0, [np.nan, 0, 0, 1]))
    with pytest.raises(FormatError, match="skeleton/rest_rotation: holds NaN"):
        Character.load(path)
