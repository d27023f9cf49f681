"""Lighting from files: presets, equirectangular .hdr / .exr and JSON.

The image codecs are imported only when such a file is read: imagecodecs for Radiance
.hdr (its RGBE codec) and OpenEXR (the ASWF bindings) for .exr, both binary wheels that
download nothing at run time. A glTF file's ``EXT_lights_image_based`` is read by
``artprt.exporter.light_sources``, which reads glTF with the exporter's validating
reader. Every error is a :class:`LightSourceError`, a ValueError whose one-line message
names the file and the field or JSON path (``FILE: path: problem``). Files are read as
glTF files are (``format.files``): regular files only, and an image's decoded size is
claimed from its header against :data:`MAX_PIXELS` before it is decoded.
"""

import io
import json
import os
import re
import sys
import tempfile
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np

from ..format.errors import ArtprtError
from ..format.files import describe, open_regular, read_regular
from .lighting import PRESETS, Lighting, LightingError, rgb_triplets

IMAGE_SUFFIXES = (".hdr", ".exr")
SUFFIXES = IMAGE_SUFFIXES + (".json",)


class LightSourceError(ArtprtError):
    """A lighting file that cannot be used; the message names the file and the field."""

    def __init__(self, file, path, message):
        self.file, self.path = str(file), path
        super().__init__(f"{file}: {path}: {message}" if path else f"{file}: {message}")


def load_lighting(spec, order=4, suffixes=SUFFIXES):
    """Lighting of ``order`` from a preset name, or from a file by its suffix:
    ``.hdr`` / ``.exr``, an equirectangular radiance image (orientation in
    ``runtime.lighting``); ``.json``, ``Lighting.to_dict()``'s form or a plain array of
    order² [r, g, b] triplets. A source of another order is truncated or padded with
    zero bands."""
    if isinstance(spec, str) and spec in PRESETS:
        return Lighting.preset(spec, order=order)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix not in suffixes:
        raise LightSourceError(path, "", f"is neither a preset ({', '.join(PRESETS)}) nor a file ending in "
                                         f"{', '.join(suffixes)}")
    if suffix in IMAGE_SUFFIXES:
        try:
            return Lighting.from_equirect(read_equirect(path), order)
        except LightingError as exc:  # a NaN pixel: the projection checks the image once
            raise LightSourceError(path, "pixels", exc.problem) from None
    return _load_json(path).with_order(order)


# -- images -----------------------------------------------------------------------------

# A light image is bounded before it is decoded, from its header: SH of order 8 or less
# resolves nothing finer than about 20 degrees, so a panorama of more than 2048 x 1024
# pixels gains nothing, and projecting one that size takes 4 s at order 8 on a loaded
# 2-core machine (Lighting.from_equirect: its time grows with the pixels).
MAX_PIXELS = 2**21
MAX_CHANNEL_SAMPLES = 4 * MAX_PIXELS  # channel samples an EXR decodes, over all its parts
HEADER_BYTES = 2**16  # a Radiance header (its comment lines included) fits in this
JSON_BYTES = 2**20  # a lighting JSON of order 16 takes about 20 kB
_RESOLUTION = re.compile(rb"[-+][XY] (\d{1,9}) [-+][XY] (\d{1,9})")


def read_equirect(path):
    """An (H, W, 3) float32 linear-radiance image from a .hdr or .exr file, top row first."""
    path = Path(path)
    with _opened(path) as stream:
        return _read_hdr(path, stream) if path.suffix.lower() == ".hdr" else _read_exr(path, stream)


@contextmanager
def _opened(path):
    """A binary stream of a regular file (``format.files``: a FIFO or a device is
    refused, not waited on or read forever)."""
    try:
        stream = os.fdopen(open_regular(path), "rb")
    except OSError as exc:
        raise LightSourceError(path, "", describe(exc)) from None
    with stream:
        yield stream


def _claim_pixels(path, width, height, field):
    if width < 1 or height < 1:
        raise LightSourceError(path, field, f"is {width} x {height} pixels: empty")
    if width * height > MAX_PIXELS:
        raise LightSourceError(path, field, f"is {width} x {height} pixels, more than the {MAX_PIXELS:,} a light "
                                            f"image may have (2048 x 1024: SH resolves nothing finer)")


