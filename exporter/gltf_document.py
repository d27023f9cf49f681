"""A validating reader of glTF 2.0 containers, buffers and accessors.

Following cgltf and the Khronos validator, every index, offset, count and stride is
checked against what it points into before a byte is read, and every error names the
file and the JSON path of the offending value (``accessors[12].count``). The JSON is
kept as plain dicts so that those paths are the file's own; pygltflib is used to *write*
glTF (tests, the sample character, ``artprt pose``), not to read it, because its reader
accepts malformed files that this one must refuse.
"""

import base64
import json
import struct
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np

COMPONENT_TYPES = {
    5120: np.dtype(np.int8),
    5121: np.dtype(np.uint8),
    5122: np.dtype(np.int16),
    5123: np.dtype(np.uint16),
    5125: np.dtype(np.uint32),
    5126: np.dtype(np.float32),
}
TYPE_SHAPES = {
    "SCALAR": (1,), "VEC2": (2,), "VEC3": (3,), "VEC4": (4,),
    "MAT2": (2, 2), "MAT3": (3, 3), "MAT4": (4, 4),
}
GLB_MAGIC, GLB_JSON, GLB_BIN = b"glTF", 0x4E4F534A, 0x004E4942


class GltfError(ValueError):
    """A glTF file that cannot be read as it is; the message names file and JSON path."""

    def __init__(self, file, path, message):
        self.file, self.path = str(file), path
        super().__init__(f"{file}: {path}: {message}" if path else f"{file}: {message}")


