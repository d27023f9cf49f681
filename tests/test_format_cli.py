"""artprt inspect and validate on .prt files, as a user runs them."""

import json

import pytest
from helpers import artprt
from prt_assets import tiny_metadata, tiny_tensors

from artprt.format import write_asset
from artprt.format.metadata import SCHEMA_VERSION


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "tiny.prt"
    write_asset(path, tiny_tensors(), tiny_metadata())
    return path


def corrupt(path, kind):
    data = path.read_bytes()
    if kind == "truncated":
        data = data[: len(data) - 10]
    else:  # one flipped bit in the first (float) tensor: well formed, wrong checksum
        at = 8 + int.from_bytes(data[:8], "little") + 1
        data = data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1:]
    path.write_bytes(data)
    return path


def test_inspect_json_reports_tensors_groups_and_metadata(good):
    result = artprt("inspect", good, "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert {"schema_version", "bytes", "model_bytes", "tensors", "metadata"} <= summary.keys()
    assert summary["schema_version"] == SCHEMA_VERSION and summary["bytes"] == good.stat().st_size
    tensors = {t["name"]: t for t in summary["tensors"]}
    assert tensors["mesh/positions"] == {"name": "mesh/positions", "dtype": "F32", "shape": [4, 3],
                                         "bytes": 48, "known": True}
    assert summary["model_bytes"] == sum(t["bytes"] for t in summary["tensors"] if t["name"].startswith("model/"))
    assert sum(summary["groups"].values()) == sum(t["bytes"] for t in summary["tensors"])
    assert summary["metadata"]["errors"] == {"train": 0.05, "held_out": 0.07}


def test_inspect_text_lists_every_tensor_and_the_error_summary(good):
    result = artprt("inspect", good)
    assert result.returncode == 0, result.stderr
    assert f"schema version {SCHEMA_VERSION}" in result.stdout
    for name in tiny_tensors():
        assert name in result.stdout
    assert 'error summary: {"held_out": 0.07, "train": 0.05}' in result.stdout


def test_validate_says_ok(good):
    result = artprt("validate", good)
    assert result.returncode == 0 and result.stdout.strip() == f"{good}: ok"


@pytest.mark.parametrize("kind, message", [("truncated", "truncated"), ("checksum", "checksum: mismatch")])
def test_corrupted_files_give_one_line_errors(good, kind, message):
    corrupt(good, kind)
    checked = artprt("validate", good)
    assert checked.returncode == 1
    assert [line for line in checked.stdout.splitlines() if message in line], checked.stdout
    assert "Traceback" not in checked.stderr + checked.stdout
    inspected = artprt("inspect", good)
    if kind == "truncated":
        assert inspected.returncode == 2
        lines = inspected.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("artprt: error: ") and message in lines[0]
    else:  # inspect does not hash: a well-formed file with a bad checksum still inspects
        assert inspected.returncode == 0
    assert "Traceback" not in inspected.stderr


def test_validate_lists_several_problems_one_per_line(tmp_path):
    tensors = tiny_tensors()
    tensors["skin/joints"] = tensors["skin/joints"] + 5
    tensors["mesh/triangles"] = tensors["mesh/triangles"] + 5
    from artprt.format import asset_bytes

    path = tmp_path / "bad.prt"
    path.write_bytes(asset_bytes(tensors, {**tiny_metadata(), "schema_version": "1.0"}))
    result = artprt("validate", path)
    assert result.returncode == 1
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 2 and "mesh/triangles: index 8" in lines[0] and "skin/joints: index 6" in lines[1]


def test_a_newer_major_is_one_line_naming_both_versions(tmp_path):
    from artprt.format import asset_bytes

    path = tmp_path / "future.prt"
    path.write_bytes(asset_bytes(tiny_tensors(), {**tiny_metadata(), "schema_version": "2.3"}))
    result = artprt("inspect", path)
    assert result.returncode == 2 and "2.3" in result.stderr and SCHEMA_VERSION in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert artprt("validate", path).returncode == 1


def test_inspect_sniffs_a_prt_without_its_suffix(good, tmp_path):
    other = tmp_path / "asset.bin"
    other.write_bytes(good.read_bytes())
    result = artprt("inspect", other, "--json")
    assert result.returncode == 0 and json.loads(result.stdout)["schema_version"] == SCHEMA_VERSION
