"""Fuzzing the glTF reader: whatever the JSON or the bytes (plain, Draco or meshopt), it
loads or raises GltfError, quickly, and allocates no more than the file's size warrants.
Allocation is what tracemalloc sees (Python and numpy), not the decoders' own C++ heaps."""

import json
import struct
import tracemalloc
from datetime import timedelta

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from prt_mutations import HUGE, flip, splice, truncate

from artprt.exporter import GltfError, load_character
from artprt.exporter.gltf_document import MEMORY_FLOOR, MEMORY_PER_STORED_BYTE
from gltf_variants import draco_variant, meshopt_variant
from rigs import two_bone_rig

FUZZ = settings(max_examples=40, deadline=timedelta(seconds=5),
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
BASES = ("plain", "draco", "meshopt")
JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.sampled_from(HUGE), st.integers(-2**70, 2**70), st.integers(-2, 70000),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
    st.sampled_from(["VEC3", "MAT4", "SCALAR", "rotation", "weights", "CUBICSPLINE", "TRIANGLES", "OCTAHEDRAL"]),
    st.lists(st.integers(-1, 40), max_size=5), st.dictionaries(st.text(max_size=3), st.integers(-1, 4), max_size=2),
)


def split(data):
    """``(JSON object, binary chunk)`` of a GLB."""
    json_length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + json_length]), data[20 + json_length + 8:]


def glb(gltf, blob):
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    """The two-bone rig as it is, Draco-compressed and meshopt-compressed: GLB bytes."""
    folder = tmp_path_factory.mktemp("fuzz_bases")
    plain = folder / "plain.glb"
    plain.write_bytes(two_bone_rig().glb_bytes())
    return Bases(plain=plain.read_bytes(), draco=draco_variant(plain, folder / "draco.glb").read_bytes(),
                 meshopt=meshopt_variant(plain, folder / "meshopt.glb").read_bytes())


class Bases(dict):
    """The bases by name; shown by name only, where hypothesis reports a failing case."""

    def __repr__(self):
        return f"Bases({', '.join(self)})"


@pytest.fixture(scope="module")
def target(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz") / "case.glb"


def survives(target, data):
    """Load one case under tracemalloc: GltfError or a character, and a bounded peak."""
    target.write_bytes(data)
    tracemalloc.start()
    try:
        load_character(target)
    except GltfError as exc:
        assert "\n" not in str(exc)
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    bound = 4 * (MEMORY_FLOOR + MEMORY_PER_STORED_BYTE * len(data))
    assert peak < bound, f"peak {peak} bytes for a {len(data)}-byte file"


def locations(node, path=()):
    """Every ``(path, key)`` in a JSON tree, where a value can be replaced or deleted."""
    keys = node.keys() if isinstance(node, dict) else range(len(node)) if isinstance(node, list) else ()
    for key in keys:
        yield path, key
        yield from locations(node[key], path + (key,))


def replaced(data, which, value, delete=False):
    """The GLB with one JSON value (the ``which``-th location) replaced or deleted."""
    gltf, blob = split(data)
    spots = list(locations(gltf))
    path, key = spots[which % len(spots)]
    parent = gltf
    for step in path:
        parent = parent[step]
    if delete:
        del parent[key]
    else:
        parent[key] = value
    return glb(gltf, blob)


def compressed_ranges(data):
    """``(start, end)`` byte ranges, in the GLB, of the compressed payloads."""
    gltf, _ = split(data)
    blob_start = 20 + struct.unpack_from("<I", data, 12)[0] + 8
    ranges = []
    for view in gltf["bufferViews"]:
        source = view.get("extensions", {}).get("EXT_meshopt_compression", view)
        ranges.append((source.get("byteOffset", 0), source["byteLength"]) if source is not view else None)
    for mesh in gltf["meshes"]:
        for primitive in mesh["primitives"]:
            draco = primitive.get("extensions", {}).get("KHR_draco_mesh_compression")
            if draco:
                view = gltf["bufferViews"][draco["bufferView"]]
                ranges.append((view.get("byteOffset", 0), view["byteLength"]))
    return [(blob_start + offset, blob_start + offset + length) for offset, length in filter(None, ranges)]


def test_the_bases_load_and_are_compressed(bases, target):
    for data in bases.values():
        target.write_bytes(data)
        character = load_character(target)  # Draco splits the rig's 4 vertices per face
        assert character.joint_count() == 2 and character.mesh.vertex_count >= 4 and len(character.clips) == 1
    assert compressed_ranges(bases["draco"]) and compressed_ranges(bases["meshopt"])
    assert not compressed_ranges(bases["plain"])


@FUZZ
@given(base=st.sampled_from(BASES), which=st.integers(0, 10**6), value=JSON_VALUES)
def test_json_values_replaced(bases, target, base, which, value):
    survives(target, replaced(bases[base], which, value))


@FUZZ
@given(base=st.sampled_from(BASES), which=st.integers(0, 10**6))
def test_json_values_deleted(bases, target, base, which):
    survives(target, replaced(bases[base], which, None, delete=True))


@FUZZ
@given(base=st.sampled_from(BASES), bits=st.lists(st.integers(0, 10**7), min_size=1, max_size=6))
def test_bit_flips_anywhere(bases, target, base, bits):
    survives(target, flip(bases[base], bits))


@FUZZ
@given(base=st.sampled_from(("draco", "meshopt")), which=st.integers(0, 100), bits=st.lists(st.integers(0, 10**6),
       min_size=1, max_size=8), chunk=st.binary(max_size=16))
def test_compressed_payloads_corrupted(bases, target, base, which, bits, chunk):
    data = bases[base]
    start, end = compressed_ranges(data)[which % len(compressed_ranges(data))]
    payload = flip(data[start:end], bits)
    if chunk:
        payload = splice(payload, bits[0], chunk)[:end - start].ljust(end - start, b"\0")
    survives(target, data[:start] + payload + data[end:])


@FUZZ
@given(base=st.sampled_from(BASES), at=st.integers(0, 10**6))
def test_truncations(bases, target, base, at):
    survives(target, truncate(bases[base], at % len(bases[base])))
