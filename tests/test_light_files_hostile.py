"""Light files read as glTF files are: regular files only, decoded sizes claimed from the
header before anything is decoded, every number finite; and whatever the bytes, one
LightSourceError naming the file, in bounded memory and time."""

import json
import os
import time
import tracemalloc
from datetime import timedelta

import imagecodecs
import numpy as np
import OpenEXR
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artprt.exporter.light_sources import GltfError, load_light_source
from artprt.runtime.light_files import JSON_BYTES, MAX_PIXELS, LightSourceError
from artprt.runtime.lighting import Lighting

PEAK_BYTES = 2**28  # far under the 2 GB bound: what the largest image allowed takes, and more
FUZZ = settings(max_examples=150, deadline=timedelta(seconds=10),
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def sky(height=16, width=32):
    image = np.full((height, width, 3), [0.3, 0.4, 0.6], np.float32)
    image[2:4, 20:23] = 9.0
    return image


def exr_bytes(channels, tmp_path, compression=OpenEXR.ZIP_COMPRESSION, parts=None):
    path = tmp_path / "made.exr"
    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    exr = OpenEXR.File(parts) if parts else OpenEXR.File(header, channels)
    with exr:
        exr.write(str(path))
    data = path.read_bytes()
    path.unlink()
    return data


def loads_within_bounds(path, data):
    """Load ``data`` as a light file: a finite Lighting or a LightSourceError naming the
    file, under the memory and time bounds."""
    path.write_bytes(data)
    start = time.perf_counter()
    tracemalloc.start()
    try:
        light = load_light_source(path, order=3)
        assert np.isfinite(light.coefficients).all()
    except LightSourceError as exc:
        assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert peak < PEAK_BYTES, f"peak {peak} bytes for a {len(data)}-byte light file"
    assert time.perf_counter() - start < 10


@pytest.mark.parametrize("name", ["light.hdr", "light.exr", "light.json", "light.gltf"])
def test_special_files_are_refused_unread(tmp_path, name):
    """A FIFO would block forever, /dev/urandom never ends, a folder is no file."""
    for make in (os.mkfifo, lambda p: p.symlink_to("/dev/urandom"), os.mkdir):
        path = tmp_path / name
        make(path)
        with pytest.raises((LightSourceError, GltfError), match=rf"{name}: (is not a regular file|cannot read file)"):
            load_light_source(path)
        os.rmdir(path) if path.is_dir() and not path.is_symlink() else path.unlink()


def test_a_small_exr_of_many_pixels_is_refused_from_its_header(tmp_path):
    flat = np.zeros((2048, 2048), np.float32)  # 4 M pixels of one value: ZIP makes them a few kB
    data = exr_bytes({"R": flat, "G": flat, "B": flat}, tmp_path)
    assert len(data) < 2**20
    path = tmp_path / "flat.exr"
    with pytest.raises(LightSourceError, match=r"flat\.exr: parts\[0\]\.dataWindow: is 2048 x 2048 pixels, "
                                               r"more than the 2,097,152"):
        loads_within_bounds(path, data) or load_light_source(path)


def test_the_parts_of_an_exr_are_claimed_together(tmp_path):
    plane = np.zeros((1024, 1024), np.float32)  # each part is allowed alone, not all of them
    parts = [OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                          {c: plane for c in "RGBA"}, f"p{i}") for i in range(3)]
    path = tmp_path / "parts.exr"
    path.write_bytes(exr_bytes(None, tmp_path, parts=parts))
    with pytest.raises(LightSourceError, match=r"parts\.exr: parts\[2\]: its parts hold more than"):
        load_light_source(path)


def test_an_hdr_header_is_claimed_before_its_pixels_are_read(tmp_path):
    path = tmp_path / "claims.hdr"
    path.write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 60000 +X 70000\n" + bytes(64))
    with pytest.raises(LightSourceError, match=r"claims\.hdr: resolution: is 70000 x 60000 pixels, more than"):
        load_light_source(path)
    path.write_bytes(b"#?RADIANCE\n" + b"# a comment\n" * 10000 + b"\n-Y 4 +X 8\n")
    with pytest.raises(LightSourceError, match=r"claims\.hdr: not a readable Radiance \.hdr image \(no resolution"):
        load_light_source(path)
    image = sky()
    path.write_bytes(imagecodecs.rgbe_encode(image))
    np.testing.assert_allclose(load_light_source(path, order=2).coefficients,
                               Lighting.from_equirect(image, 2).coefficients, rtol=0.02)


def test_an_exr_chunk_that_does_not_decode_is_an_error_not_a_partial_image(tmp_path, capfd):
    image = sky(64, 32)  # flat regions: every chunk is stored compressed (EXR has no checksum for raw ones)
    data = bytearray(exr_bytes({"RGB": image}, tmp_path))
    data[-40:-20] = b"\xff" * 20  # inside the last chunk's compressed pixels
    path = tmp_path / "damaged.exr"
    path.write_bytes(bytes(data))
    with pytest.raises(LightSourceError, match=r"damaged\.exr: not a readable OpenEXR image \(.+\)"):
        load_light_source(path)
    assert capfd.readouterr() == ("", "")  # what the decoder printed is in the error, not on the terminal


