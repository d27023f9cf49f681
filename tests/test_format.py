"""The .prt format: round trips, versions, determinism, atomicity, zero-copy, checks."""

import json
import os
import re

import numpy as np
import pytest
from prt_assets import block_tensors, tiny_metadata, tiny_tensors

from artprt.format import FormatError, asset_bytes, read_asset, validate_asset, write_asset
from artprt.format.container import container_bytes
from artprt.format.metadata import DOCUMENT_KEY, SCHEMA_VERSION, dumps


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.prt"
    write_asset(path, tiny_tensors(), tiny_metadata())
    return path


def write_raw(path, tensors, doc):
    """Bytes of a file with exactly this document (any version), unchecked."""
    path.write_bytes(asset_bytes(tensors, doc))
    return path


def test_every_field_round_trips(tiny):
    asset = read_asset(tiny)
    original = tiny_tensors()
    assert set(asset.tensors) == set(original)
    for name, values in original.items():
        assert asset[name].dtype == values.dtype, name
        np.testing.assert_array_equal(asset[name], values, err_msg=name)
    expected = {**tiny_metadata(), "schema_version": SCHEMA_VERSION}
    assert asset.metadata == expected
    assert validate_asset(tiny) == []


def test_quantized_model_decodes_within_bounds(tiny):
    asset = read_asset(tiny)
    stored = tiny_tensors()
    basis = asset.float32("model/vertex_basis")
    scale = stored["model/vertex_basis.scale"]
    offset = stored["model/vertex_basis.offset"]
    assert basis.dtype == np.float32 and basis.shape == (4, 3)
    np.testing.assert_allclose(basis, offset + scale * stored["model/vertex_basis"].astype(np.float32))
    assert asset.float32("model/pose_basis") is asset["model/pose_basis"]
    assert asset.float32("model/coefficients").dtype == np.float32


def test_arrays_are_read_only_views_of_the_map(tiny):
    asset = read_asset(tiny)
    for name, a in asset.tensors.items():
        assert not a.flags.writeable, name
        assert not a.flags.owndata, name
    positions = asset["mesh/positions"]
    base = positions
    while isinstance(base, np.ndarray):
        base = base.base
    base = base.obj if isinstance(base, memoryview) else base
    assert type(base).__name__ == "mmap"
    assert np.shares_memory(np.frombuffer(base, dtype=np.uint8), positions)
    with pytest.raises(ValueError):
        positions[0, 0] = 1.0


def test_tensors_are_aligned_to_their_element_size(tiny):
    asset = read_asset(tiny)
    assert asset.header_size % 8 == 0
    for name, a in asset.tensors.items():
        assert a.ctypes.data % a.dtype.itemsize == 0, name


def test_official_safetensors_reads_our_files(tiny):
    from safetensors import safe_open
    from safetensors.numpy import load_file

    loaded = load_file(str(tiny))
    original = tiny_tensors()
    assert set(loaded) == set(original)
    for name, values in original.items():
        np.testing.assert_array_equal(loaded[name], values, err_msg=name)
    with safe_open(str(tiny), framework="numpy") as handle:
        metadata = handle.metadata()
    assert json.loads(metadata[DOCUMENT_KEY]) == {**tiny_metadata(), "schema_version": SCHEMA_VERSION}  # this writer's


def test_two_writes_give_identical_bytes(tmp_path):
    a, b = tmp_path / "a.prt", tmp_path / "b.prt"
    write_asset(a, tiny_tensors(), tiny_metadata())
    tensors = dict(reversed(list(tiny_tensors().items())))  # insertion order must not matter
    write_asset(b, tensors, dict(reversed(list(tiny_metadata().items()))))
    assert a.read_bytes() == b.read_bytes()


def test_other_inputs_give_other_bytes(tmp_path):
    a, b = tmp_path / "a.prt", tmp_path / "b.prt"
    write_asset(a, tiny_tensors(0), tiny_metadata())
    write_asset(b, tiny_tensors(1), tiny_metadata())
    assert a.read_bytes() != b.read_bytes()


