"""The safetensors container: a strict, zero-copy reader and a deterministic writer.

Layout: an 8-byte little-endian u64 header length ``N``, ``N`` bytes of JSON header
(an object; ``__metadata__`` maps str to str, every other key is a tensor with
``dtype``, ``shape`` and ``data_offsets`` relative to the data section), then the data
section, whose tensors tile it exactly. The reader checks every size field against the
file before it trusts it, so a hostile file can make it raise :class:`FormatError` and
nothing else: no allocation beyond the header, no read past the end, nothing evaluated.
"""

import hashlib
import json
import math
import mmap
import os
from dataclasses import dataclass

import numpy as np

from .errors import FormatError
from .files import describe, open_regular

DTYPES = {
    "BOOL": np.dtype("?"), "U8": np.dtype("u1"), "I8": np.dtype("i1"),
    "U16": np.dtype("<u2"), "I16": np.dtype("<i2"), "F16": np.dtype("<f2"),
    "U32": np.dtype("<u4"), "I32": np.dtype("<i4"), "F32": np.dtype("<f4"),
    "U64": np.dtype("<u8"), "I64": np.dtype("<i8"), "F64": np.dtype("<f8"),
}
DTYPE_NAMES = {dtype: name for name, dtype in DTYPES.items()}
HEADER_LIMIT = 100 * 2**20  # the official reader's cap
MAX_DIMS = 8
MAX_DIM = 2**53  # keeps shape products small integers however hostile the header
PREFIX = 8


@dataclass
class Container:
    """A parsed file: read-only ``tensors`` viewing the buffer, the ``__metadata__``
    strings, the raw ``header`` bytes and where the data section starts."""

    tensors: dict
    metadata: dict
    header: bytes
    data_start: int


