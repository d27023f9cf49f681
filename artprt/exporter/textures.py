"""Base colour textures of a glTF character, decoded for a renderer (the .prt asset
keeps geometry and transfer only; a playback takes its images from the source file)."""

import io

import numpy as np

from .gltf_document import Document


def base_color_images(file):
    """``{material index: (H, W, C) uint8}`` for every material with a base colour
    texture. An image that does not decode raises the document's error naming it."""
    doc = Document.load(file)
    images, decoded = {}, {}  # decoded: by image index, as materials may share one
    for m, material in enumerate(doc.list("materials")):
        pbr = material.get("pbrMetallicRoughness", {})
        info = pbr.get("baseColorTexture") if isinstance(pbr, dict) else None
        if not isinstance(info, dict):
            continue
        path = f"materials[{m}].pbrMetallicRoughness.baseColorTexture"
        texture = doc.item("textures", doc.integer(info, "index", path), f"{path}.index")
        source = doc.integer(texture, "source", f"textures[{info['index']}]")
        if source not in decoded:
            decoded[source] = _decoded(doc, source)
        images[m] = decoded[source]
    return images


def _decoded(doc, source):
    """``images[source]`` as pixels. The document's own checks of the bytes raise as they
    are; only decoding them is wrapped, so no error names the image twice."""
    import imageio.v3 as iio

    data = doc.image_bytes(source)
    try:
        return np.asarray(iio.imread(io.BytesIO(data)), dtype=np.uint8)
    except (OSError, ValueError) as exc:
        raise doc.error(f"images[{source}]", f"does not decode as an image ({exc})") from None