def test_a_failing_check_leaves_the_old_file_and_no_temporary(tiny):
    before = tiny.read_bytes()
    tensors = tiny_tensors()
    tensors["skin/joints"] = tensors["skin/joints"].copy()
    tensors["skin/joints"][2, 1] = 7  # beyond the palette of 2
    with pytest.raises(FormatError, match="skin/joints: index 7 is out of range for 2 palette entries"):
        write_asset(tiny, tensors, tiny_metadata())
    assert tiny.read_bytes() == before
    assert os.listdir(tiny.parent) == [tiny.name]


def test_a_failing_rename_leaves_the_old_file_and_no_temporary(tiny, monkeypatch):
    before = tiny.read_bytes()

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError):
        write_asset(tiny, tiny_tensors(1), tiny_metadata())
    assert tiny.read_bytes() == before
    assert os.listdir(tiny.parent) == [tiny.name]


def test_an_older_minor_and_a_newer_minor_both_load(tmp_path):
    tensors, doc = tiny_tensors(), {**tiny_metadata(), "schema_version": "1.0"}
    old = read_asset(write_raw(tmp_path / "old.prt", tensors, doc))
    assert old.schema_version == "1.0" and old.unknown == []
    newer = {**tensors, "model/curvature_prior": np.zeros((4, 2), np.float32),
             "mesh/tangents": np.zeros((9,), np.float64)}  # unknown, even of a bad shape
    path = write_raw(tmp_path / "new.prt", newer, {**doc, "schema_version": "1.7", "lod": {"levels": 3}})
    asset = read_asset(path)
    assert asset.schema_version == "1.7"
    assert asset.unknown == ["mesh/tangents", "model/curvature_prior"]
    assert asset.metadata["lod"] == {"levels": 3}
    np.testing.assert_array_equal(asset["mesh/positions"], tensors["mesh/positions"])
    assert validate_asset(path) == []


def test_a_newer_major_is_refused_naming_both_versions(tmp_path):
    path = write_raw(tmp_path / "v2.prt", tiny_tensors(), {**tiny_metadata(), "schema_version": "2.0"})
    with pytest.raises(FormatError) as caught:
        read_asset(path)
    assert "2.0" in str(caught.value) and SCHEMA_VERSION in str(caught.value)
    assert caught.value.field == "metadata.schema_version"
    [problem] = validate_asset(path)
    assert "schema version 2.0" in problem and f"version {SCHEMA_VERSION}" in problem


WRONG_TENSORS = [
    ("mesh/normals", lambda a: a[:3], "mesh/normals: shape [3, 3] does not match (V, 3): V = 4 from mesh/positions"),
    ("mesh/positions", lambda a: a.astype(np.float64), "mesh/positions: dtype F64 is not allowed (use F32)"),
    ("skin/inverse_binds", lambda a: a.reshape(2, 16), "skin/inverse_binds: has 2 dimensions, expected 3"),
    ("model/coefficients", lambda a: a[:, :, :2], "model/coefficients: shape [3, 4, 2] does not match "
                                                   "(K, C, A+1): A = 2 from model/pose_basis"),
    ("model/vertex_basis.scale", lambda a: a[:2], "model/vertex_basis.scale: must be F32 of shape [3]"),
    ("clips/0/rotation/values", lambda a: a[:, :3], "clips/0/rotation/values: shape [5, 3] does not match (S, D)"),
    ("skeleton/parents", lambda a: np.array([-1, 2, 1], np.int32), "skeleton/parents: node 1 has parent 2"),
    ("mesh/triangles", lambda a: a + 2, "mesh/triangles: index 5 is out of range for 4 vertices"),
    ("skin/palette_nodes", lambda a: a + 5, "skin/palette_nodes: index 7 is out of range for 3 skeleton nodes"),
    ("mesh/material_index", lambda a: a - 1, "mesh/material_index: index -2 is out of range for 2 materials"),
    ("clips/0/rotation/key_offsets", lambda a: np.array([0, 2, 4], np.uint32),
     "clips/0/rotation/key_offsets: must run from 0 to 5 keys"),
    ("clips/0/translation/nodes", lambda a: a + 3, "clips/0/translation/nodes: index 3 is out of range"),
]
WRONG_BLOCK_TENSORS = [
    ("blocks/rows", lambda a: a + 2, "blocks/rows: index 6 is out of range for 6 block slots"),
    ("blocks/basis.scale", lambda a: a[0], "blocks/basis.scale: must be F32 of shape [2, 2]"),
    ("blocks/coefficients", lambda a: a[:, :, :, :1], "blocks/coefficients: shape [2, 2, 4, 1] does not match "
                                                      "(B, K, C, R+1): R = 1 from blocks/projection"),
    ("blocks/rows", lambda a: a.astype(np.int32), "blocks/rows: dtype I32 is not allowed (use U16 or U32)"),
]