class Document:
    """The JSON of a glTF file and its buffers' bytes, with checked access."""

    def __init__(self, file, gltf, buffers):
        self.file = Path(file)
        self.json = gltf
        self.buffers = buffers
        self._accessor_cache = {}

    @classmethod
    def load(cls, file):
        file = Path(file)
        try:
            raw = file.read_bytes()
        except OSError as exc:
            raise GltfError(file, "", f"cannot read file: {exc.strerror or exc}") from None
        if raw[:4] == GLB_MAGIC:
            gltf, blob = _split_glb(file, raw)
        else:
            gltf, blob = _parse_json(file, raw), None
        _check_asset(file, gltf)
        doc = cls(file, gltf, [])
        doc.buffers = [doc._load_buffer(i, blob) for i in range(len(doc.list("buffers")))]
        return doc

    # -- checked access to the JSON -------------------------------------------------

    def error(self, path, message):
        return GltfError(self.file, path, message)

    def list(self, key, obj=None, path=""):
        """The array ``obj[key]`` (top level by default); absent means empty."""
        obj = self.json if obj is None else obj
        value = obj.get(key, [])
        if not isinstance(value, list):
            raise self.error(_join(path, key), "must be an array")
        return value

    def item(self, key, index, path):
        """``json[key][index]`` after checking that ``index`` (found at ``path``) is valid."""
        items = self.list(key)
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(items):
            raise self.error(path, f"{index!r} is not a valid index into {key} ({len(items)} entries)")
        entry = items[index]
        if not isinstance(entry, dict):
            raise self.error(f"{key}[{index}]", "must be an object")
        return entry

    def integer(self, obj, key, path, default=None, minimum=0):
        value = obj.get(key, default)
        if value is None:
            raise self.error(_join(path, key), "is required")
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.error(_join(path, key), f"must be an integer >= {minimum}, got {value!r}")
        return value

    def numbers(self, obj, key, path, length, default):
        value = obj.get(key)
        if value is None:
            return np.array(default, dtype=np.float64)
        if (not isinstance(value, list) or len(value) != length
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
            raise self.error(_join(path, key), f"must be an array of {length} numbers")
        array = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(array)):
            raise self.error(_join(path, key), "must be finite")
        return array

    # -- buffers ----------------------------------------------------------------------

    def _load_buffer(self, index, blob):
        path = f"buffers[{index}]"
        buffer = self.item("buffers", index, path)
        length = self.integer(buffer, "byteLength", path, minimum=1)
        uri = buffer.get("uri")
        if uri is None:
            if index != 0 or blob is None:
                raise self.error(_join(path, "uri"), "is required outside a GLB's first buffer")
            data = blob
        elif not isinstance(uri, str):
            raise self.error(_join(path, "uri"), "must be a string")
        else:
            data = self._read_uri(uri, _join(path, "uri"))
        if len(data) < length:
            raise self.error(_join(path, "byteLength"),
                             f"is {length} but the buffer holds only {len(data)} bytes (truncated?)")
        return memoryview(data)[:length]

    def _read_uri(self, uri, path):
        """The bytes behind a buffer's or an image's ``uri``: a data: URI or a file beside this one."""
        return self._decode_data_uri(uri, path) if uri.startswith("data:") else self._read_external(uri, path)

    def _decode_data_uri(self, uri, path):
        header, _, payload = uri.partition(",")
        if not header.endswith(";base64"):
            raise self.error(path, "data URI must be base64-encoded")
        try:
            return base64.b64decode(payload, validate=True)
        except ValueError:
            raise self.error(path, "data URI is not valid base64") from None

    def _read_external(self, uri, path):
        parts = urlsplit(uri)
        if parts.scheme or parts.netloc:
            raise self.error(path, f"URI scheme {parts.scheme or 'with host'!r} is refused; "
                                   "only relative paths and data: URIs are read")
        relative = unquote(parts.path)
        if relative.startswith(("/", "\\")) or Path(relative).is_absolute():
            raise self.error(path, f"absolute path {relative!r} is refused")
        base = self.file.parent.resolve()
        target = (base / relative).resolve()
        if not target.is_relative_to(base):
            raise self.error(path, f"{relative!r} climbs out of the file's folder")
        try:
            return target.read_bytes()
        except OSError:
            raise self.error(path, f"cannot read {relative!r} next to the file") from None

    def image_bytes(self, index):
        """The encoded bytes (PNG, JPEG, …) of ``images[index]``, from its buffer view or URI."""
        path = f"images[{index}]"
        image = self.item("images", index, path)
        if "bufferView" in image:
            data, _ = self._view(self.integer(image, "bufferView", path), _join(path, "bufferView"))
            return bytes(data)
        uri = image.get("uri")
        if not isinstance(uri, str):
            raise self.error(path, "needs a bufferView or a uri")
        return self._read_uri(uri, _join(path, "uri"))

    # -- accessors --------------------------------------------------------------------

    def accessor(self, index, path):
        """The data of accessor ``index`` (referenced at ``path``) as ``(count, *shape)``.

        Integer types come back as they are stored; normalized integers are mapped to
        float32 by the spec's rules; floats are float32. The result is read-only and
        cached, since skins and clips often share accessors.
        """
        self.item("accessors", index, path)
        if index not in self._accessor_cache:
            data = self._read_accessor(index)
            data.flags.writeable = False
            self._accessor_cache[index] = data
        return self._accessor_cache[index]

    def accessor_info(self, index, path):
        """``(componentType dtype, type name, count)`` of an accessor, checked."""
        accessor = self.item("accessors", index, path)
        apath = f"accessors[{index}]"
        dtype = self._component_type(accessor, apath)
        kind = accessor.get("type")
        if kind not in TYPE_SHAPES:
            raise self.error(_join(apath, "type"), f"unknown type {kind!r}")
        return dtype, kind, self.integer(accessor, "count", apath, minimum=1)

    def _component_type(self, obj, path):
        code = obj.get("componentType")
        if code not in COMPONENT_TYPES:
            raise self.error(_join(path, "componentType"), f"unknown component type {code!r}")
        return COMPONENT_TYPES[code]

    def _read_accessor(self, index):
        path = f"accessors[{index}]"
        accessor = self.json["accessors"][index]
        dtype, kind, count = self.accessor_info(index, path)
        shape = TYPE_SHAPES[kind]
        normalized = accessor.get("normalized", False)
        if normalized and dtype.kind == "f" or normalized and dtype == np.uint32:
            raise self.error(_join(path, "normalized"), f"is not allowed for {dtype}")
        if "bufferView" in accessor:
            data = self._read_elements(accessor, path, dtype, shape, count)
        else:
            data = np.zeros((count,) + shape, dtype=dtype)
        if "sparse" in accessor:
            self._apply_sparse(accessor["sparse"], _join(path, "sparse"), data, dtype, shape)
        if normalized:
            data = _normalize(data)
        if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
            raise self.error(path, "holds NaN or infinite values")
        return data

    def _view(self, index, path):
        """``(bytes of buffer view, its byteStride or None)``, bounds-checked."""
        view = self.item("bufferViews", index, path)
        vpath = f"bufferViews[{index}]"
        buffer_index = self.integer(view, "buffer", vpath)
        self.item("buffers", buffer_index, _join(vpath, "buffer"))
        buffer = self.buffers[buffer_index]
        offset = self.integer(view, "byteOffset", vpath, default=0)
        length = self.integer(view, "byteLength", vpath, minimum=1)
        if offset + length > len(buffer):
            raise self.error(_join(vpath, "byteLength"),
                             f"offset {offset} + length {length} runs past buffer {buffer_index} "
                             f"({len(buffer)} bytes)")
        stride = view.get("byteStride")
        if stride is not None:
            stride = self.integer(view, "byteStride", vpath, minimum=1)
        return buffer[offset:offset + length], stride

    def _read_elements(self, accessor, path, dtype, shape, count):
        view_index = self.integer(accessor, "bufferView", path)
        data, stride = self._view(view_index, _join(path, "bufferView"))
        offset = self.integer(accessor, "byteOffset", path, default=0)
        if offset % dtype.itemsize:
            raise self.error(_join(path, "byteOffset"), f"{offset} is not a multiple of {dtype.itemsize}")
        element_strides, element_size = _element_layout(dtype, shape)
        stride = element_size if stride is None else stride
        if stride < element_size:
            raise self.error(f"bufferViews[{view_index}].byteStride",
                             f"{stride} is smaller than one element of {path} ({element_size} bytes)")
        end = offset + stride * (count - 1) + element_size
        if end > len(data):
            raise self.error(_join(path, "count"),
                             f"{count} elements at offset {offset}, stride {stride} need {end} bytes "
                             f"but bufferViews[{view_index}] holds {len(data)}")
        array = np.ndarray((count,) + shape, dtype=dtype, buffer=data, offset=offset,
                           strides=(stride,) + element_strides)
        return array.copy()

    def _apply_sparse(self, sparse, path, data, dtype, shape):
        if not isinstance(sparse, dict):
            raise self.error(path, "must be an object")
        count = self.integer(sparse, "count", path, minimum=1)
        if count > len(data):
            raise self.error(_join(path, "count"), f"{count} exceeds the accessor's count {len(data)}")
        indices_obj, values_obj = sparse.get("indices"), sparse.get("values")
        if not isinstance(indices_obj, dict) or not isinstance(values_obj, dict):
            raise self.error(path, "needs indices and values objects")
        ipath, vpath = _join(path, "indices"), _join(path, "values")
        index_type = self._component_type(indices_obj, ipath)
        if index_type not in (np.uint8, np.uint16, np.uint32):
            raise self.error(_join(ipath, "componentType"), "must be an unsigned integer type")
        indices = self._packed(indices_obj, ipath, index_type, (1,), count)[:, 0]
        if np.any(indices >= len(data)):
            raise self.error(ipath, f"index {int(indices.max())} is out of range for {len(data)} elements")
        if np.any(np.diff(indices.astype(np.int64)) <= 0):
            raise self.error(ipath, "indices must be strictly increasing")
        data[indices] = self._packed(values_obj, vpath, dtype, shape, count)

    def _packed(self, obj, path, dtype, shape, count):
        """Tightly packed elements (sparse indices and values) from a buffer view."""
        data, _ = self._view(self.integer(obj, "bufferView", path), _join(path, "bufferView"))
        offset = self.integer(obj, "byteOffset", path, default=0)
        element_strides, element_size = _element_layout(dtype, shape)
        end = offset + element_size * count
        if end > len(data):
            raise self.error(path, f"{count} elements need {end} bytes but the buffer view holds {len(data)}")
        return np.ndarray((count,) + shape, dtype=dtype, buffer=data, offset=offset,
                          strides=(element_size,) + element_strides).copy()


