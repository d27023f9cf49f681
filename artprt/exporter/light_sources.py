"""Lighting from files, glTF ``EXT_lights_image_based`` included: the runtime's
presets, images and JSON (``runtime/light_files.py``), and the image-based lights of a
glTF file, read with the exporter's validating glTF reader. Every error is a
:class:`LightSourceError` naming the file and the JSON path.
"""

import re
from pathlib import Path

import numpy as np

from ..runtime import light_files
from ..runtime.light_files import LightSourceError, as_number
from ..runtime.lighting import Lighting, LightingError, rgb_triplets
from ..runtime.transforms import quat_normalize, quat_to_matrix
from .gltf_document import Document, GltfError

EXTENSION = "EXT_lights_image_based"
GLTF_SUFFIXES = (".gltf", ".glb")
SUFFIXES = light_files.SUFFIXES + GLTF_SUFFIXES
_LIGHT_SUFFIX = re.compile(r"(.+\.gl(?:tf|b))#(\d+)", re.IGNORECASE)


def load_light_source(spec, order=4, light=None):
    """Lighting of ``order`` as ``runtime.light_files.load_lighting`` reads it, or from a
    ``.gltf`` / ``.glb``: light ``light`` of its ``EXT_lights_image_based`` (or
    ``FILE#N``; by default the one the default scene names, else 0)."""
    text = str(spec)
    match = _LIGHT_SUFFIX.fullmatch(text)
    if match and not Path(text).exists():
        if light is not None:
            raise LightSourceError(text, "", "give the light either as FILE#N or as light=, not both")
        text, light = match.group(1), int(match.group(2))
    if Path(text).suffix.lower() in GLTF_SUFFIXES:
        return _load_gltf_light(Path(text), light).with_order(order)
    if light is not None:
        raise LightSourceError(text, "", "only a glTF file holds numbered lights")
    return light_files.load_lighting(spec, order, SUFFIXES)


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
    intensity = as_number(entry.get("intensity", 1.0))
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
    value = [[as_number(x) for x in rgb] if isinstance(rgb, list) else rgb for rgb in value]
    try:
        return rgb_triplets(value, "")
    except LightingError as exc:
        raise doc.error(f"{path}{exc.field}", exc.problem) from None


__all__ = ["GltfError", "LightSourceError", "load_light_source"]