def map_file(path):
    """The file's bytes, memory-mapped read-only (an empty file gives ``b""``); a FIFO or a
    device is refused instead of waited on."""
    try:
        fd = open_regular(path)
    except OSError as exc:
        raise FormatError(path, "", describe(exc)) from None
    try:
        return b"" if os.fstat(fd).st_size == 0 else mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
    except OSError as exc:
        raise FormatError(path, "", f"cannot read file: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def parse(buffer, file):
    """Check and view a whole container held in ``buffer`` (bytes or an mmap)."""
    size = len(buffer)
    if size < PREFIX:
        raise FormatError(file, "header", f"file is {size} bytes, shorter than the 8-byte header length: truncated")
    length = int.from_bytes(buffer[:PREFIX], "little")
    if length > HEADER_LIMIT:
        raise FormatError(file, "header", f"header length {length} exceeds the {HEADER_LIMIT}-byte limit")
    if PREFIX + length > size:
        raise FormatError(file, "header", f"header length {length} runs past the end of the "
                                          f"{size}-byte file: truncated")
    header = bytes(buffer[PREFIX:PREFIX + length])
    entries = _header_json(header, file)
    metadata = _metadata(entries.pop("__metadata__", {}), file)
    data_start, data_length = PREFIX + length, size - PREFIX - length
    specs = {name: _spec(name, entry, data_length, file) for name, entry in entries.items()}
    _check_tiling(specs, data_length, file)
    tensors = {name: _view(buffer, data_start, spec) for name, spec in specs.items()}
    return Container(tensors, metadata, header, data_start)


def container_bytes(tensors, metadata):
    """Container bytes: tensors ordered by element size (largest first), then name,
    so each starts aligned to its element size; header JSON with sorted keys and no
    spaces, padded with spaces to a multiple of 8. Same inputs, same bytes."""
    arrays = {name: _little_endian(name, a) for name, a in tensors.items()}
    order = sorted(arrays, key=lambda n: (-arrays[n].dtype.itemsize, n))
    header, offset = {"__metadata__": dict(metadata)}, 0
    for name in order:
        a = arrays[name]
        header[name] = {"dtype": DTYPE_NAMES[a.dtype], "shape": list(a.shape),
                        "data_offsets": [offset, offset + a.nbytes]}
        offset += a.nbytes
    text = json.dumps(header, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()
    text += b" " * (-len(text) % 8)
    return b"".join([len(text).to_bytes(PREFIX, "little"), text] + [arrays[n].tobytes() for n in order])


def _little_endian(name, array):
    a = np.ascontiguousarray(array)
    dtype = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
    if dtype not in DTYPE_NAMES:
        raise TypeError(f"{name}: dtype {a.dtype} has no safetensors code")
    return a.astype(dtype, copy=False)


def _header_json(header, file):
    try:
        entries = json.loads(header.decode("utf-8"), object_pairs_hook=_unique_keys,
                             parse_constant=_no_constants)
    except (ValueError, RecursionError) as exc:
        raise FormatError(file, "header", f"is not valid JSON ({_short(exc)})") from None
    if not isinstance(entries, dict):
        raise FormatError(file, "header", f"must be a JSON object, not {type(entries).__name__}")
    return entries


def _unique_keys(pairs):
    keys = [k for k, _ in pairs]
    if len(set(keys)) != len(keys):
        raise ValueError("duplicate key")
    return dict(pairs)


def _no_constants(name):
    raise ValueError(f"{name} is not allowed")


def _short(exc):
    return str(exc).split("\n")[0][:120]


def _metadata(metadata, file):
    if not isinstance(metadata, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in metadata.items()):
        raise FormatError(file, "__metadata__", "must map strings to strings")
    return metadata


@dataclass
class _Spec:
    name: str
    dtype: np.dtype
    shape: tuple
    begin: int
    end: int


def _spec(name, entry, data_length, file):
    """One tensor's header entry, every number checked against the data section."""
    if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
        raise FormatError(file, name, "must be an object with exactly dtype, shape and data_offsets")
    dtype = DTYPES.get(entry["dtype"]) if isinstance(entry["dtype"], str) else None
    if dtype is None:
        raise FormatError(file, name, f"unknown dtype {str(entry['dtype'])[:40]!r}")
    shape = entry["shape"]
    if not (isinstance(shape, list) and len(shape) <= MAX_DIMS and all(_natural(d, MAX_DIM) for d in shape)):
        raise FormatError(file, name, f"shape must be a list of at most {MAX_DIMS} non-negative integers below 2**53")
    offsets = entry["data_offsets"]
    if not (isinstance(offsets, list) and len(offsets) == 2 and all(_natural(o, 2**64) for o in offsets)):
        raise FormatError(file, name, "data_offsets must be two non-negative integers")
    begin, end = offsets
    if begin > end:
        raise FormatError(file, name, f"data_offsets [{begin}, {end}] end before they begin")
    if end > data_length:
        raise FormatError(file, name, f"data_offsets [{begin}, {end}] run past the end of the "
                                      f"{data_length}-byte data section: truncated")
    expected = math.prod(shape) * dtype.itemsize
    if end - begin != expected:
        raise FormatError(file, name, f"data_offsets [{begin}, {end}] hold {end - begin} bytes, but "
                                      f"{entry['dtype']} {shape} needs {expected}")
    return _Spec(name, dtype, tuple(shape), begin, end)


def _natural(value, limit):
    return type(value) is int and 0 <= value <= limit


def _check_tiling(specs, data_length, file):
    """Tensors must cover the data section exactly: no gaps, overlaps or trailing bytes."""
    position = 0
    for spec in sorted(specs.values(), key=lambda s: (s.begin, s.end)):
        if spec.begin != position:
            problem = "overlaps the tensor before it" if spec.begin < position else f"leaves a gap at byte {position}"
            raise FormatError(file, spec.name, f"data_offsets [{spec.begin}, {spec.end}] {problem}")
        position = spec.end
    if position != data_length:
        raise FormatError(file, "data", f"tensors end at byte {position} of a {data_length}-byte data section")


def _view(buffer, data_start, spec):
    count = spec.end - spec.begin
    array = np.frombuffer(buffer, dtype=spec.dtype, count=count // spec.dtype.itemsize,
                          offset=data_start + spec.begin)
    return array.reshape(spec.shape)


def file_sha256(path):
    """The SHA-256 of a regular file (a FIFO is refused, not waited on)."""
    digest = hashlib.sha256()
    with os.fdopen(open_regular(path), "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