def _read_hdr(path, stream):
    import imagecodecs

    data = _read(path, stream, HEADER_BYTES)
    header_end = data.find(b"\n\n")
    found = _RESOLUTION.match(data, header_end + 2) if header_end >= 0 else None
    if found is None:
        raise LightSourceError(path, "", "not a readable Radiance .hdr image (no resolution line after its header)")
    height, width = int(found.group(1)), int(found.group(2))  # either order: the count is what is claimed
    _claim_pixels(path, width, height, "resolution")
    # The longest a scanline can be: 4 bytes of run-length header, then each channel's
    # bytes with a count byte per 128 of them.
    limit = found.end() + 1 + height * (4 + 4 * (width + -(-width // 128)))
    data += _read(path, stream, limit - len(data))
    try:
        image = imagecodecs.rgbe_decode(data)
    except Exception as exc:  # imagecodecs raises RgbeError, or ValueError on a bad header
        raise LightSourceError(path, "", f"not a readable Radiance .hdr image ({str(exc)[:120]})") from None
    if image.ndim != 3 or image.shape[2] != 3:
        raise LightSourceError(path, "", f"expected an RGB image, got shape {image.shape}")
    return np.asarray(image, dtype=np.float32)


def _read_exr(path, stream):
    import OpenEXR

    def decode():
        _claim_exr(path, OpenEXR.File(stream, header_only=True))
        stream.seek(0)
        with OpenEXR.File(stream) as exr:
            return {name: np.asarray(channel.pixels) for name, channel in exr.channels().items()}

    try:
        channels, complaint = _with_output_caught(decode)
    except LightSourceError:
        raise
    except Exception as exc:  # OpenEXR raises RuntimeError or ValueError with its own text
        raise LightSourceError(path, "", f"not a readable OpenEXR image ({str(exc)[:120]})") from None
    if complaint:  # a corrupt chunk: the binding prints so and returns what it decoded
        raise LightSourceError(path, "", f"not a readable OpenEXR image ({complaint[:120]})")
    for merged in ("RGB", "RGBA"):
        if merged in channels:
            return channels[merged][..., :3].astype(np.float32)
    if all(c in channels for c in "RGB"):
        return np.stack([channels[c] for c in "RGB"], axis=-1).astype(np.float32)
    if "Y" in channels:  # luminance only: grey
        return np.repeat(channels["Y"][..., None], 3, axis=-1).astype(np.float32)
    raise LightSourceError(path, "channels", f"needs R, G and B (or Y); has {', '.join(sorted(channels)) or 'none'}")


def _with_output_caught(call):
    """``call()`` and the first line it printed, on Python's streams or file descriptors
    1 and 2: OpenEXR's Python binding reports a chunk it cannot decode only by printing,
    and returns the pixels it could decode as if the image were whole."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    printed = io.StringIO()
    with tempfile.TemporaryFile() as caught:
        os.dup2(caught.fileno(), 1)
        os.dup2(caught.fileno(), 2)
        try:
            with redirect_stdout(printed), redirect_stderr(printed):
                result = call()
        finally:
            _flush_c_streams()  # std::cout writes through C's stdout buffer
            for fd, copy in zip((1, 2), saved):
                os.dup2(copy, fd)
                os.close(copy)
        caught.seek(0)
        text = printed.getvalue() + caught.read(4096).decode("utf-8", "replace")
    return result, text.strip().split("\n")[0].strip()


def _flush_c_streams():
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library to ask (Windows): nothing buffered there
        pass


def _claim_exr(path, headers):
    """Refuse an EXR whose parts would decode to more than a light image may have, from
    their headers (a few hundred compressed bytes can describe gigabytes)."""
    samples = 0
    for index, part in enumerate(headers.parts):
        low, high = (np.asarray(corner, dtype=np.int64) for corner in part.header["dataWindow"])
        width, height = (int(n) for n in high - low + 1)
        _claim_pixels(path, width, height, f"parts[{index}].dataWindow")
        samples += width * height * max(len(part.header.get("channels") or ()), 1)
        if samples > MAX_CHANNEL_SAMPLES:
            raise LightSourceError(path, f"parts[{index}]", f"its parts hold more than {MAX_CHANNEL_SAMPLES:,} channel "
                                                            "samples in all: more than a light image may have")


def _read(path, stream, limit):
    try:
        return stream.read(max(limit, 0))
    except OSError as exc:
        raise LightSourceError(path, "", describe(exc)) from None


# -- JSON -------------------------------------------------------------------------------


def _load_json(path):
    try:
        data = read_regular(path, JSON_BYTES, whole=True)
    except OSError as exc:
        raise LightSourceError(path, "", describe(exc)) from None
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=lambda name: float("nan"), parse_int=json_integer)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise LightSourceError(path, "", f"not valid JSON ({str(exc)[:80]})") from None
    try:
        if isinstance(doc, list):
            coefficients = rgb_triplets(doc, "")
            order = round(len(coefficients) ** 0.5)
            if order * order != len(coefficients):
                raise LightingError("", f"a plain array needs n² [r, g, b] triplets, got {len(coefficients)}")
            return Lighting(coefficients)
        return Lighting.from_dict(doc)
    except LightingError as exc:
        raise LightSourceError(path, exc.field, exc.problem) from None


def json_integer(text):
    """A JSON integer as numpy can take it (see :func:`as_number`)."""
    return as_number(int(text))


def as_number(value):
    """A JSON value with an integer beyond int64 made a float, infinite beyond float
    range (10**400): numpy takes every number then, and the field's check names it."""
    if type(value) is not int or -2**63 <= value < 2**63:
        return value
    try:
        return float(value)
    except OverflowError:
        return float("inf") if value > 0 else float("-inf")


__all__ = ["LightSourceError", "as_number", "json_integer", "load_lighting", "read_equirect"]
