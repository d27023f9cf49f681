"""Compressed and quantized glTF (Draco, meshopt, KHR_mesh_quantization) import as the
original does: the same joints and clips, and posed meshes within the quantization.
The variants are written in the tests (gltf_variants.py); Draco may weld and reorder
vertices, so meshes are compared by nearest neighbours, both ways."""

import json
import struct
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from artprt.exporter import GltfError, load_character
from artprt.exporter import gltf_compression
from artprt.exporter.gltf_document import Document
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import shared_asset
from gltf_variants import DRACO, MESHOPT, QUANTIZATION, draco_variant, meshopt_variant, quantized_variant

VARIANTS = {"draco": draco_variant, "meshopt": meshopt_variant, "quantized": quantized_variant}
EXTENSION = {"draco": DRACO, "meshopt": MESHOPT, "quantized": QUANTIZATION}
TOLERANCE = {"draco": 2e-3, "meshopt": 2e-3, "quantized": 2e-4}  # of the bounding-box diagonal
SHARED_POSES = {"Fox.glb": ("Walk", 0.3), "RobotExpressive.glb": ("Wave", 0.8), "BrainStem.glb": ("animation_0", 5.0)}


@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    """``variants(source, kind)``: the path of that variant, written once per module."""
    folder, written = tmp_path_factory.mktemp("variants"), {}

    def variant(source, kind):
        if (source, kind) not in written:
            written[source, kind] = VARIANTS[kind](source, folder / f"{source.stem}.{kind}.glb")
        return written[source, kind]
    return variant


def deviation(original, variant):
    """The largest distance from a vertex of either mesh to the other's nearest vertex,
    over the original's bounding-box diagonal."""
    ahead, _ = cKDTree(original).query(variant)
    behind, _ = cKDTree(variant).query(original)
    return max(ahead.max(), behind.max()) / np.linalg.norm(np.ptp(original, axis=0))


def posed(character, clip, time):
    return character.rig.skin(character.clip(clip).sample(time))[0]


def joint_names(character):
    return [character.skeleton.names[j] for j in character.skeleton.joints]


def clip_summary(character):
    return [(clip.name, round(clip.duration, 6)) for clip in character.clips.values()]


def required_extensions(path):
    data = path.read_bytes()
    return json.loads(data[20:20 + struct.unpack_from("<I", data, 12)[0]])["extensionsRequired"]


def assert_imports_like(original_path, variant_path, kind, poses):
    original, variant = load_character(original_path), load_character(variant_path)
    assert EXTENSION[kind] in required_extensions(variant_path)
    assert joint_names(variant) == joint_names(original)
    assert clip_summary(variant) == clip_summary(original)
    for clip, time in poses:
        assert deviation(posed(original, clip, time), posed(variant, clip, time)) <= TOLERANCE[kind], (clip, time)


@pytest.mark.parametrize("kind", VARIANTS)
def test_sample_character_variants_pose_like_the_original(variants, kind):
    assert_imports_like(SAMPLE_PATH, variants(SAMPLE_PATH, kind), kind, [("walk", 0.35), ("crouch", 1.0)])


@pytest.mark.parametrize("kind", VARIANTS)
@pytest.mark.parametrize("name", SHARED_POSES)
def test_shared_character_variants_pose_like_the_original(variants, name, kind):
    path = shared_asset(name)
    assert_imports_like(path, variants(path, kind), kind, [SHARED_POSES[name]])


def test_a_reader_without_the_extension_would_read_garbage(variants):
    """The variants carry no uncompressed copy: the Draco accessors have no bufferView and
    the meshopt views lie in a fallback buffer without data."""
    draco = json.loads(_json_chunk(variants(SAMPLE_PATH, "draco")))
    positions = [draco["accessors"][p["attributes"]["POSITION"]] for m in draco["meshes"] for p in m["primitives"]]
    assert all("bufferView" not in a for a in positions)
    meshopt = json.loads(_json_chunk(variants(SAMPLE_PATH, "meshopt")))
    assert meshopt["buffers"][1] == {"byteLength": meshopt["buffers"][1]["byteLength"],
                                     "extensions": {MESHOPT: {"fallback": True}}}
    filters = {v["extensions"][MESHOPT]["filter"] for v in meshopt["bufferViews"] if "extensions" in v}
    assert filters == {"NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL"}


def test_meshopt_normals_decode_through_the_octahedral_filter(variants):
    original, variant = load_character(SAMPLE_PATH), load_character(variants(SAMPLE_PATH, "meshopt"))
    assert variant.mesh.vertex_count == original.mesh.vertex_count  # meshopt keeps the order
    cosines = np.einsum("ij,ij->i", original.mesh.normals, variant.mesh.normals)
    assert cosines.min() > np.cos(np.radians(2))  # 8-bit octahedral: about a degree


def _json_chunk(path):
    data = path.read_bytes()
    return data[20:20 + struct.unpack_from("<I", data, 12)[0]]


@pytest.mark.parametrize("kind, module", [("meshopt", "meshoptimizer"), ("draco", "DracoPy")])
def test_a_missing_decoder_is_named_with_its_install(variants, monkeypatch, kind, module):
    path = variants(SAMPLE_PATH, kind)
    monkeypatch.setattr(gltf_compression, "decoder_installed", lambda extension: False)
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(GltfError, match=rf"extensionsRequired\[\d\]: {EXTENSION[kind]} is required and its "
                                        rf"decoder is not installed: pip install"):
        load_character(path)


def test_without_the_meshopt_decoder_a_fallback_with_data_is_read(variants, tmp_path, monkeypatch):
    """Where the extension is only used and its fallback buffer has data, a reader
    without the decoder reads that data, as the extension intends."""
    compressed = variants(SAMPLE_PATH, "meshopt")
    doc = Document.load(compressed)
    gltf = json.loads(json.dumps(doc.json))
    fallback = bytearray(gltf["buffers"][1]["byteLength"])
    for index, view in enumerate(gltf["bufferViews"]):
        if view["buffer"] == 1:  # its decoded bytes, where the fallback keeps them
            decoded = doc.view_bytes(index, "test")
            fallback[view["byteOffset"]:view["byteOffset"] + len(decoded)] = decoded
    (tmp_path / "compressed.bin").write_bytes(doc.buffers[0])
    (tmp_path / "fallback.bin").write_bytes(fallback)
    gltf["buffers"][0] = {"byteLength": len(doc.buffers[0]), "uri": "compressed.bin"}
    gltf["buffers"][1]["uri"] = "fallback.bin"
    gltf["extensionsRequired"] = [QUANTIZATION]
    path = tmp_path / "fallback.gltf"
    path.write_text(json.dumps(gltf))
    expected = load_character(compressed).mesh.positions
    monkeypatch.setattr(gltf_compression, "decoder_installed", lambda extension: False)
    monkeypatch.setitem(sys.modules, "meshoptimizer", None)
    assert np.array_equal(load_character(path).mesh.positions, expected)
    gltf["buffers"][1].pop("uri")
    path.write_text(json.dumps(gltf))
    with pytest.raises(GltfError, match=r"EXT_meshopt_compression needs the meshoptimizer package, "
                                        r"which is not installed: pip install 'artprt\[meshopt\]'"):
        load_character(path)