@pytest.mark.parametrize("make, name, change, message", [(tiny_tensors, *case) for case in WRONG_TENSORS]
                         + [(block_tensors, *case) for case in WRONG_BLOCK_TENSORS])
def test_wrong_tensors_are_refused_by_name(tmp_path, make, name, change, message):
    tensors = make()
    tensors[name] = change(tensors[name])
    with pytest.raises(FormatError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")
                       .replace("+", r"\+")):
        write_asset(tmp_path / "bad.prt", tensors, tiny_metadata())
    path = write_raw(tmp_path / "bad.prt", tensors, {**tiny_metadata(), "schema_version": "1.0"})
    with pytest.raises(FormatError, match=name):
        read_asset(path)
    assert any(message.split(":")[0] in p for p in validate_asset(path))


@pytest.mark.parametrize("drop", ["mesh/positions", "skin/weights", "skeleton/joints",
                                  "model/coefficients", "clips/0/rotation/times",
                                  "model/vertex_basis.offset"])
def test_missing_required_tensors_are_named(tmp_path, drop):
    tensors = tiny_tensors()
    del tensors[drop]
    path = write_raw(tmp_path / "bad.prt", tensors, {**tiny_metadata(), "schema_version": "1.0"})
    with pytest.raises(FormatError, match=f"{drop}: is required"):
        read_asset(path)


def test_absent_pieces_of_the_model_mean_identity(tmp_path):
    tensors = {n: a for n, a in tiny_tensors().items() if not n.startswith("model/")}
    rng = np.random.default_rng(3)
    tensors["model/coefficients"] = rng.normal(size=(4, 4, 7)).astype(np.float32)  # K = V = 4, A = F = 6
    path = tmp_path / "identity.prt"
    write_asset(path, tensors, tiny_metadata())
    assert read_asset(path)["model/coefficients"].shape == (4, 4, 7)
    tensors["model/coefficients"] = tensors["model/coefficients"][:3]  # K must be V without a vertex basis
    with pytest.raises(FormatError, match=r"model/coefficients: shape \[3, 4, 7\].*V = 4"):
        write_asset(path, tensors, tiny_metadata())


@pytest.mark.parametrize("key, value, message", [
    ("skeleton", {"names": ["root", "hip"]}, "metadata.skeleton.names: has 2 names for 3 skeleton nodes"),
    ("sh", {"order": 3, "convention": "x"}, "metadata.sh.convention: must be"),
    ("generator", 5, "metadata.generator: must be a string"),
    ("animation", [], "metadata.animation: names 0 clips, but there are tensors of clip 0"),
    ("pose_features", {"kind": "matrix", "count": 5}, "metadata.pose_features.count: is 5"),
])
def test_wrong_metadata_is_refused_by_key(tmp_path, key, value, message):
    with pytest.raises(FormatError, match=message.replace(".", r"\.")):
        write_asset(tmp_path / "bad.prt", tiny_tensors(), {**tiny_metadata(), key: value})


def test_sh_order_fixes_the_coefficient_count(tmp_path):
    with pytest.raises(FormatError, match=r"model/coefficients: .* C = 9 from metadata sh.order"):
        write_asset(tmp_path / "bad.prt", tiny_tensors(),
                    {**tiny_metadata(), "sh": {**tiny_metadata()["sh"], "order": 3}})


