"""Quantization: the documented error bounds hold, and are not loose by much."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from artprt.format.quantize import decode, encode, to_int8, weights_to_unorm16

FINITE = st.floats(-1e6, 1e6, allow_nan=False, width=32)


def test_float32_is_exact():
    values = np.random.default_rng(0).normal(size=(50, 7)).astype(np.float32)
    [stored] = encode("model/x", values, "F32").values()
    assert np.array_equal(decode(stored), values)


def test_float16_relative_bound_in_the_normal_range():
    rng = np.random.default_rng(1)
    values = rng.choice([-1, 1], 10000) * 2.0 ** rng.uniform(-14, 15.9, 10000)
    [stored] = encode("model/x", values, "F16").values()
    error = np.abs(decode(stored).astype(np.float64) - values) / np.abs(values)
    assert error.max() <= 2**-11
    assert error.max() > 2**-12  # the bound is tight, not vacuous


def test_float16_absolute_bound_below_the_normal_range():
    values = np.random.default_rng(2).uniform(-2**-14, 2**-14, 10000)
    [stored] = encode("model/x", values, "F16").values()
    assert np.abs(decode(stored).astype(np.float64) - values).max() <= 2**-25


def test_float16_refuses_values_beyond_its_range():
    with pytest.raises(ValueError, match="model/x: values beyond"):
        encode("model/x", np.array([1e5]), "F16")


@settings(max_examples=150, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 20), st.integers(1, 6)), elements=FINITE))
def test_int8_error_is_at_most_half_a_step(values):
    q, scale, offset = to_int8(values)
    decoded = decode(q, scale, offset).astype(np.float64)
    error = np.abs(decoded - values)
    rounding = 2**-23 * np.abs(values).max(axis=0) + 2 * 2.0**-149  # float32 decode, subnormals too
    bound = scale.astype(np.float64) / 2 * (1 + 1e-6) + rounding
    assert np.all(error <= bound)
    assert q.dtype == np.int8 and q.min() >= -127 and scale.shape == offset.shape == (values.shape[1],)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 4), st.integers(1, 9), st.integers(1, 5)), elements=FINITE))
def test_per_block_int8_error_is_at_most_half_a_step_of_its_block(values):
    q, scale, offset = to_int8(values, per_block=True)
    assert scale.shape == offset.shape == (values.shape[0], values.shape[2])
    decoded = decode(q, scale, offset).astype(np.float64)
    rounding = 2**-23 * np.abs(values).max(axis=1, keepdims=True) + 2 * 2.0**-149
    assert np.all(np.abs(decoded - values) <= scale[:, None].astype(np.float64) / 2 * (1 + 1e-6) + rounding)


def test_int8_uses_the_full_range_per_column():
    values = np.stack([np.linspace(-3, 5, 100), np.linspace(10, 10.5, 100), np.full(100, 2.5)], axis=1)
    q, scale, offset = to_int8(values)
    assert q[:, 0].min() == -127 and q[:, 0].max() == 127
    assert q[:, 1].min() == -127 and q[:, 1].max() == 127
    assert scale[2] == 0 and np.all(decode(q, scale, offset)[:, 2] == 2.5)
    assert scale[1] == pytest.approx(0.5 / 254, rel=1e-5)


def test_int8_stores_scale_and_offset_beside_the_tensor():
    stored = encode("model/vertex_basis", np.ones((4, 3)), "I8")
    assert sorted(stored) == ["model/vertex_basis", "model/vertex_basis.offset", "model/vertex_basis.scale"]
    assert stored["model/vertex_basis.scale"].dtype == np.float32


def test_encodings_refuse_nan_and_unknown_names():
    with pytest.raises(ValueError, match="NaN"):
        encode("model/x", np.array([np.nan]), "F32")
    with pytest.raises(ValueError, match="unknown encoding 'I4'"):
        encode("model/x", np.ones(3), "I4")


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 30), st.integers(1, 8)), elements=st.floats(0, 1)))
def test_unorm16_weights_sum_exactly_and_stay_within_one_step(raw):
    raw[:, 0] += 1e-3
    weights = raw / raw.sum(axis=1, keepdims=True)
    q = weights_to_unorm16(weights)
    assert np.all(q.sum(axis=1, dtype=np.int64) == 65535)
    assert np.abs(q / 65535.0 - weights).max() < 1 / 65535
