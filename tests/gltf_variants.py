"""Compressed and quantized variants of a .glb, written in the tests as asset pipelines
write them (glTF Transform's ``draco``, ``meshopt`` and ``quantize``), with DracoPy's and
meshoptimizer's own encoders: nothing binary is committed.

Each variant keeps the source's JSON (nodes, skins, clips) and its binary buffer, appends
the re-encoded data and points the accessors at it, so a reader that ignored the
extension would read wrong or missing data, never the source's.
"""

import ctypes
import json
import struct

import DracoPy
import meshoptimizer
import numpy as np
from meshoptimizer._loader import lib as meshopt_lib  # the package binds the filters' decoders only

from artprt.exporter.gltf_document import Document

DRACO, MESHOPT, QUANTIZATION = "KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_mesh_quantization"
BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
ITEMSIZE = {BYTE: 1, UNSIGNED_BYTE: 1, SHORT: 2, UNSIGNED_SHORT: 2, UNSIGNED_INT: 4, FLOAT: 4}
DTYPES = {BYTE: np.int8, UNSIGNED_BYTE: np.uint8, SHORT: np.int16, UNSIGNED_SHORT: np.uint16,
          UNSIGNED_INT: np.uint32, FLOAT: np.float32}


class Variant:
    """A source .glb's JSON and binary buffer, to which re-encoded data is appended."""

    def __init__(self, source):
        self.doc = Document.load(source)
        self.gltf = json.loads(json.dumps(self.doc.json))
        self.blob = bytearray(self.doc.buffers[0])

    def values(self, accessor):
        """An accessor's values as the reader gives them (normalized integers as floats)."""
        return np.asarray(self.doc.accessor(accessor, "variant"))

    def append(self, data):
        """Append bytes to buffer 0; returns their offset."""
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        offset = len(self.blob)
        self.blob.extend(data)
        return offset

    def add_view(self, data, **fields):
        view = {"buffer": 0, "byteOffset": self.append(data), "byteLength": len(data), **fields}
        self.gltf["bufferViews"].append(view)
        return len(self.gltf["bufferViews"]) - 1

    def add_accessor(self, **fields):
        self.gltf["accessors"].append(fields)
        return len(self.gltf["accessors"]) - 1

    def require(self, *extensions):
        for key in ("extensionsUsed", "extensionsRequired"):
            self.gltf[key] = sorted(set(self.gltf.get(key, [])) | set(extensions))

    def triangle_primitives(self):
        for mesh in self.gltf.get("meshes", []):
            for primitive in mesh["primitives"]:
                if primitive.get("mode", 4) == 4:
                    yield primitive

    def write(self, path):
        self.gltf["buffers"][0] = {"byteLength": len(self.blob), **{
            k: v for k, v in self.gltf["buffers"][0].items() if k not in ("byteLength", "uri")}}
        text = json.dumps(self.gltf).encode()
        text += b" " * (-len(text) % 4)
        blob = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
        chunks = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
        path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)
        return path


# -- KHR_draco_mesh_compression -----------------------------------------------------------


def draco_variant(source, target):
    """Every triangle primitive Draco-compressed (16-bit positions, as glTF Transform's
    default 14 bits would be coarser than the tests' tolerance on a 2 m character); Draco
    reorders and welds vertices unless the primitive has morph targets."""
    variant = Variant(source)
    for primitive in variant.triangle_primitives():
        _compress_with_draco(variant, primitive)
    variant.require(DRACO)
    return variant.write(target)