def test_validate_lists_every_problem(tmp_path):
    tensors = tiny_tensors()
    tensors["mesh/triangles"] = tensors["mesh/triangles"] + 9
    tensors["skin/joints"] = tensors["skin/joints"] + 4
    tensors["skin/weights"] = tensors["skin/weights"] * 2
    tensors["mesh/texcoords"] = np.full((4, 2), np.nan, np.float32)
    del tensors["clips/0/rotation/in_tangents"]
    path = write_raw(tmp_path / "bad.prt", tensors, {**tiny_metadata(), "schema_version": "1.0"})
    problems = validate_asset(path)
    fields = [p.split(": ")[1] for p in problems]
    assert fields == ["mesh/triangles", "skin/joints", "mesh/texcoords", "skin/weights",
                      "clips/0/rotation/in_tangents"], problems
    assert all(p.startswith(f"{path}: ") for p in problems)


def test_validate_catches_a_flipped_data_byte_the_reader_does_not_hash(tiny):
    data = bytearray(tiny.read_bytes())
    data[-1] ^= 0x01
    tiny.write_bytes(bytes(data))
    read_asset(tiny)  # still well formed
    [problem] = validate_asset(tiny)
    assert "checksum: mismatch" in problem


def test_validate_catches_a_changed_metadata_string(tiny):
    data = tiny.read_bytes()
    tiny.write_bytes(data.replace(b"cloth", b"clotH"))
    assert read_asset(tiny).metadata["materials"][1]["name"] == "clotH"
    [problem] = validate_asset(tiny)
    assert "checksum: mismatch" in problem


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d[:5], "header: file is 5 bytes, shorter than the 8-byte header length: truncated"),
    (lambda d: d[:300], "runs past the end of the 300-byte file: truncated"),
    (lambda d: d[:-4], "run past the end of the"),
    (lambda d: d + b"\0" * 8, "data: tensors end at byte"),
    (lambda d: (2**64 - 1).to_bytes(8, "little") + d[8:], "exceeds the 104857600-byte limit"),
    (lambda d: d[:8] + b"[" + d[9:], "header: is not valid JSON"),
])
def test_broken_containers_give_one_error(tiny, mutate, message):
    tiny.write_bytes(mutate(tiny.read_bytes()))
    with pytest.raises(FormatError, match=message.replace("[", r"\[")):
        read_asset(tiny)
    [problem] = validate_asset(tiny)
    assert message in problem


@pytest.mark.parametrize("entry, message", [
    ({"dtype": "BF16", "shape": [1], "data_offsets": [0, 2]}, "unknown dtype 'BF16'"),
    ({"dtype": "F32", "shape": [-1], "data_offsets": [0, 4]}, "shape must be a list"),
    ({"dtype": "F32", "shape": [True], "data_offsets": [0, 4]}, "shape must be a list"),
    ({"dtype": "F32", "shape": [2**40, 2**40], "data_offsets": [0, 4]}, "needs 4835703278458516698824704"),
    ({"dtype": "F32", "shape": [2], "data_offsets": [4, 0]}, "end before they begin"),
    ({"dtype": "F32", "shape": [1], "data_offsets": [0, 4], "x": 1}, "exactly dtype, shape and data_offsets"),
])
def test_hostile_header_entries_are_refused(tmp_path, entry, message):
    header = json.dumps({"x": entry}).encode()
    path = tmp_path / "hostile.prt"
    path.write_bytes(len(header).to_bytes(8, "little") + header + b"\0" * 8)
    with pytest.raises(FormatError, match=f"x: .*{message}"):
        read_asset(path)


def test_overlapping_tensors_are_refused(tmp_path):
    header = json.dumps({"a": {"dtype": "U8", "shape": [4], "data_offsets": [0, 4]},
                         "b": {"dtype": "U8", "shape": [4], "data_offsets": [2, 6]}}).encode()
    path = tmp_path / "overlap.prt"
    path.write_bytes(len(header).to_bytes(8, "little") + header + bytes(6))
    with pytest.raises(FormatError, match="b: data_offsets \\[2, 6\\] overlaps"):
        read_asset(path)


