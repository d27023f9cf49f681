"""The glTF reader: accessor encodings, buffers and URIs, and clear errors on bad files."""

import base64
import json
import struct

import numpy as np
import pytest

from artprt.exporter import GltfError, load_character
from artprt.exporter.gltf_document import Document
from rigs import TWO_BONE_POSITIONS, two_bone_rig, write

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)


def gltf_file(tmp_path, blob, accessors, views, extra=None, uri=None, name="model.gltf"):
    """A .gltf with one triangle mesh whose POSITION is accessor 0."""
    if uri is None:
        uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob), "uri": uri}],
        "bufferViews": views, "accessors": accessors,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0,
    }
    doc.update(extra or {})
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def positions_of(path):
    return load_character(path).mesh.positions


def test_interleaved_stride_and_offset(tmp_path):
    # POSITION interleaved with a 4-byte pad per vertex: stride 16.
    blob = np.hstack([TRIANGLE, np.full((3, 1), 7, np.float32)]).tobytes()
    path = gltf_file(tmp_path, blob,
                     [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
                     [{"buffer": 0, "byteLength": len(blob), "byteStride": 16}])
    assert np.array_equal(positions_of(path), TRIANGLE)


def test_normalized_integers_follow_the_spec(tmp_path):
    blob = np.array([[-128, 0, 127, 64]], dtype=np.int8).tobytes()
    doc = Document(tmp_path / "x.gltf", {
        "buffers": [{"byteLength": 4}], "bufferViews": [{"buffer": 0, "byteLength": 4}],
        "accessors": [{"bufferView": 0, "componentType": 5120, "count": 1, "type": "VEC4",
                       "normalized": True}]}, [memoryview(blob)])
    assert np.allclose(doc.accessor(0, "x"), [[-1.0, 0.0, 1.0, 64 / 127]])


def test_sparse_accessor_over_default_zeros(tmp_path):
    indices = np.array([0, 2], dtype=np.uint16).tobytes()
    values = np.array([[1, 2, 3], [4, 5, 6]], dtype=np.float32).tobytes()
    blob = indices + values
    path = gltf_file(tmp_path, blob, [{
        "componentType": 5126, "count": 3, "type": "VEC3",
        "sparse": {"count": 2, "indices": {"bufferView": 0, "componentType": 5123},
                   "values": {"bufferView": 1}}}],
        [{"buffer": 0, "byteLength": 4}, {"buffer": 0, "byteOffset": 4, "byteLength": 24}])
    assert np.array_equal(positions_of(path), [[1, 2, 3], [0, 0, 0], [4, 5, 6]])


def test_matrix_columns_are_padded_to_four_bytes():
    # MAT3 of signed bytes: each 3-byte column is padded to 4 bytes.
    raw = bytes([1, 2, 3, 0, 4, 5, 6, 0, 7, 8, 9, 0])
    doc = Document("m.gltf", {"buffers": [{"byteLength": 12}], "bufferViews": [{"buffer": 0, "byteLength": 12}],
                              "accessors": [{"bufferView": 0, "componentType": 5120, "count": 1,
                                             "type": "MAT3"}]}, [memoryview(raw)])
    assert np.array_equal(doc.accessor(0, "x")[0], [[1, 4, 7], [2, 5, 8], [3, 6, 9]])


def test_external_buffer_next_to_the_file(tmp_path):
    (tmp_path / "data dir").mkdir()
    (tmp_path / "data dir" / "tri.bin").write_bytes(TRIANGLE.tobytes())
    path = gltf_file(tmp_path, TRIANGLE.tobytes(),
                     [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
                     [{"buffer": 0, "byteLength": 36}], uri="data%20dir/tri.bin")
    assert np.array_equal(positions_of(path), TRIANGLE)


@pytest.mark.parametrize("uri, message", [
    ("/etc/passwd", "absolute path"),
    ("https://example.com/tri.bin", "scheme 'https' is refused"),
    ("file:///tmp/tri.bin", "scheme 'file' is refused"),
    ("../outside.bin", "climbs out of the file's folder"),
    ("missing.bin", "cannot read 'missing.bin'"),
])
def test_bad_buffer_uris_are_refused(tmp_path, uri, message):
    (tmp_path / "outside.bin").write_bytes(TRIANGLE.tobytes())
    inner = tmp_path / "inner"
    inner.mkdir()
    path = gltf_file(inner, TRIANGLE.tobytes(), [], [], uri=uri)
    with pytest.raises(GltfError, match="buffers\\[0\\].uri") as error:
        load_character(path)
    assert message in str(error.value) and str(path) in str(error.value)


def test_accessor_past_its_view_names_the_count(tmp_path):
    blob = TRIANGLE.tobytes()
    path = gltf_file(tmp_path, blob,
                     [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"}],
                     [{"buffer": 0, "byteLength": 36}])
    with pytest.raises(GltfError, match=r"accessors\[0\]\.count: 4 elements"):
        load_character(path)


def test_index_out_of_range_names_the_primitive(tmp_path):
    b = two_bone_rig()
    b.gltf.meshes[0].primitives[0].indices = b.accessor(np.array([[0], [1], [9]], dtype=np.uint16))
    with pytest.raises(GltfError, match=r"meshes\[0\]\.primitives\[0\]\.indices: index 9 is out of range"):
        load_character(write(tmp_path, b))


def test_joint_beyond_the_skin_names_the_attribute(tmp_path):
    b = two_bone_rig()
    b.gltf.meshes[0].primitives[0].attributes.JOINTS_0 = b.accessor(np.full((4, 4), 5, dtype=np.uint16))
    with pytest.raises(GltfError, match=r"attributes\.JOINTS_0: joint 5 is out of range"):
        load_character(write(tmp_path, b))


def test_truncated_glb(tmp_path):
    data = two_bone_rig().glb_bytes()
    path = tmp_path / "cut.glb"
    path.write_bytes(data[: len(data) - 40])
    with pytest.raises(GltfError, match="truncated GLB"):
        load_character(path)


def test_buffer_shorter_than_declared(tmp_path):
    data = bytearray(two_bone_rig().glb_bytes())
    # Shrink the BIN chunk's declared length and the file to match: the buffer is short.
    json_length = struct.unpack_from("<I", data, 12)[0]
    bin_header = 20 + json_length
    bin_length = struct.unpack_from("<I", data, bin_header)[0]
    struct.pack_into("<I", data, bin_header, bin_length - 16)
    cut = bytes(data[: len(data) - 16])
    cut = cut[:8] + struct.pack("<I", len(cut)) + cut[12:]
    path = tmp_path / "short.glb"
    path.write_bytes(cut)
    with pytest.raises(GltfError, match=r"buffers\[0\]\.byteLength: is \d+ but the buffer holds only"):
        load_character(path)


def test_bad_node_index_and_json(tmp_path):
    b = two_bone_rig()
    b.gltf.scenes[0].nodes.append(42)
    with pytest.raises(GltfError, match=r"scenes\[0\]\.nodes\[2\]: 42 is not a valid index into nodes"):
        load_character(write(tmp_path, b))
    broken = tmp_path / "broken.gltf"
    broken.write_text("{ not json")
    with pytest.raises(GltfError, match="not valid glTF JSON"):
        load_character(broken)


def test_strips_fans_and_skipped_modes(tmp_path):
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float32)
    blob = square.tobytes()
    accessors = [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"}]
    views = [{"buffer": 0, "byteLength": 48}]
    meshes = [{"primitives": [{"attributes": {"POSITION": 0}, "mode": 5},
                              {"attributes": {"POSITION": 0}, "mode": 6},
                              {"attributes": {"POSITION": 0}, "mode": 1}]}]
    c = load_character(gltf_file(tmp_path, blob, accessors, views, {"meshes": meshes}))
    # without NORMAL each corner is a vertex of its own (flat normals), in triangle order
    assert c.mesh.triangles.tolist() == np.arange(12).reshape(4, 3).tolist()
    corners = [[int(np.flatnonzero((square == p).all(axis=1))[0]) for p in t] for t in c.mesh.positions.reshape(4, 3, 3)]
    assert corners[:2] == [[0, 1, 2], [3, 2, 1]]  # glTF's winding rule, started where three.js starts it
    assert corners[2:] == [[0, 1, 2], [0, 2, 3]]
    assert any("mode LINES skipped" in w for w in c.warnings)
    # Missing NORMAL: flat, pointing along +Z for the counter-clockwise strip.
    assert np.allclose(c.mesh.normals[:6], [0, 0, 1])


def test_default_morph_weights_are_applied(tmp_path):
    b = two_bone_rig()
    primitive = b.gltf.meshes[0].primitives[0]
    import pygltflib
    primitive.targets = [pygltflib.Attributes(POSITION=b.accessor(np.full((4, 3), 0.5, np.float32)))]
    b.gltf.meshes[0].weights = [0.2]
    c = load_character(write(tmp_path, b))
    assert np.allclose(c.mesh.positions, TWO_BONE_POSITIONS + 0.1)


def test_malformed_sampler_and_morph_weights_are_named(tmp_path):
    b = two_bone_rig()
    b.gltf.meshes[0].weights = ["heavy"]
    with pytest.raises(GltfError, match=r"meshes\[0\]\.weights: must be an array of numbers"):
        load_character(write(tmp_path, b))
    b = two_bone_rig()
    b.gltf.animations[0].samplers[0].interpolation = "WOBBLY"
    with pytest.raises(GltfError, match=r"animations\[0\]\.samplers\[0\]\.interpolation: unknown"):
        load_character(write(tmp_path, b))
