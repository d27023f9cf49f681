"""Quantization of float tensors: float32, float16, or int8 with per-column scale and offset.

"Column" is the last axis: an int8 tensor ``q`` of shape ``(..., n)`` decodes as
``x = offset[j] + scale[j] * q[..., j]`` with ``scale`` and ``offset`` float32 of shape
``(n,)``; with per-block scales, ``q`` ``(B, ..., n)`` has ``scale`` and ``offset`` of
shape ``(B, n)``: ``x[b, ..., j] = offset[b, j] + scale[b, j] * q[b, ..., j]``. Error bounds (tested):

- float32: exact.
- float16: |x - x'| <= 2**-11 |x| for 2**-14 <= |x| <= 65504, <= 2**-25 below; values
  beyond float16's range are refused rather than turned into infinity.
- int8: offset = (max + min) / 2 and scale = (max - min) / 254 per column (a nonzero
  scale at least float32's smallest normal), q in [-127, 127], so |x - x'| <= scale / 2,
  plus float32 rounding of the decoded value.
"""

import numpy as np

ENCODINGS = ("F32", "F16", "I8")
INT8_LEVELS = 254  # q in [-127, 127]: symmetric, -128 unused


def encode(name, values, encoding, per_block=False):
    """The stored tensors of ``values`` under ``encoding``: ``{name: q}``, plus
    ``name.scale`` and ``name.offset`` for int8 (per block and column with ``per_block``)."""
    values = np.asarray(values)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name}: holds NaN or infinite values")
    if encoding == "F32":
        return {name: values.astype(np.float32, copy=False)}
    if encoding == "F16":
        return {name: to_float16(name, values)}
    if encoding == "I8":
        q, scale, offset = to_int8(values, per_block)
        return {name: q, f"{name}.scale": scale, f"{name}.offset": offset}
    raise ValueError(f"{name}: unknown encoding {encoding!r} (use {', '.join(ENCODINGS)})")


def to_float16(name, values):
    """Round to float16, refusing values beyond its range."""
    if np.any(np.abs(values) > np.finfo(np.float16).max):
        raise ValueError(f"{name}: values beyond +-65504 do not fit float16")
    return values.astype(np.float16)


def to_int8(values, per_block=False):
    """``(q int8, scale float32, offset float32)`` with one scale and offset per column
    (per block and column of a ``(B, ..., n)`` tensor with ``per_block``)."""
    values = np.asarray(values, dtype=np.float64)
    axes = tuple(range(1 if per_block else 0, values.ndim - 1))
    kept = tuple(1 if axis in axes else n for axis, n in enumerate(values.shape))
    lo = values.min(axis=axes, keepdims=True) if values.size else np.zeros(kept)
    hi = values.max(axis=axes, keepdims=True) if values.size else np.zeros(kept)
    offset = ((hi + lo) / 2).astype(np.float32)
    # A hair wider than (max - min) / 254, so float32 rounding of scale and offset
    # never pushes an extreme past q = +-127.
    # A nonzero scale is kept at least float32's smallest normal number: a subnormal
    # scale would lose the relative precision the decode relies on.
    scale = (hi - lo) / INT8_LEVELS * (1 + 2**-20)
    scale = np.where(scale > 0, np.maximum(scale, np.finfo(np.float32).tiny), 0.0).astype(np.float32)
    q = np.rint((values - offset.astype(np.float64)) / np.where(scale > 0, scale, 1.0))
    companion = (values.shape[0], values.shape[-1]) if per_block else values.shape[-1:]
    return np.clip(q, -127, 127).astype(np.int8), scale.reshape(companion), offset.reshape(companion)


def decode(stored, scale=None, offset=None):
    """Float32 values of a stored tensor (zero-copy for float32)."""
    if stored.dtype == np.int8:
        if scale.ndim == 2 and stored.ndim > 2:  # per block and column
            middle = (1,) * (stored.ndim - 2)
            scale, offset = scale.reshape(len(scale), *middle, -1), offset.reshape(len(offset), *middle, -1)
        return offset + scale * stored.astype(np.float32)
    if stored.dtype == np.float32:
        return stored
    return stored.astype(np.float32)


def decoded(tensors, name):
    """Float32 values of tensor ``name`` of ``tensors`` (name → array): an int8 one with
    its ``.scale`` and ``.offset`` companions."""
    return decode(tensors[name], tensors.get(f"{name}.scale"), tensors.get(f"{name}.offset"))


def weights_to_unorm16(weights):
    """Skin weights as uint16 ``k / 65535`` with each row summing to exactly 65535
    (largest remainders round up), so |w - k / 65535| < 1 / 65535."""
    weights = np.asarray(weights, dtype=np.float64)
    scaled = weights * 65535.0
    floor = np.floor(scaled)
    deficit = np.clip(np.rint(65535.0 - floor.sum(axis=1)), 0, weights.shape[1]).astype(np.int64)
    rank = np.argsort(np.argsort(floor - scaled, axis=1, kind="stable"), axis=1, kind="stable")
    floor += rank < deficit[:, None]
    return floor.astype(np.uint16)


def skin_weights(stored):
    """Float32 skin weights from their stored form (uint16 unorm or float32)."""
    if stored.dtype == np.uint16:
        return stored.astype(np.float32) / np.float32(65535)
    return np.asarray(stored, dtype=np.float32)
