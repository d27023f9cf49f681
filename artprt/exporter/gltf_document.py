"""A validating reader of glTF 2.0 containers, buffers and accessors.

Following cgltf and the Khronos validator, every index, offset, count and stride is
checked against what it points into before a byte is read, and every error names the
file and the JSON path of the offending value (``accessors[12].count``). The JSON is
kept as plain dicts so that those paths are the file's own; pygltflib is used to *write*
glTF (tests, the sample character, ``artprt pose``), not to read it, because its reader
accepts malformed files that this one must refuse.

A few hundred bytes of JSON can describe gigabytes (an accessor without a bufferView is
``count`` zeros; thousands of nodes can instance one mesh; a compressed view names its
decoded size), so every accessor read and every decoded view is claimed against a budget
tied to the bytes the file actually holds, before anything is allocated. Files are read
only when they are regular files, and external buffers only as far as ``byteLength``.
"""

import base64
import io
import json
import reprlib
import struct
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np

from ..format.errors import ArtprtError
from ..format.files import read_regular
from . import gltf_compression
from .gltf_compression import MESHOPT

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
IMAGE_MAGICS = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff")  # the two image formats of core glTF
MEMORY_FLOOR = 2**24  # bytes of accessor data any file may describe ...
MEMORY_PER_STORED_BYTE = 64  # ... and this many more per byte it and its buffers hold
CLAIM_PER_COMPONENT = 8  # accessor data is claimed as float64, the importer's working type
IMAGE_PIXELS = 2**26  # an image may have up to 8192 x 8192 pixels ...
IMAGE_PIXELS_PER_FILE = 2**27  # ... and the images a file's textures read, this many in all
IMAGE_FILE_BYTES = 2**28  # an external image file may hold this many bytes
FLOAT32_MAX = float(np.finfo(np.float32).max)
MESSAGE_LENGTH = 500  # characters of an error's message, after the file and the JSON path


def shown(value):
    """A JSON value quoted for a one-line error, cut short and shallow: a value from a
    file can be megabytes long or nested a thousand deep."""
    return _SHORT_REPR.repr(value)


_SHORT_REPR = reprlib.Repr()
_SHORT_REPR.maxlevel, _SHORT_REPR.maxstring, _SHORT_REPR.maxlong, _SHORT_REPR.maxother = 3, 100, 40, 100


class GltfError(ArtprtError):
    """A glTF file that cannot be read as it is; the message names file and JSON path."""

    def __init__(self, file, path, message):
        self.file, self.path = str(file), path
        if len(message) > MESSAGE_LENGTH:  # a name from a file can be megabytes: the line stays a line
            message = f"{message[:MESSAGE_LENGTH]}… (cut from {len(message):,} characters)"
        super().__init__(f"{file}: {path}: {message}" if path else f"{file}: {message}")


