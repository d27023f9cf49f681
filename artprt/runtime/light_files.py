"""Lighting from files: presets, equirectangular .hdr / .exr and JSON.

The image codecs are imported only when such a file is read: imagecodecs for Radiance
.hdr (its RGBE codec) and OpenEXR (the ASWF bindings) for .exr, both binary wheels that
download nothing at run time. A glTF file's ``EXT_lights_image_based`` is read by
``artprt.exporter.light_sources``, which reads glTF with the exporter's validating
reader. Every error is a :class:`LightSourceError`, a ValueError whose one-line message
names the file and the field or JSON path (``FILE: path: problem``).
"""

import json
from pathlib import Path

import numpy as np

from ..format.errors import ArtprtError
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


def read_equirect(path):
    """An (H, W, 3) float32 linear-radiance image from a .hdr or .exr file, top row first."""
    path = Path(path)
    return _read_hdr(path) if path.suffix.lower() == ".hdr" else _read_exr(path)


def _read_hdr(path):
    import imagecodecs

    data = _read_bytes(path)
    try:
        image = imagecodecs.rgbe_decode(data)
    except Exception as exc:  # imagecodecs raises RgbeError, or ValueError on a bad header
        raise LightSourceError(path, "", f"not a readable Radiance .hdr image ({exc})") from None
    if image.ndim != 3 or image.shape[2] != 3:
        raise LightSourceError(path, "", f"expected an RGB image, got shape {image.shape}")
    return np.asarray(image, dtype=np.float32)


def _read_exr(path):
    import OpenEXR

    _check_readable(path)
    try:
        with OpenEXR.File(str(path)) as exr:
            channels = {name: np.asarray(channel.pixels) for name, channel in exr.channels().items()}
    except Exception as exc:  # OpenEXR raises RuntimeError or ValueError with its own text
        raise LightSourceError(path, "", f"not a readable OpenEXR image ({str(exc)[:120]})") from None
    for merged in ("RGB", "RGBA"):
        if merged in channels:
            return channels[merged][..., :3].astype(np.float32)
    if all(c in channels for c in "RGB"):
        return np.stack([channels[c] for c in "RGB"], axis=-1).astype(np.float32)
    if "Y" in channels:  # luminance only: grey
        return np.repeat(channels["Y"][..., None], 3, axis=-1).astype(np.float32)
    raise LightSourceError(path, "channels", f"needs R, G and B (or Y); has {', '.join(sorted(channels)) or 'none'}")


def _read_bytes(path):
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise _unreadable(path, exc) from None


def _check_readable(path):
    """The "cannot read file" error of :func:`_read_bytes`, without reading the file
    (OpenEXR opens it by name itself)."""
    try:
        with open(path, "rb"):
            pass
    except OSError as exc:
        raise _unreadable(path, exc) from None


def _unreadable(path, exc):
    return LightSourceError(path, "", f"cannot read file: {exc.strerror or exc}")


# -- JSON -------------------------------------------------------------------------------


def _load_json(path):
    try:
        doc = json.loads(_read_bytes(path).decode("utf-8"), parse_constant=lambda name: float("nan"))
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


__all__ = ["LightSourceError", "load_lighting", "read_equirect"]