def test_the_largest_light_image_allowed_loads(tmp_path):
    height, width = 1024, MAX_PIXELS // 1024
    image = np.broadcast_to(np.linspace(0.1, 1.0, height, dtype=np.float32)[:, None, None], (height, width, 3))
    path = tmp_path / "largest.exr"
    path.write_bytes(exr_bytes({"RGB": np.ascontiguousarray(image)}, tmp_path))
    light = load_light_source(path, order=2)
    assert light.coefficients[0, 0] > 0


@pytest.mark.parametrize("text, message", [
    ('{"order": 1, "coefficients": [[1, 2, %d]]}' % 10**400, r"coefficients\[0\]: must be finite"),
    ('[[1, 2, 3], [4, -1e999, 6], [0, 0, 0], [0, 0, 0]]', r"\[1\]: must be finite"),
    ('[[1, 2, NaN]]', r"\[0\]: must be finite"),
    ('[[1, 2, %s]]' % ("9" * 5000), r"not valid JSON"),  # beyond Python's digit limit
    ('{"order": %d, "coefficients": []}' % 10**400, r"order: must be an integer from 1"),
], ids=["integer", "float", "nan", "digits", "order"])
def test_json_numbers_beyond_float_range_are_errors_naming_the_field(tmp_path, text, message):
    path = tmp_path / "sh.json"
    path.write_text(text)
    with pytest.raises(LightSourceError, match=rf"sh\.json: {message}"):
        load_light_source(path)


def test_a_json_light_is_read_only_up_to_its_limit(tmp_path):
    path = tmp_path / "long.json"
    path.write_text(json.dumps(Lighting.preset("sky").to_dict()) + " " * JSON_BYTES)
    with pytest.raises(LightSourceError, match=rf"long\.json: holds {JSON_BYTES + 1:,}|long\.json: holds [0-9,]+ bytes, "
                                               rf"more than the {JSON_BYTES:,}"):
        load_light_source(path)


@pytest.mark.parametrize("field, value, message", [
    ("intensity", 10**400, r"lights\[0\]\.intensity: must be a non-negative number"),
    ("irradianceCoefficients", [[10**400, 0, 0]] + [[0, 0, 0]] * 8,
     r"lights\[0\]\.irradianceCoefficients\[0\]: must be finite"),
], ids=["intensity", "irradiance"])
def test_gltf_light_numbers_beyond_float_range_name_the_json_path(tmp_path, field, value, message):
    light = {"irradianceCoefficients": [[0.5, 0.5, 0.5]] + [[0, 0, 0]] * 8, field: value}
    path = tmp_path / "ibl.gltf"
    path.write_text(json.dumps({"asset": {"version": "2.0"},
                                "extensions": {"EXT_lights_image_based": {"lights": [light]}}}))
    with pytest.raises(GltfError, match=rf"ibl\.gltf: extensions\.EXT_lights_image_based\.{message}"):
        load_light_source(path)


# -- the fuzz: mutated light files of every kind ---------------------------------------------


def mutated(data, cuts, flips, splice_at, chunk):
    out = bytearray(data[:max(1, len(data) - cuts)])
    for bit in flips:
        out[(bit // 8) % len(out)] ^= 1 << (bit % 8)
    at = splice_at % (len(out) + 1)
    return bytes(out[:at]) + chunk + bytes(out[at:])


MUTATIONS = dict(cuts=st.one_of(st.just(0), st.integers(0, 4000)),
                 flips=st.lists(st.integers(0, 8 * 4000), max_size=6),
                 splice_at=st.integers(0, 4000), chunk=st.binary(max_size=24))


@pytest.fixture(scope="module")
def light_bases(tmp_path_factory):
    folder = tmp_path_factory.mktemp("light_bases")
    return {"hdr": imagecodecs.rgbe_encode(sky()),
            "exr": exr_bytes({"RGB": sky()}, folder),
            "json": Lighting.preset("studio").to_json().encode()}


@FUZZ
@given(kind=st.sampled_from(["hdr", "exr", "json"]), **MUTATIONS)
def test_mutated_light_files_fail_in_one_line_within_bounds(tmp_path, light_bases, kind, cuts, flips, splice_at,
                                                            chunk):
    loads_within_bounds(tmp_path / f"case.{kind}", mutated(light_bases[kind], cuts, flips, splice_at, chunk))


@FUZZ
@given(height=st.integers(0, 2**31 - 1), width=st.integers(0, 2**31 - 1), axes=st.sampled_from(["-Y +X", "+X -Y"]))
def test_any_hdr_resolution_line_is_claimed_first(tmp_path, height, width, axes):
    first, second = axes.split()
    line = f"{first} {height} {second} {width}\n".encode()
    loads_within_bounds(tmp_path / "case.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" + line + bytes(256))


@FUZZ
@given(numbers=st.lists(st.one_of(st.integers(-2**70, 2**70), st.sampled_from([10**400, -10**309]),
                                  st.floats(allow_nan=True, allow_infinity=True)), min_size=1, max_size=27))
def test_any_json_numbers_give_finite_light_or_one_error(tmp_path, numbers):
    triplets = [numbers[i:i + 3] for i in range(0, len(numbers), 3)]
    text = json.dumps(triplets).replace("Infinity", "1e999")
    loads_within_bounds(tmp_path / "case.json", text.encode())