class Document:
    """The JSON of a glTF file and its buffers' bytes, with checked access."""

    shown = staticmethod(shown)

    def __init__(self, file, gltf, buffers):
        self.file = Path(file)
        self.json = gltf
        self.buffers = buffers  # bytes of each buffer; None for a meshopt fallback never read
        self.stored_bytes = sum(len(b) for b in buffers if b is not None)
        self.claimed = 0
        self.image_pixels = 0
        self._accessor_cache = {}
        self._decoded_views = {}  # buffer view -> its bytes, decoded (EXT_meshopt_compression)
        self._decoded_accessors = {}  # accessor -> its values, decoded (KHR_draco_mesh_compression)
        self._draco_primitives = set()  # paths of the primitives decoded so far

    @classmethod
    def load(cls, file):
        file = Path(file)
        try:
            raw = read_regular(file)
        except OSError as exc:
            raise GltfError(file, "", f"cannot read file: {exc.strerror or exc}") from None
        if raw[:4] == GLB_MAGIC:
            gltf, blob = _split_glb(file, raw)
        else:
            gltf, blob = _parse_json(file, raw), None
        _check_asset(file, gltf)
        doc = cls(file, gltf, [])
        doc.stored_bytes = len(raw)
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
            raise self.error(path, f"{shown(index)} is not a valid index into {key} ({len(items)} entries)")
        entry = items[index]
        if not isinstance(entry, dict):
            raise self.error(f"{key}[{index}]", "must be an object")
        return entry

    def integer(self, obj, key, path, default=None, minimum=0):
        value = obj.get(key, default)
        if value is None:
            raise self.error(_join(path, key), "is required")
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.error(_join(path, key), f"must be an integer >= {minimum}, got {shown(value)}")
        return value

    def name(self, obj, path, default):
        """``obj``'s name, or ``default`` when it has none (or an empty one)."""
        value = obj.get("name")
        if value is not None and not isinstance(value, str):
            raise self.error(_join(path, "name"), f"must be a string, got {type(value).__name__}")
        return value or default

    def extension(self, obj, name, path):
        """``obj.extensions[name]`` (an object), or None when ``obj`` does not use it."""
        extensions = obj.get("extensions", {})
        if not isinstance(extensions, dict):
            raise self.error(_join(path, "extensions"), "must be an object")
        value = extensions.get(name)
        if value is not None and not isinstance(value, dict):
            raise self.error(_join(path, f"extensions.{name}"), "must be an object")
        return value

    def claim(self, nbytes, path):
        """Count ``nbytes`` that reading ``path`` makes against the file's budget, before
        they are allocated (see the module's docstring)."""
        self.claimed += nbytes
        limit = MEMORY_FLOOR + MEMORY_PER_STORED_BYTE * self.stored_bytes
        if self.claimed > limit:
            raise self.error(path, f"the file's data would take {_megabytes(self.claimed)} in all, more "
                                   f"than {self.stored_bytes} stored bytes may describe "
                                   f"({_megabytes(limit)})")

    def numbers(self, obj, key, path, length, default):
        """``obj[key]``, an array of ``length`` finite numbers, or ``default`` when absent."""
        array = self.number_list(obj, key, path, length)
        return np.array(default, dtype=np.float64) if array is None else array

    def number_list(self, obj, key, path, length=None):
        """``obj[key]``, an array of finite numbers (``length`` of them, if given), or None
        when absent."""
        value = obj.get(key)
        if value is None:
            return None
        if (not isinstance(value, list) or length is not None and len(value) != length
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
            raise self.error(_join(path, key), f"must be an array of {'' if length is None else f'{length} '}numbers")
        array = np.array([_as_float(x) for x in value], dtype=np.float64)
        if not np.all(np.isfinite(array)):
            raise self.error(_join(path, key), "must be finite")
        if np.any(np.abs(array) > FLOAT32_MAX):  # glTF's floats are float32, as every reader keeps them
            raise self.error(_join(path, key), f"holds {shown(float(np.abs(array).max()))}, past float32 range")
        return array

    def not_normalized(self, index, path, why):
        """Refuse accessor ``index`` (at ``path``) if it is marked normalized where the
        spec forbids it (indices, joint indices: they count, they do not measure)."""
        if self.item("accessors", index, path).get("normalized") is True:
            raise self.error(f"accessors[{index}].normalized", f"must not be true for {path}: {why}")

    # -- buffers ----------------------------------------------------------------------

    def _load_buffer(self, index, blob):
        path = f"buffers[{index}]"
        buffer = self.item("buffers", index, path)
        length = self.integer(buffer, "byteLength", path, minimum=1)
        uri = buffer.get("uri")
        if self._unread_fallback(buffer, path, uri):
            return None
        if uri is None:
            if index != 0 or blob is None:
                raise self.error(_join(path, "uri"), "is required outside a GLB's first buffer")
            data = blob
        elif not isinstance(uri, str):
            raise self.error(_join(path, "uri"), "must be a string")
        else:
            data = self._read_uri(uri, _join(path, "uri"), length)
        if len(data) < length:
            raise self.error(_join(path, "byteLength"),
                             f"is {length} but the buffer holds only {len(data)} bytes (truncated?)")
        return memoryview(data)[:length]

    def _unread_fallback(self, buffer, path, uri):
        """True for an EXT_meshopt_compression fallback buffer that need not be read: it
        has no data, or the decoder is there to read the compressed views instead."""
        extension = self.extension(buffer, MESHOPT, path)
        if extension is None or extension.get("fallback") is not True:
            return False
        return uri is None or gltf_compression.decoder_installed(MESHOPT)

    def _read_uri(self, uri, path, limit):
        """Up to ``limit`` bytes behind a buffer's or an image's ``uri``: a data: URI or a
        file beside this one."""
        if uri.startswith("data:"):
            return self._decode_data_uri(uri, path)
        return self._read_external(uri, path, limit)

    def _decode_data_uri(self, uri, path):
        header, _, payload = uri.partition(",")
        if not header.endswith(";base64"):
            raise self.error(path, "data URI must be base64-encoded")
        try:
            return base64.b64decode(payload, validate=True)
        except ValueError:
            raise self.error(path, "data URI is not valid base64") from None

    def _read_external(self, uri, path, limit):
        relative = self._relative_path(uri, path)
        base = self.file.parent.resolve()
        target = (base / relative).resolve()
        if not target.is_relative_to(base):
            raise self.error(path, f"{shown(relative)} climbs out of the file's folder")
        try:
            data = read_regular(target, limit)
        except OSError as exc:
            raise self.error(path, f"cannot read {shown(relative)} next to the file: {exc.strerror or exc}") from None
        self.stored_bytes += len(data)
        return data

    def _relative_path(self, uri, path):
        """The file path a URI names, refused unless it is relative and plain text."""
        parts = urlsplit(uri)
        if parts.scheme or parts.netloc:
            raise self.error(path, f"URI scheme {parts.scheme or 'with host'!r} is refused; "
                                   "only relative paths and data: URIs are read")
        relative = unquote(parts.path)
        if any(ord(c) < 32 or ord(c) == 127 for c in uri + relative):  # urlsplit drops some
            raise self.error(path, f"{shown(uri)} holds a control character")
        try:
            relative.encode("utf-8")
        except UnicodeEncodeError:
            raise self.error(path, f"{shown(relative)} is not valid Unicode") from None
        if relative.startswith(("/", "\\")) or Path(relative).is_absolute():
            raise self.error(path, f"absolute path {shown(relative)} is refused")
        return relative

    def image_bytes(self, index):
        """The encoded bytes (PNG or JPEG) of ``images[index]``, from its buffer view or URI,
        refused when their header declares more pixels than this file may decode."""
        path = f"images[{index}]"
        image = self.item("images", index, path)
        if "bufferView" in image:
            data = bytes(self.view_bytes(self.integer(image, "bufferView", path), _join(path, "bufferView")))
        else:
            uri = image.get("uri")
            if not isinstance(uri, str):
                raise self.error(path, "needs a bufferView or a uri")
            data = self._read_uri(uri, _join(path, "uri"), IMAGE_FILE_BYTES + 1)
            if len(data) > IMAGE_FILE_BYTES:
                raise self.error(_join(path, "uri"), f"the image file is larger than {_megabytes(IMAGE_FILE_BYTES)}")
        self._claim_pixels(data, path)
        return data

    def _claim_pixels(self, data, path):
        """Check an image's format and size from its header alone, since a few bytes of
        PNG can declare gigapixels."""
        if not data.startswith(IMAGE_MAGICS):
            raise self.error(path, "is neither PNG nor JPEG")
        from PIL import Image

        try:
            with Image.open(io.BytesIO(data)) as image:
                width, height = image.size
        except Exception as exc:  # Pillow's header parsers raise OSError, SyntaxError, ValueError, ...
            raise self.error(path, f"does not decode as an image: {exc}") from None
        if width * height > IMAGE_PIXELS:
            raise self.error(path, f"is {width} x {height} pixels, more than the {IMAGE_PIXELS} read")
        self.image_pixels += width * height
        if self.image_pixels > IMAGE_PIXELS_PER_FILE:
            raise self.error(path, f"the file's images hold more than {IMAGE_PIXELS_PER_FILE} pixels in all")

    # -- accessors --------------------------------------------------------------------

    def accessor(self, index, path):
        """The data of accessor ``index`` (referenced at ``path``) as ``(count, *shape)``.

        Integer types come back as they are stored; normalized integers are mapped to
        float32 by the spec's rules; floats are float32. The result is read-only and
        cached, since skins and clips often share accessors.
        """
        _, kind, count = self.accessor_info(index, path)
        self.claim(count * int(np.prod(TYPE_SHAPES[kind])) * CLAIM_PER_COMPONENT, path)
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
        if not isinstance(kind, str) or kind not in TYPE_SHAPES:
            raise self.error(_join(apath, "type"), f"unknown type {shown(kind)}")
        return dtype, kind, self.integer(accessor, "count", apath, minimum=1)

    def _component_type(self, obj, path):
        code = obj.get("componentType")
        if type(code) is not int or code not in COMPONENT_TYPES:
            raise self.error(_join(path, "componentType"), f"unknown component type {shown(code)}")
        return COMPONENT_TYPES[code]

    def _read_accessor(self, index):
        path = f"accessors[{index}]"
        accessor = self.json["accessors"][index]
        dtype, kind, count = self.accessor_info(index, path)
        shape = TYPE_SHAPES[kind]
        normalized = accessor.get("normalized", False)
        if not isinstance(normalized, bool):
            raise self.error(_join(path, "normalized"), f"must be true or false, got {shown(normalized)}")
        if normalized and dtype.kind == "f" or normalized and dtype == np.uint32:
            raise self.error(_join(path, "normalized"), f"is not allowed for {dtype}")
        if index in self._decoded_accessors:
            data = self._decoded_accessors.pop(index)
        elif "bufferView" in accessor:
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

    def view_bytes(self, index, path):
        """The bytes of buffer view ``index`` (referenced at ``path``)."""
        return self._view(index, path)[0]

    def _view(self, index, path):
        """``(bytes of buffer view, its byteStride or None)``, bounds-checked; a view that
        EXT_meshopt_compression encodes is decoded (once)."""
        view = self.item("bufferViews", index, path)
        vpath = f"bufferViews[{index}]"
        stride = view.get("byteStride")
        if stride is not None:
            stride = self.integer(view, "byteStride", vpath, minimum=1)
        if self._reads_compressed(view, vpath):
            if index not in self._decoded_views:
                self._decoded_views[index] = gltf_compression.meshopt_view(self, view, vpath)
            return self._decoded_views[index], stride
        return self.buffer_range(view, vpath), stride

    def _reads_compressed(self, view, path):
        """Whether a view's bytes come from its EXT_meshopt_compression data: always when
        the decoder is installed, else only when its own buffer holds no data."""
        if self.extension(view, MESHOPT, path) is None:
            return False
        if gltf_compression.decoder_installed(MESHOPT):
            return True
        buffer_index = self.integer(view, "buffer", path)
        self.item("buffers", buffer_index, _join(path, "buffer"))
        return self.buffers[buffer_index] is None

    def buffer_range(self, obj, path):
        """The bytes that ``obj`` (a buffer view, or the compressed range of one) names
        with its ``buffer``, ``byteOffset`` and ``byteLength``, bounds-checked."""
        buffer_index = self.integer(obj, "buffer", path)
        self.item("buffers", buffer_index, _join(path, "buffer"))
        buffer = self.buffers[buffer_index]
        if buffer is None:
            raise self.error(_join(path, "buffer"), f"buffer {buffer_index} is a fallback of "
                                                    f"{MESHOPT} and holds no data")
        offset = self.integer(obj, "byteOffset", path, default=0)
        length = self.integer(obj, "byteLength", path, minimum=1)
        if offset + length > len(buffer):
            raise self.error(_join(path, "byteLength"),
                             f"offset {offset} + length {length} runs past buffer {buffer_index} "
                             f"({len(buffer)} bytes)")
        return buffer[offset:offset + length]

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

    def decode_draco(self, primitive, path):
        """Make the accessors that a KHR_draco_mesh_compression primitive names read its
        decoded Draco mesh (once per primitive); a primitive without it is left alone."""
        if path in self._draco_primitives or self.extension(primitive, gltf_compression.DRACO, path) is None:
            return
        if not gltf_compression.decoder_installed(gltf_compression.DRACO) and self._has_fallback(primitive, path):
            return
        for index, values, vpath in gltf_compression.draco_attributes(self, primitive, path):
            if index not in self._accessor_cache:
                self._decoded_accessors[index] = self._as_accessor(values, index, vpath)
        self._draco_primitives.add(path)

    def _has_fallback(self, primitive, path):
        """Whether every accessor of a Draco primitive also has uncompressed data to read."""
        indices = list(primitive.get("attributes", {}).values()) + [primitive.get("indices")]
        return all("bufferView" in self.item("accessors", i, path) for i in indices)

    def _as_accessor(self, values, index, path):
        """Decoded values in the layout and component type accessor ``index`` declares;
        integers must fit the type exactly (no wrapping)."""
        dtype, kind, count = self.accessor_info(index, path)
        shape = TYPE_SHAPES[kind]
        if values.shape != (count, int(np.prod(shape))):
            raise self.error(path, f"the compressed mesh holds {values.shape[0]} x {values.shape[1]} values; "
                                   f"accessors[{index}] declares {count} {kind}")
        if dtype.kind != "f" and len(values):
            info = np.iinfo(dtype)
            if np.any(values != np.round(values)) or values.min() < info.min or values.max() > info.max:
                raise self.error(path, f"the compressed mesh holds values that are not {dtype} "
                                       f"(accessors[{index}].componentType)")
        return values.astype(dtype).reshape((count,) + shape)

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


def _as_float(number):
    """A JSON number as a float; an integer beyond float range is infinite, not an error."""
    try:
        return float(number)
    except OverflowError:
        return np.inf


def _megabytes(nbytes):
    return f"{nbytes / 2**20:.1f} MiB" if nbytes < 2**100 else f"{shown(nbytes)} bytes"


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
        if chunk_length % 4 and _chunk_starts_at(raw, end, length):
            raise GltfError(file, "", f"GLB chunk at byte {offset} is {chunk_length} bytes long and the next "
                                      f"chunk starts right after it, at byte {end}: GLB chunks must be padded "
                                      "to a multiple of 4 bytes")
        offset = end + (-chunk_length % 4)
    if not chunks or chunks[0][0] != GLB_JSON:
        raise GltfError(file, "", "GLB does not start with a JSON chunk")
    blob = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == GLB_BIN else None
    return _parse_json(file, chunks[0][1]), blob


def _chunk_starts_at(raw, offset, length):
    """Whether a BIN chunk header that fits the file lies at ``offset`` (unaligned)."""
    if offset + 8 > length:
        return False
    chunk_length, chunk_type = struct.unpack_from("<II", raw, offset)
    return chunk_type == GLB_BIN and offset + 8 + chunk_length <= length


def _parse_json(file, raw):
    try:
        gltf = json.loads(raw.decode("utf-8").rstrip(" \x00"))
    except ValueError as exc:  # bad UTF-8, bad JSON, an integer past Python's digit limit
        raise GltfError(file, "", f"not valid glTF JSON: {exc}") from None
    except RecursionError:
        raise GltfError(file, "", "not valid glTF JSON: nested too deeply") from None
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