def _join(path, key):
    return f"{path}.{key}" if path else key


def _element_layout(dtype, shape):
    """Byte strides inside one element and its size; matrix columns are 4-byte aligned."""
    size = dtype.itemsize
    if len(shape) == 1:
        return (size,), size * shape[0]
    rows, columns = shape
    column_stride = -(-rows * size // 4) * 4
    # glTF matrices are column-major: element [r, c] lies at c * column_stride + r * size.
    return (size, column_stride), column_stride * columns


def _normalize(data):
    """Normalized integers to float32 by glTF's formulas (signed: max(c / max, -1))."""
    info = np.iinfo(data.dtype)
    result = data.astype(np.float32) / np.float32(info.max)
    return np.maximum(result, -1.0) if info.min < 0 else result


def _split_glb(file, raw):
    if len(raw) < 20:
        raise GltfError(file, "", "truncated GLB: shorter than its header")
    _, version, length = struct.unpack_from("<4sII", raw, 0)
    if version != 2:
        raise GltfError(file, "", f"GLB container version {version} is not supported (2 is)")
    if length > len(raw):
        raise GltfError(file, "", f"truncated GLB: header says {length} bytes, file has {len(raw)}")
    chunks, offset = [], 12
    while offset < length:
        if offset + 8 > length:
            raise GltfError(file, "", f"truncated GLB chunk header at byte {offset}")
        chunk_length, chunk_type = struct.unpack_from("<II", raw, offset)
        start, end = offset + 8, offset + 8 + chunk_length
        if end > length:
            raise GltfError(file, "", f"truncated GLB: chunk at byte {offset} needs {chunk_length} "
                                      f"bytes, {length - start} remain")
        chunks.append((chunk_type, raw[start:end]))
        offset = end + (-chunk_length % 4)
    if not chunks or chunks[0][0] != GLB_JSON:
        raise GltfError(file, "", "GLB does not start with a JSON chunk")
    blob = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == GLB_BIN else None
    return _parse_json(file, chunks[0][1]), blob


def _parse_json(file, raw):
    try:
        gltf = json.loads(raw.decode("utf-8").rstrip(" \x00"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GltfError(file, "", f"not valid glTF JSON: {exc}") from None
    if not isinstance(gltf, dict):
        raise GltfError(file, "", "glTF JSON must be an object")
    return gltf


def _check_asset(file, gltf):
    asset = gltf.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str):
        raise GltfError(file, "asset.version", "is required")
    if version.split(".")[0] != "2":
        raise GltfError(file, "asset.version", f"glTF {version} is not supported (2.x is)")