def test_a_file_without_the_document_is_not_an_asset(tmp_path):
    path = tmp_path / "plain.safetensors"
    path.write_bytes(container_bytes({"x": np.zeros(3, np.float32)}, {"format": "pt"}))
    with pytest.raises(FormatError, match="__metadata__.artprt: is missing: not an artprt asset"):
        read_asset(path)


def test_metadata_document_must_be_an_object(tmp_path):
    path = tmp_path / "list.prt"
    path.write_bytes(container_bytes(tiny_tensors(), {DOCUMENT_KEY: dumps([1, 2])}))
    with pytest.raises(FormatError, match="must be a JSON object"):
        read_asset(path)


def test_a_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FormatError, match="cannot read file"):
        read_asset(tmp_path / "absent.prt")


def test_a_block_model_round_trips_with_scales_per_block(tmp_path):
    path = tmp_path / "blocks.prt"
    tensors = block_tensors()
    write_asset(path, tensors, tiny_metadata())
    asset = read_asset(path)
    assert validate_asset(path) == [] and asset.unknown == []
    q, scale, offset = (tensors[f"blocks/basis{s}"] for s in ("", ".scale", ".offset"))
    assert scale.shape == (2, 2) and scale[1, 0] > 50 * scale[0, 0]  # block 1 is 100× larger
    np.testing.assert_allclose(asset.float32("blocks/basis"), offset[:, None] + scale[:, None] * q)


@pytest.mark.parametrize("components, pose_components, name, message", [
    (0, 2, "blocks/basis", "a block model needs at least one of its vertex components (K = 0)"),
    (2, 0, "blocks/projection", "a block model needs at least one of its pose components (A = 0)"),
])
def test_an_empty_block_dimension_is_refused(tmp_path, components, pose_components, name, message):
    """With every dimension at least 1, each is bounded by the bytes of a tensor: a tiny
    file cannot ask the runtime for huge buffers."""
    tensors = block_tensors(encodings={})
    b, _, c, r1 = tensors["blocks/coefficients"].shape
    tensors.update({"blocks/basis": np.zeros((b, 3, components), np.float32),
                    "blocks/coefficients": np.zeros((b, components, c, r1), np.float32),
                    "blocks/pose_basis": np.zeros((6, pose_components), np.float32),
                    "blocks/projection": np.zeros((b, pose_components, r1 - 1), np.float32)})
    path = write_raw(tmp_path / "empty.prt", tensors, {**tiny_metadata(), "schema_version": "1.1"})
    with pytest.raises(FormatError, match=re.escape(f"{name}: {message}")):
        read_asset(path)


def test_validate_finds_two_vertices_in_one_block_slot(tmp_path):
    tensors = block_tensors()
    tensors["blocks/rows"] = np.array([4, 0, 0, 3], np.uint32)
    path = write_raw(tmp_path / "shared.prt", tensors, {**tiny_metadata(), "schema_version": "1.1"})
    assert read_asset(path)["blocks/rows"].tolist() == [4, 0, 0, 3]  # safe to index: the reader allows it
    assert validate_asset(path) == [f"{path}: blocks/rows: two vertices share a block slot"]


def test_an_asset_holds_one_transfer_model(tmp_path):
    tensors = {**tiny_tensors(), **{n: a for n, a in block_tensors().items() if n.startswith("blocks/")}}
    with pytest.raises(FormatError, match="blocks: an asset holds one transfer model"):
        write_asset(tmp_path / "both.prt", tensors, tiny_metadata())


def test_a_block_model_needs_the_model_metadata(tmp_path):
    doc = {k: v for k, v in tiny_metadata().items() if k != "pose_features"}
    with pytest.raises(FormatError, match="metadata.pose_features: is required with a model"):
        write_asset(tmp_path / "blocks.prt", block_tensors(), doc)