def _compress_with_draco(variant, primitive):
    attributes = primitive["attributes"]
    positions = variant.values(attributes["POSITION"]).astype(np.float32)
    faces = (variant.values(primitive["indices"]).reshape(-1, 3) if "indices" in primitive
             else np.arange(len(positions)).reshape(-1, 3)).astype(np.uint32)
    named = {"NORMAL": "normals", "TEXCOORD_0": "tex_coord"}
    extra = {key: variant.values(attributes[key]) for key in named if key in attributes}
    generic = {}
    if "JOINTS_0" in attributes:
        generic = {100: variant.values(attributes["JOINTS_0"]).astype(np.uint16),
                   101: variant.values(attributes["WEIGHTS_0"]).astype(np.float32)}
    encoded = DracoPy.encode(positions, faces, quantization_bits=16, compression_level=7,
                             preserve_order="targets" in primitive, generic_attributes=generic or None,
                             normal_quantization_bits=12, tex_coord_quantization_bits=14,
                             **{named[key]: values.astype(np.float64) for key, values in extra.items()})
    decoded = DracoPy.decode(encoded)
    ids = {a["attribute_type"]: a["unique_id"] for a in decoded.attributes if a["attribute_type"] != 4}
    semantics = {"POSITION": ids[0], **{k: ids[{"NORMAL": 1, "TEXCOORD_0": 3}[k]] for k in extra}}
    if generic:
        semantics.update(JOINTS_0=100, WEIGHTS_0=101)
    count = len(decoded.points)
    layout = {"POSITION": (FLOAT, "VEC3"), "NORMAL": (FLOAT, "VEC3"), "TEXCOORD_0": (FLOAT, "VEC2"),
              "JOINTS_0": (UNSIGNED_SHORT, "VEC4"), "WEIGHTS_0": (FLOAT, "VEC4")}
    for key in list(attributes):
        if key in semantics:
            component, kind = layout[key]
            attributes[key] = variant.add_accessor(componentType=component, count=count, type=kind)
        elif "targets" not in primitive:
            del attributes[key]  # not encoded, and no longer in the vertices' order
    primitive["indices"] = variant.add_accessor(componentType=UNSIGNED_INT, count=int(decoded.faces.size),
                                                type="SCALAR")
    primitive.setdefault("extensions", {})[DRACO] = {"bufferView": variant.add_view(encoded),
                                                     "attributes": semantics}


# -- EXT_meshopt_compression --------------------------------------------------------------


def meshopt_variant(source, target):
    """Every accessor of meshes, skins and clips meshopt-encoded into views of a fallback
    buffer that holds no data: normals octahedral (8 bit), positions, translations and
    scales exponential (20-bit mantissas: at 24 this encoder wraps values just under a
    power of two), linear rotations quaternion-filtered (16 bit), indices as
    triangles, the rest plain attributes; quantized types need KHR_mesh_quantization."""
    variant = Variant(source)
    variant.gltf["buffers"].append({"byteLength": 0, "extensions": {MESHOPT: {"fallback": True}}})
    for index, role in _accessor_roles(variant.gltf).items():
        _encode_with_meshopt(variant, index, role)
    variant.gltf["buffers"][1]["byteLength"] = max(variant.gltf["buffers"][1]["byteLength"], 4)
    variant.require(MESHOPT, QUANTIZATION)
    return variant.write(target)


def _accessor_roles(gltf):
    """{accessor: how to encode it} for every accessor the character uses."""
    roles = {}
    for primitive in (p for mesh in gltf.get("meshes", []) for p in mesh["primitives"]):
        for key, accessor in primitive["attributes"].items():
            roles.setdefault(accessor, {"NORMAL": "normal", "POSITION": "exponential"}.get(key, "plain"))
        if "indices" in primitive:
            roles.setdefault(primitive["indices"], "triangles" if primitive.get("mode", 4) == 4 else "plain")
        for target in primitive.get("targets", []):
            for accessor in target.values():
                roles.setdefault(accessor, "exponential")
    for skin in gltf.get("skins", []):
        if "inverseBindMatrices" in skin:
            roles.setdefault(skin["inverseBindMatrices"], "plain")
    for animation in gltf.get("animations", []):
        for channel in animation["channels"]:
            sampler = animation["samplers"][channel["sampler"]]
            path = channel["target"]["path"]
            linear = sampler.get("interpolation", "LINEAR") != "CUBICSPLINE"
            roles.setdefault(sampler["input"], "plain")
            roles.setdefault(sampler["output"], "quaternion" if path == "rotation" and linear
                             else "exponential" if path in ("translation", "scale") else "plain")
    return roles


