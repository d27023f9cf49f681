"""Hostile glTF: every class of bad input ends in one GltfError line naming the file and
the JSON path, without allocating what the JSON claims or reading what it points at."""

import base64
import copy
import io
import json
import os
import struct
import threading
import tracemalloc
import zlib

import numpy as np
import pytest
from gltf_files import TRIANGLE, embedded, save, triangle_gltf

from artprt.exporter import GltfError, load_character
from artprt.exporter.gltf_document import IMAGE_PIXELS, MEMORY_FLOOR, MEMORY_PER_STORED_BYTE, Document

def allocation_bound(path):
    """What reading a file may allocate: a few times the data its size lets it claim."""
    return 4 * (MEMORY_FLOOR + MEMORY_PER_STORED_BYTE * path.stat().st_size)


def refused(path, pattern):
    """The one-line error that loading ``path`` ends in, which must match ``pattern``;
    what the attempt allocated stays small, whatever the file claims."""
    tracemalloc.start()
    try:
        with pytest.raises(GltfError, match=pattern) as caught:
            load_character(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert peak < allocation_bound(path), f"{peak} bytes allocated"
    return message


# -- sizes the JSON implies ---------------------------------------------------------------


@pytest.mark.parametrize("count", [2**24, 2**26, 2**40, 10**400])
def test_an_accessor_of_zeros_is_bounded_by_the_file(tmp_path, count):
    gltf = triangle_gltf()
    gltf["accessors"][0] = {"componentType": 5126, "count": count, "type": "VEC3"}
    refused(save(tmp_path, gltf), r"attributes\.POSITION: the file's data would take .* (MiB|bytes) in all, more than "
                                  r"\d+ stored bytes may describe")


def test_a_mesh_instanced_by_thousands_of_nodes_is_bounded(tmp_path):
    blob = np.zeros((20000, 3), np.float32).tobytes()
    gltf = triangle_gltf(blob)
    gltf["accessors"][0]["count"] = 20000
    gltf["nodes"] = [{"mesh": 0}] * 5000
    gltf["scenes"] = [{"nodes": list(range(5000))}]
    refused(save(tmp_path, gltf), r"meshes\[0\]\.primitives\[0\]: the file's data would take")  # read once, claimed per instance


def test_a_vertex_per_corner_is_claimed_before_it_is_made(tmp_path):
    """Indices of zeros, no NORMAL: each of a million corners would get a vertex of its
    own (flat normals), more than the file may describe, though the indices alone fit."""
    gltf = triangle_gltf()
    count = MEMORY_FLOOR // (2 * 8) // 3 * 3
    gltf["accessors"].append({"componentType": 5125, "count": count, "type": "SCALAR"})
    gltf["meshes"][0]["primitives"][0]["indices"] = 1
    refused(save(tmp_path, gltf), r"meshes\[0\]\.primitives\[0\]\.indices: the file's data would take")


def test_a_compressed_view_cannot_claim_more_than_the_file_holds(tmp_path):
    gltf = triangle_gltf()
    gltf["buffers"].append({"byteLength": 2**40, "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
    gltf["bufferViews"][0] = {"buffer": 1, "byteLength": 2**40, "extensions": {"EXT_meshopt_compression": {
        "buffer": 0, "byteLength": 36, "count": 2**36, "byteStride": 16, "mode": "ATTRIBUTES"}}}
    refused(save(tmp_path, gltf), r"bufferViews\[0\]\.extensions\.EXT_meshopt_compression: the file's data would take")


def test_an_external_buffer_is_read_only_to_its_byte_length(tmp_path):
    with open(tmp_path / "huge.bin", "wb") as f:  # 3 GB, sparse: only its start is on disk
        f.write(TRIANGLE.tobytes())
        f.truncate(3 * 2**30)
    gltf = triangle_gltf()
    gltf["buffers"][0]["uri"] = "huge.bin"
    tracemalloc.start()
    try:
        positions = load_character(save(tmp_path, gltf)).mesh.positions
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert np.array_equal(positions, TRIANGLE) and peak < 2**20


def test_a_small_external_buffer_claiming_terabytes_costs_only_what_it_holds(tmp_path):
    (tmp_path / "small.bin").write_bytes(TRIANGLE.tobytes())
    gltf = triangle_gltf()
    gltf["buffers"][0].update(uri="small.bin", byteLength=2**40)
    refused(save(tmp_path, gltf), r"buffers\[0\]")


def test_a_fifo_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "pipe.bin")
    gltf = triangle_gltf()
    gltf["buffers"][0]["uri"] = "pipe.bin"
    path, outcome = save(tmp_path, gltf), []
    reader = threading.Thread(target=lambda: outcome.append(_error_of(path)), daemon=True)
    reader.start()
    reader.join(10)
    if reader.is_alive():  # unblock it before failing
        with open(tmp_path / "pipe.bin", "wb"):
            pass
        pytest.fail("reading a FIFO blocked")
    assert "buffers[0].uri: cannot read 'pipe.bin' next to the file: not a regular file" in outcome[0]


def _error_of(path):
    try:
        load_character(path)
    except GltfError as exc:
        return str(exc)
    return "loaded"


@pytest.mark.parametrize("uri, message", [
    (".", "cannot read '.' next to the file"),
    ("a%00b.bin", r"'a%00b.bin' holds a control character"),
    ("a\x00b.bin", r"'a\\x00b.bin' holds a control character"),
    ("line\nbreak.bin", r"'line\\nbreak.bin' holds a control character"),
    ("a\ud800.bin", r"'a\\ud800.bin' is not valid Unicode"),
    ("x" * 5000, r"cannot read 'x{40,60}\.\.\.x{40,60}' next to the file"),
    ("[" * 990 + "]" * 990, r"cannot read '\[{40,60}\.\.\.\]{40,60}' next to the file"),
])
def test_uris_that_name_no_regular_file_are_refused(tmp_path, uri, message):
    gltf = triangle_gltf()
    gltf["buffers"][0]["uri"] = uri
    refused(save(tmp_path, gltf), rf"buffers\[0\]\.uri: {message}")


# -- wrong JSON types, anywhere -----------------------------------------------------------


def _nested(depth):
    value = []
    for _ in range(depth):
        value = [value]
    return value


def _animated(gltf):
    times, values = np.float32([0, 1]).tobytes(), np.zeros((2, 3), np.float32).tobytes()
    blob = TRIANGLE.tobytes() + times + values
    gltf["buffers"] = [{"byteLength": len(blob), "uri": embedded(blob)}]
    gltf["bufferViews"] += [{"buffer": 0, "byteOffset": 36, "byteLength": 8},
                            {"buffer": 0, "byteOffset": 44, "byteLength": 24}]
    gltf["accessors"] += [{"bufferView": 1, "componentType": 5126, "count": 2, "type": "SCALAR"},
                          {"bufferView": 2, "componentType": 5126, "count": 2, "type": "VEC3"}]
    gltf["animations"] = [{"samplers": [{"input": 1, "output": 2}],
                           "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]}]
    return gltf


WRONG_TYPES = [
    (lambda g: g["accessors"][0].update(type=["VEC3"]), r"accessors\[0\]\.type: unknown type \['VEC3'\]"),
    (lambda g: g["accessors"][0].update(componentType=[5126]), r"accessors\[0\]\.componentType: unknown"),
    (lambda g: g["accessors"][0].update(componentType=5126.0), r"accessors\[0\]\.componentType: unknown"),
    (lambda g: g["accessors"][0].update(normalized=[1]), r"accessors\[0\]\.normalized: must be true or false"),
    (lambda g: g["nodes"][0].update(name=["x"]), r"nodes\[0\]\.name: must be a string, got list"),
    (lambda g: g["meshes"][0].update(name={"x": 1}), r"meshes\[0\]\.name: must be a string, got dict"),
    (lambda g: g["meshes"][0]["primitives"][0].update(mode=[4]), r"primitives\[0\]\.mode: must be an integer"),
    (lambda g: g["animations"][0].update(name=7), r"animations\[0\]\.name: must be a string, got int"),
    (lambda g: g["animations"][0]["channels"][0]["target"].update(path=["rotation"]),
     r"animations\[0\]\.channels\[0\]\.target\.path: must be a string"),
    (lambda g: g["animations"][0]["samplers"][0].update(interpolation=["LINEAR"]),
     r"animations\[0\]\.samplers\[0\]\.interpolation: unknown interpolation"),
    (lambda g: g.update(materials=[{"name": ["m"]}]), r"materials\[0\]\.name: must be a string"),
    (lambda g: g.update(materials=[{"pbrMetallicRoughness": {"baseColorTexture": {"index": [0]}}}]),
     r"materials\[0\]\.pbrMetallicRoughness\.baseColorTexture\.index: must be an integer"),
    (lambda g: g.update(extensionsUsed=[["KHR_x"]]), r"extensionsUsed\[0\]: must be a string, got list"),
    (lambda g: g["buffers"][0].update(extensions=[1]), r"buffers\[0\]\.extensions: must be an object"),
    (lambda g: g["nodes"][0].update(matrix=[[1]] * 16), r"nodes\[0\]\.matrix: must be an array of 16 numbers"),
    (lambda g: g["accessors"][0].update(type=_nested(700)), r"accessors\[0\]\.type: unknown type \[\[\[\[\.\.\.\]\]\]\]$"),
    (lambda g: g["accessors"][0].update(count=[3] * 1000), r"accessors\[0\]\.count: must be an integer >= 1, got \[3, 3, 3, 3, 3, 3, \.\.\.\]$"),
]


@pytest.mark.parametrize("mutate, message", WRONG_TYPES)
def test_wrong_json_types_are_named(tmp_path, mutate, message):
    gltf = _animated(triangle_gltf())
    mutate(gltf)
    refused(save(tmp_path, gltf), message)


def test_the_mutated_document_loads_before_mutation(tmp_path):
    assert load_character(save(tmp_path, _animated(triangle_gltf()))).clip("animation_0").duration == 1.0


@pytest.mark.parametrize("change, message", [
    ({"nodes": [], "scenes": [{"nodes": []}]}, r"scenes\[0\]\.nodes: the scene is empty"),
    ({"scenes": [{"nodes": []}]}, r"scenes\[0\]\.nodes: the scene is empty"),
    ({"nodes": [], "scenes": []}, r"nodes: the file has no nodes and no scenes"),
])
def test_nothing_to_import_is_said(tmp_path, change, message):
    refused(save(tmp_path, {**triangle_gltf(), **change}), message)


def test_json_nested_deeply_is_refused(tmp_path):
    refused(save(tmp_path, '{"asset": {"version": "2.0"}, "x": ' + "[" * 200000 + "]" * 200000 + "}"),
            "not valid glTF JSON: nested too deeply")


def test_a_deep_chain_is_legal_and_posed(tmp_path):
    """glTF sets no depth limit; the chain lives in flat JSON arrays, so nothing recurses.
    Each of 12,000 links moves 1 mm along x: the mesh at the end sits 12 m out."""
    depth = 12_000
    gltf = triangle_gltf()
    gltf["nodes"] = [{"children": [i + 1], "translation": [0.001, 0, 0]} for i in range(depth)] + [{"mesh": 0}]
    character = load_character(save(tmp_path, gltf))
    assert character.skeleton.node_count == depth + 1 and character.skeleton.depth.max() == depth
    positions, _ = character.rig.skin(character.skeleton.rest)
    np.testing.assert_allclose(positions[:, 0], TRIANGLE[:, 0] + 12.0, atol=1e-3)


# -- legal but unusual, and garbage ------------------------------------------------------


def test_a_node_matrix_with_a_zero_scale_axis_imports(tmp_path):
    gltf = triangle_gltf()
    gltf["nodes"][0]["matrix"] = [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]  # y scaled to 0
    character = load_character(save(tmp_path, gltf))
    positions, _ = character.rig.skin(character.skeleton.rest_pose())
    assert np.allclose(positions, TRIANGLE * [1, 0, 1]) and not character.warnings


def test_nan_morph_weights_are_refused(tmp_path):
    gltf = triangle_gltf()
    gltf["meshes"][0]["weights"] = [float("nan")]
    gltf["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": 0}]
    refused(save(tmp_path, json.dumps(gltf)), r"meshes\[0\]\.weights: must be finite")


@pytest.mark.parametrize("component", [5120, 5122, 5126])
def test_joint_indices_must_be_unsigned_bytes_or_shorts(tmp_path, component):
    dtype = {5120: np.int8, 5122: np.int16, 5126: np.float32}[component]
    joints, weights = np.full((3, 4), -1, dtype), np.tile(np.float32([1, 0, 0, 0]), (3, 1))
    blob = TRIANGLE.tobytes() + joints.tobytes() + weights.tobytes()
    gltf = triangle_gltf(blob)
    gltf["bufferViews"] = [{"buffer": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": joints.nbytes},
                           {"buffer": 0, "byteOffset": 36 + joints.nbytes, "byteLength": 48}]
    gltf["accessors"] += [{"bufferView": 1, "componentType": component, "count": 3, "type": "VEC4"},
                          {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"}]
    gltf["meshes"][0]["primitives"][0]["attributes"].update(JOINTS_0=1, WEIGHTS_0=2)
    gltf["nodes"] = [{"mesh": 0, "skin": 0}, {}]
    gltf["scenes"], gltf["skins"] = [{"nodes": [0, 1]}], [{"joints": [1]}]
    refused(save(tmp_path, gltf), r"attributes\.JOINTS_0: must be unsigned byte or unsigned short, got")


def test_an_unnormalizable_rotation_is_refused(tmp_path):
    gltf = triangle_gltf()
    gltf["nodes"][0]["rotation"] = [0, 0, 0, 0]
    refused(save(tmp_path, gltf), r"nodes\[0\]\.rotation: has length 0.0, which cannot be normalized")
    gltf["nodes"][0]["rotation"] = [1e308, 1e308, 0, 0]
    refused(save(tmp_path, gltf), r"nodes\[0\]\.rotation: holds 1e\+308, past float32 range")


# -- extensions -----------------------------------------------------------------------------


def test_a_required_extension_that_is_not_supported_is_refused_by_name(tmp_path):
    gltf = {**triangle_gltf(), "extensionsUsed": ["KHR_materials_variants"], "extensionsRequired": ["KHR_materials_variants"]}
    refused(save(tmp_path, gltf), r"extensionsRequired\[0\]: 'KHR_materials_variants' is required but not supported "
                                  r"\(supported: KHR_mesh_quantization, KHR_draco_mesh_compression, ")


def test_an_extension_only_used_is_a_warning(tmp_path):
    gltf = {**triangle_gltf(), "extensionsUsed": ["KHR_mesh_quantization", "KHR_materials_sheen"]}
    summary = load_character(save(tmp_path, gltf)).summary()
    assert summary["warnings"] == ["extensionsUsed[1]: 'KHR_materials_sheen' is not supported; ignored"]


@pytest.mark.parametrize("extension, where, message", [
    ("KHR_draco_mesh_compression", "primitive", "does not decode as a Draco mesh"),
    ("EXT_meshopt_compression", "view", "does not decode: Failed to decode vertex buffer"),
])
def test_compressed_data_that_does_not_decode_is_named(tmp_path, extension, where, message):
    gltf = triangle_gltf()
    if where == "primitive":
        gltf["meshes"][0]["primitives"][0].update(indices=0, extensions={extension: {
            "bufferView": 0, "attributes": {"POSITION": 0}}})
    else:
        gltf["bufferViews"][0]["extensions"] = {extension: {"buffer": 0, "byteLength": 36, "count": 3,
                                                            "byteStride": 12, "mode": "ATTRIBUTES"}}
    refused(save(tmp_path, gltf), rf"extensions\.{extension}: {message}")


def test_a_view_of_a_fallback_buffer_without_the_extension_is_named(tmp_path):
    gltf = triangle_gltf()
    gltf["buffers"].append({"byteLength": 36, "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
    gltf["bufferViews"][0]["buffer"] = 1
    refused(save(tmp_path, gltf), r"bufferViews\[0\]\.buffer: buffer 1 is a fallback of EXT_meshopt_compression "
                                  r"and holds no data")


# -- images ------------------------------------------------------------------------------


def png(width, height, pixels=None):
    """A PNG whose header says ``width`` x ``height``, with real pixels or a few bytes."""
    if pixels is not None:
        from PIL import Image
        out = io.BytesIO()
        Image.fromarray(pixels).save(out, "PNG")
        return out.getvalue()

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(bytes(64))) + chunk(b"IEND", b"")


def image_document(tmp_path, images):
    gltf = {"asset": {"version": "2.0"}, "images": [{"uri": "data:image/png;base64," + base64.b64encode(i).decode()}
                                                     for i in images]}
    return Document.load(save(tmp_path, gltf))


def test_a_good_image_is_returned(tmp_path):
    data = png(8, 4, np.zeros((4, 8, 3), np.uint8))
    assert image_document(tmp_path, [data]).image_bytes(0) == data


@pytest.mark.parametrize("data, message", [
    (png(8193, 8192), rf"images\[0\]: is 8193 x 8192 pixels, more than the {IMAGE_PIXELS} read"),
    (png(100000, 100000), r"images\[0\]: does not decode as an image: .*decompression bomb"),
    (b"GIF89a" + bytes(64), r"images\[0\]: is neither PNG nor JPEG"),
    (png(8, 4, np.zeros((4, 8, 3), np.uint8))[:20], r"images\[0\]: does not decode as an image"),
])
def test_images_too_large_or_damaged_in_their_header_are_refused(tmp_path, data, message):
    with pytest.raises(GltfError, match=message):
        image_document(tmp_path, [data]).image_bytes(0)


def test_a_files_images_are_bounded_together(tmp_path):
    document = image_document(tmp_path, [png(8192, 8192)] * 3)
    document.image_bytes(0), document.image_bytes(1)
    with pytest.raises(GltfError, match=r"images\[2\]: the file's images hold more than"):
        document.image_bytes(2)


def test_every_case_here_starts_from_a_file_that_loads(tmp_path):
    assert load_character(save(tmp_path, copy.deepcopy(triangle_gltf()))).mesh.vertex_count == 3
