"""Lighting from files: presets, equirectangular .hdr / .exr, JSON, and glTF
``EXT_lights_image_based``.

The readers live here, not in the runtime, because they need image libraries:
imagecodecs for Radiance .hdr (its RGBE codec) and OpenEXR (the ASWF bindings) for .exr,
both binary wheels that download nothing at run time. Every error is a ValueError whose
one-line message names the file and the field or JSON path (``FILE: path: problem``).
"""

import json
import re
from pathlib import Path

import numpy as np

from ..runtime.lighting import PRESETS, Lighting, LightingError, rgb_triplets
from ..runtime.transforms import quat_normalize, quat_to_matrix
from .gltf_document import Document, GltfError

EXTENSION = "EXT_lights_image_based"
IMAGE_SUFFIXES = (".hdr", ".exr")
GLTF_SUFFIXES = (".gltf", ".glb")
SUFFIXES = IMAGE_SUFFIXES + (".json",) + GLTF_SUFFIXES
_LIGHT_SUFFIX = re.compile(r"(.+\.gl(?:tf|b))#(\d+)", re.IGNORECASE)


class LightSourceError(ValueError):
    """A lighting file that cannot be used; the message names the file and the field."""

    def __init__(self, file, path, message):
        self.file, self.path = str(file), path
        super().__init__(f"{file}: {path}: {message}" if path else f"{file}: {message}")


def load_lighting(spec, order=4, light=None):
    """Lighting of ``order`` from a preset name, or from a file by its suffix.

    ``.hdr`` / ``.exr``: an equirectangular radiance image (orientation in
    ``runtime.lighting``). ``.json``: ``Lighting.to_dict()``'s form, or a plain array of
    order² [r, g, b] triplets. ``.gltf`` / ``.glb``: light ``light`` of its
    ``EXT_lights_image_based`` (or ``FILE#N``; by default the one the default scene
    names, else 0). A source of another order is truncated or padded with zero bands.
    """
    if isinstance(spec, str) and spec in PRESETS:
        return Lighting.preset(spec, order=order)
    text = str(spec)
    match = _LIGHT_SUFFIX.fullmatch(text)
    if match and not Path(text).exists():
        if light is not None:
            raise LightSourceError(text, "", "give the light either as FILE#N or as light=, not both")
        text, light = match.group(1), int(match.group(2))
    path = Path(text)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise LightSourceError(path, "", f"is neither a preset ({', '.join(PRESETS)}) nor a file ending in "
                                         f"{', '.join(SUFFIXES)}")
    if light is not None and suffix not in GLTF_SUFFIXES:
        raise LightSourceError(path, "", "only a glTF file holds numbered lights")
    if suffix in IMAGE_SUFFIXES:
        try:
            return Lighting.from_equirect(read_equirect(path), order)
        except LightingError as exc:  # a NaN pixel: the projection checks the image once
            raise LightSourceError(path, "pixels", exc.problem) from None
    if suffix == ".json":
        return _load_json(path).with_order(order)
    return _load_gltf_light(path, light).with_order(order)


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


# -- glTF EXT_lights_image_based -------------------------------------------------------------


def _load_gltf_light(path, index):
    """Light ``index`` as world radiance: irradiance × intensity → radiance (÷ A_l), then
    the environment turned by the light's ``rotation``: L_world(ω) = L_env(Rᵀω), reading
    the spec's "rotation of the IBL environment" as glTF reads a node's rotation."""
    doc = Document.load(path)
    lights, root = _lights(doc)
    index = _default_light(doc) if index is None else index
    if not 0 <= index < len(lights):
        raise doc.error(root, f"has {len(lights)} lights; light {index} was asked for")
    where = f"{root}[{index}]"
    entry = lights[index]
    if not isinstance(entry, dict):
        raise doc.error(where, "must be an object")
    irradiance = _irradiance_coefficients(doc, entry, where)
    intensity = entry.get("intensity", 1.0)
    if isinstance(intensity, bool) or not isinstance(intensity, (int, float)) or not 0 <= intensity < float("inf"):
        raise doc.error(f"{where}.intensity", f"must be a non-negative number, got {intensity!r}")
    quaternion = doc.numbers(entry, "rotation", where, 4, [0.0, 0.0, 0.0, 1.0])
    if abs(np.linalg.norm(quaternion) - 1) > 1e-3:
        raise doc.error(f"{where}.rotation", f"must be a unit quaternion (x, y, z, w), "
                                             f"has length {np.linalg.norm(quaternion):.4g}")
    rotation = quat_to_matrix(quat_normalize(quaternion))
    return (Lighting.from_irradiance(irradiance) * intensity).rotated(rotation)


def _lights(doc):
    """The extension's ``lights`` array and its JSON path."""
    extensions = doc.json.get("extensions", {})
    if not isinstance(extensions, dict):
        raise doc.error("extensions", "must be an object")
    root = f"extensions.{EXTENSION}"
    extension = extensions.get(EXTENSION)
    if extension is None:
        raise doc.error(root, "is missing: the file has no image-based lights")
    if not isinstance(extension, dict):
        raise doc.error(root, "must be an object")
    lights = doc.list("lights", extension, root)
    if not lights:
        raise doc.error(f"{root}.lights", "has no lights")
    return lights, f"{root}.lights"


def _default_light(doc):
    """The light the default scene names, else 0."""
    scene_index = doc.json.get("scene", 0)
    scenes = doc.list("scenes")
    if type(scene_index) is not int or not 0 <= scene_index < len(scenes) or not isinstance(scenes[scene_index], dict):
        return 0
    extensions = scenes[scene_index].get("extensions")
    reference = extensions.get(EXTENSION) if isinstance(extensions, dict) else None
    if not isinstance(reference, dict):
        return 0
    return doc.integer(reference, "light", f"scenes[{scene_index}].extensions.{EXTENSION}")


def _irradiance_coefficients(doc, entry, where):
    path = f"{where}.irradianceCoefficients"
    value = entry.get("irradianceCoefficients")
    if value is None:
        raise doc.error(path, "is required")
    if not isinstance(value, list) or len(value) != 9:
        raise doc.error(path, f"must be an array of 9 [r, g, b] triplets, got "
                              f"{len(value) if isinstance(value, list) else type(value).__name__}")
    try:
        return rgb_triplets(value, "")
    except LightingError as exc:
        raise doc.error(f"{path}{exc.field}", exc.problem) from None


__all__ = ["GltfError", "LightSourceError", "load_lighting", "read_equirect"]