def _encode_with_meshopt(variant, index, role):
    accessor = variant.gltf["accessors"][index]
    values = variant.values(index)
    values = (values.transpose(0, 2, 1) if values.ndim == 3 else values).reshape(accessor["count"], -1)  # column-major
    count = len(values)
    if role == "triangles":
        stride = 4 if values.max() > 65535 else 2
        encoded = meshoptimizer.encode_index_buffer(values.ravel().astype(np.uint32), count, int(values.max()) + 1)
        fields = {"componentType": UNSIGNED_INT if stride == 4 else UNSIGNED_SHORT, "normalized": False}
        mode, filter_name = "TRIANGLES", "NONE"
    else:
        data, stride, filter_name, fields = _filtered(role, values, accessor)
        encoded = meshoptimizer.encode_vertex_buffer(data.view(np.uint8).reshape(count, stride), count, stride)
        mode = "ATTRIBUTES"
    fallback = variant.gltf["buffers"][1]
    view = {"buffer": 1, "byteOffset": fallback["byteLength"], "byteLength": count * stride,
            "extensions": {MESHOPT: {"buffer": 0, "byteOffset": variant.append(encoded), "byteLength": len(encoded),
                                     "byteStride": stride, "count": count, "mode": mode, "filter": filter_name}}}
    if role in ("normal",):
        view["byteStride"] = stride
    fallback["byteLength"] += count * stride + (-(count * stride) % 4)
    variant.gltf["bufferViews"].append(view)
    accessor.update(fields, bufferView=len(variant.gltf["bufferViews"]) - 1, byteOffset=0)
    accessor.pop("sparse", None)
    if not accessor.get("normalized"):
        accessor.pop("normalized", None)


def _filtered(role, values, accessor):
    """``(encoded elements, stride, filter, accessor fields)`` of one accessor."""
    count = len(values)
    if role == "normal":
        data = np.zeros((count, 4), np.int8)
        unit = np.hstack([values, np.zeros((count, 1))]).astype(np.float32)
        _encode_filter("Oct", data, count, 4, 8, unit)
        return data, 4, "OCTAHEDRAL", {"componentType": BYTE, "normalized": True}
    if role == "quaternion":
        data = np.zeros((count, 4), np.int16)
        _encode_filter("Quat", data, count, 8, 16, values.astype(np.float32))
        return data, 8, "QUATERNION", {"componentType": SHORT, "normalized": True}
    if role == "exponential":
        data = np.zeros(values.shape, np.uint32)
        _encode_filter("Exp", data, count, 4 * values.shape[1], 20, values.astype(np.float32), 0)
        return data, 4 * values.shape[1], "EXPONENTIAL", {"componentType": FLOAT, "normalized": False}
    dtype = np.dtype(DTYPES[accessor["componentType"]])
    stored = values if accessor.get("normalized") is not True else _unnormalize(values, dtype)
    data = np.ascontiguousarray(stored.astype(dtype))
    assert data.nbytes % (4 * count) == 0, f"{dtype} x {values.shape[1]} is not a multiple of 4 bytes"
    return data, data.nbytes // count, "NONE", {}


def _unnormalize(values, dtype):
    return np.round(values * np.iinfo(dtype).max)


def _encode_filter(name, destination, count, stride, bits, data, *mode):
    function = getattr(meshopt_lib, f"meshopt_encodeFilter{name}")
    function.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_int, ctypes.c_void_p] + \
        [ctypes.c_int] * len(mode)
    data = np.ascontiguousarray(data, dtype=np.float32)
    function(destination.ctypes.data, count, stride, bits, data.ctypes.data, *mode)


# -- KHR_mesh_quantization ------------------------------------------------------------------


