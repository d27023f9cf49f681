"""Edges of the glTF reader: texture-only required extensions, names megabytes long,
and GLB chunks left unpadded."""

import base64
import json
import struct

import numpy as np
import pytest

from artprt.exporter import GltfError, load_character
from artprt.exporter.gltf_document import MESSAGE_LENGTH, Document
from artprt.exporter.textures import base_color_images
from rigs import two_bone_rig
from helpers import artprt
from gltf_files import save, triangle_gltf
from gltf_files import png_bytes


def textured(gltf, extension, fallback):
    """``gltf`` with a material whose texture's image is in ``extension``'s format (and a
    PNG ``source`` too when ``fallback``), that extension required."""
    png = "data:image/png;base64," + base64.b64encode(png_bytes(np.zeros((2, 2, 3), np.uint8) + 90)).decode()
    gltf["images"] = [{"uri": png}, {"uri": "texture.bin", "mimeType": "image/avif"}]
    texture = {"extensions": {extension: {"source": 1}}}
    if fallback:
        texture["source"] = 0
    gltf["textures"] = [texture]
    gltf["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    gltf["meshes"][0]["primitives"][0]["material"] = 0
    gltf["extensionsUsed"] = gltf["extensionsRequired"] = [extension]
    return gltf


@pytest.mark.parametrize("extension", ["EXT_texture_avif", "MSFT_texture_dds", "KHR_texture_basisu"])
def test_a_required_texture_format_does_not_stop_the_geometry(tmp_path, extension):
    path = save(tmp_path, textured(triangle_gltf(), extension, fallback=False))
    character = load_character(path)
    assert character.mesh.vertex_count == 3
    assert any(extension in w and "texture images only" in w for w in character.warnings)
    with pytest.raises(GltfError) as caught:
        base_color_images(path)
    assert str(caught.value) == (f"{path}: textures[0].extensions.{extension}: the texture's only image is "
                                 f"{extension}'s, which artprt does not decode (PNG and JPEG are)")


def test_a_texture_with_a_png_fallback_draws_it(tmp_path):
    path = save(tmp_path, textured(triangle_gltf(), "EXT_texture_avif", fallback=True))
    np.testing.assert_array_equal(base_color_images(path)[0], np.full((2, 2, 3), 90, np.uint8))


def test_inspect_reads_a_file_that_requires_a_texture_format(tmp_path):
    path = save(tmp_path, textured(triangle_gltf(), "KHR_texture_basisu", fallback=False))
    result = artprt("inspect", path)
    assert result.returncode == 0, result.stderr
    assert "KHR_texture_basisu is required for texture images only" in result.stdout + result.stderr


def test_a_geometry_extension_required_is_still_refused(tmp_path):
    gltf = triangle_gltf()
    gltf["extensionsRequired"] = ["KHR_mesh_gpu_instancing"]
    with pytest.raises(GltfError, match="KHR_mesh_gpu_instancing' is required but not supported"):
        load_character(save(tmp_path, gltf))


# -- long strings ------------------------------------------------------------------------


def test_an_error_naming_a_megabyte_long_clip_stays_one_short_line(tmp_path):
    b = two_bone_rig()
    b.gltf.animations[0].name = "dance" + "é" * 300_000
    path = tmp_path / "long.glb"
    path.write_bytes(b.glb_bytes())
    result = artprt("bake", path, "--clips", "wave", "--rays", "4", "--no-cache", "-o", tmp_path / "x.npz")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no clip named 'wave'" in lines[0] and len(lines[0]) < 2 * MESSAGE_LENGTH


def test_a_long_error_message_is_cut_and_says_so():
    error = GltfError("f.glb", "nodes[2].name", "x" * 10_000)
    assert len(str(error)) < MESSAGE_LENGTH + 100 and str(error).endswith("(cut from 10,000 characters)")


# -- GLB padding ------------------------------------------------------------------------------


def glb(json_chunk, blob):
    body = struct.pack("<II", len(json_chunk), 0x4E4F534A) + json_chunk
    body += b"\0" * (-len(body) % 4) if len(json_chunk) % 4 == 0 else b""
    body += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


@pytest.mark.parametrize("short_by", [1, 2, 3])
def test_an_unpadded_json_chunk_is_named_as_such(tmp_path, short_by):
    b = two_bone_rig()
    gltf = json.loads(b.gltf.to_json())
    gltf["buffers"] = [{"byteLength": len(b.blob)}]
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4 + 4 - short_by)  # a multiple of 4, less short_by
    path = tmp_path / "unpadded.glb"
    path.write_bytes(glb(text, bytes(b.blob)))
    with pytest.raises(GltfError) as caught:
        Document.load(path)
    assert str(caught.value) == (f"{path}: GLB chunk at byte 12 is {len(text)} bytes long and the next chunk "
                                 f"starts right after it, at byte {20 + len(text)}: GLB chunks must be padded to "
                                 "a multiple of 4 bytes")


def test_an_unpadded_last_chunk_is_read(tmp_path):
    b = two_bone_rig()
    blob = bytes(b.blob) + b"\0"  # one byte past a multiple of 4, at the end of the file
    gltf = json.loads(b.gltf.to_json())
    gltf["buffers"] = [{"byteLength": len(b.blob)}]
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    path = tmp_path / "tail.glb"
    path.write_bytes(glb(text, blob))
    assert load_character(path).mesh.vertex_count == 4
