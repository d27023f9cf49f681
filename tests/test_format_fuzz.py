"""Fuzzing the reader: whatever the bytes, it raises FormatError or loads, quickly, and
allocates no more than the file's size warrants. The longer seeded run is
benchmarks/format_fuzz.py."""

import tracemalloc
from datetime import timedelta

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from prt_assets import block_tensors, joint_block_tensors, tiny_metadata, tiny_tensors
from prt_mutations import HUGE, header_span, inflate_number, probe, set_header_length, splice, truncate, flip

from artprt.format import asset_bytes

BASE = asset_bytes(tiny_tensors(), {**tiny_metadata(), "schema_version": "1.0"})
HEADER_END = header_span(BASE)[1]
BLOCK_MODELS = {  # the vertex-block models, in the character frame and in joint frames
    "blocks": asset_bytes(block_tensors(), {**tiny_metadata(), "schema_version": "1.1"}),
    "joint_blocks": asset_bytes(joint_block_tensors(), {**tiny_metadata(), "schema_version": "1.2"}),
}
FUZZ = settings(max_examples=200, deadline=timedelta(seconds=2),
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SLACK = 2**20  # bytes of allocation any read may make, whatever the file


@pytest.fixture(scope="module")
def target(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz") / "case.prt"


def survives(target, data, base=BASE):
    """Probe one case under tracemalloc: only FormatError, bounded allocation, and any
    change to the bytes caught by validate (the checksum covers the whole file)."""
    tracemalloc.start()
    try:
        outcome = probe(target, data)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * len(data) + SLACK, f"peak {peak} bytes for a {len(data)}-byte file"
    assert outcome != "clean" or data == base, "a corrupted file passed validate"


def test_the_base_file_loads(target):
    assert probe(target, BASE) == "clean" and all(probe(target, m) == "clean" for m in BLOCK_MODELS.values())


@FUZZ
@given(at=st.integers(0, len(BASE) - 1))
def test_truncations(target, at):
    survives(target, truncate(BASE, at))
    assert probe(target, truncate(BASE, at)) == "refused"


@FUZZ
@given(bits=st.lists(st.integers(0, 8 * len(BASE) - 1), min_size=1, max_size=6))
def test_bit_flips_anywhere(target, bits):
    survives(target, flip(BASE, bits))


@FUZZ
@given(bits=st.lists(st.integers(0, 8 * HEADER_END - 1), min_size=1, max_size=3))
def test_bit_flips_in_the_header(target, bits):
    survives(target, flip(BASE, bits))


@FUZZ
@given(which=st.integers(0, 10**6), value=st.one_of(st.sampled_from(HUGE), st.integers(0, 2**70)),
       fix_length=st.booleans())
def test_inflated_numbers(target, which, value, fix_length):
    survives(target, inflate_number(BASE, which, value, fix_length))


@FUZZ
@given(value=st.one_of(st.sampled_from(HUGE[:5]), st.integers(0, 2**64 - 1)))
def test_inflated_header_length(target, value):
    survives(target, set_header_length(BASE, value))


@FUZZ
@given(at=st.integers(0, len(BASE)), chunk=st.binary(min_size=1, max_size=64))
def test_spliced_bytes(target, at, chunk):
    survives(target, splice(BASE, at, chunk))


@FUZZ
@given(data=st.one_of(st.binary(max_size=512),
                      st.binary(max_size=256).map(lambda b: len(b).to_bytes(8, "little") + b)))
def test_random_bytes(target, data):
    survives(target, data)
    assert probe(target, data) == "refused"


@pytest.mark.parametrize("model", BLOCK_MODELS)
@FUZZ
@given(header_bits=st.lists(st.integers(0, 10**9), min_size=1, max_size=3))
def test_bit_flips_in_a_block_model_header(target, model, header_bits):
    data = BLOCK_MODELS[model]
    survives(target, flip(data, [b % (8 * header_span(data)[1]) for b in header_bits]), data)


@pytest.mark.parametrize("model", BLOCK_MODELS)
@FUZZ
@given(which=st.integers(0, 10**6), value=st.one_of(st.sampled_from(HUGE), st.integers(0, 2**70)),
       fix_length=st.booleans())
def test_inflated_numbers_of_a_block_model(target, model, which, value, fix_length):
    data = BLOCK_MODELS[model]
    survives(target, inflate_number(data, which, value, fix_length), data)