def quantized_variant(source, target):
    """Mesh attributes in KHR_mesh_quantization's types: skinned positions as int16 with
    the dequantization folded into the skin's inverse bind matrices (as glTF Transform
    does), normals int8, texture coordinates and weights uint16, rotations int16, all normalized."""
    variant = Variant(source)
    for node in variant.gltf.get("nodes", []):
        if "mesh" in node and "skin" in node:
            _quantize_skinned_positions(variant, node)
    for primitive in (p for mesh in variant.gltf.get("meshes", []) for p in mesh["primitives"]):
        attributes = primitive["attributes"]
        for key, component in (("NORMAL", BYTE), ("TEXCOORD_0", UNSIGNED_SHORT), ("WEIGHTS_0", UNSIGNED_SHORT)):
            values = variant.values(attributes[key]) if key in attributes else None
            if values is not None and _fits_normalized(values, component):
                attributes[key] = _stored_as(variant, values, component, True)
    for animation in variant.gltf.get("animations", []):
        for channel in animation["channels"]:
            sampler = animation["samplers"][channel["sampler"]]
            if channel["target"]["path"] == "rotation" and sampler.get("interpolation") != "CUBICSPLINE":
                sampler["output"] = _stored_as(variant, variant.values(sampler["output"]), SHORT, True)
    variant.require(QUANTIZATION)
    return variant.write(target)


def _fits_normalized(values, component):
    """Whether ``values`` lie in the range a normalized ``component`` can hold (texture
    coordinates that tile past 1 do not)."""
    low = -1.0 if np.iinfo(DTYPES[component]).min < 0 else 0.0
    return values.min() >= low and values.max() <= 1.0


def _quantize_skinned_positions(variant, node):
    """int16 positions q with p = o + s q, and inverse bind matrices times that map."""
    mesh = variant.gltf["meshes"][node["mesh"]]
    positions = [variant.values(p["attributes"]["POSITION"]) for p in mesh["primitives"]]
    low, high = np.min([p.min(0) for p in positions], 0), np.max([p.max(0) for p in positions], 0)
    origin, step = (low + high) / 2, (high - low).max() / 2 / 32767
    for primitive, values in zip(mesh["primitives"], positions):
        quantized = np.round((values - origin) / step).astype(np.int16)
        primitive["attributes"]["POSITION"] = _stored_as(variant, quantized, SHORT, False)
    dequantize = np.eye(4)
    dequantize[:3, :3] *= step
    dequantize[:3, 3] = origin
    skin = dict(variant.gltf["skins"][node["skin"]])
    joints = len(skin["joints"])
    binds = variant.values(skin["inverseBindMatrices"]) if "inverseBindMatrices" in skin else np.tile(np.eye(4), (joints, 1, 1))
    skin["inverseBindMatrices"] = _stored_as(variant, (binds.astype(np.float64) @ dequantize).astype(np.float32), FLOAT, False)
    variant.gltf["skins"].append(skin)
    node["skin"] = len(variant.gltf["skins"]) - 1


def _stored_as(variant, values, component, normalized):
    """A new accessor holding ``values`` as ``component`` (normalized: scaled to its range)."""
    dtype = np.dtype(DTYPES[component])
    count = len(values)
    kind = {4: "VEC4", 3: "VEC3", 2: "VEC2", 1: "SCALAR", 16: "MAT4"}[values[0].size]
    stored = _unnormalize(values, dtype) if normalized else values
    if values.ndim == 3:  # matrices, column-major
        stored = stored.transpose(0, 2, 1)
    stored = np.ascontiguousarray(stored.reshape(count, -1)).astype(dtype)
    width = stored.shape[1] * dtype.itemsize
    padded = -(-width // 4) * 4  # vertex attributes' elements are 4-byte aligned
    rows = np.zeros((count, padded), np.uint8)
    rows[:, :width] = stored.view(np.uint8).reshape(count, width)
    view = variant.add_view(rows.tobytes(), **({"byteStride": padded} if padded != width else {}))
    fields = {"normalized": True} if normalized else {}
    return variant.add_accessor(bufferView=view, componentType=component, count=count, type=kind, **fields)
