"""Base colour textures of a glTF character, decoded for a renderer (the .prt asset
keeps geometry and transfer only; a playback takes its images from the source file)."""

import io

import numpy as np

from .gltf_document import Document
from .gltf_import import TEXTURE_IMAGE_EXTENSIONS


def base_color_images(file):
    """``{material index: (H, W, 3) uint8 sRGB}`` for every material with a base colour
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
        source = _texture_source(doc, texture, f"textures[{info['index']}]")
        if source not in decoded:
            decoded[source] = _decoded(doc, source)
        images[m] = decoded[source]
    return images


def _texture_source(doc, texture, path):
    """The PNG or JPEG image a texture samples; a texture whose only image is in another
    format (EXT_texture_webp, KHR_texture_basisu, ...) is refused by that name."""
    if "source" not in texture:
        for name in TEXTURE_IMAGE_EXTENSIONS:
            if doc.extension(texture, name, path) is not None:
                raise doc.error(f"{path}.extensions.{name}", f"the texture's only image is {name}'s, which artprt "
                                                             "does not decode (PNG and JPEG are)")
    return doc.integer(texture, "source", path)


def _decoded(doc, source):
    """``images[source]`` as ``(H, W, 3)`` uint8 sRGB pixels, whatever kind of PNG or
    JPEG it is (see :func:`srgb_pixels`). The document's own checks of the bytes raise
    as they are; only decoding them is wrapped, so no error names the image twice."""
    from PIL import Image

    data = doc.image_bytes(source)
    try:
        with Image.open(io.BytesIO(data)) as image:
            image.load()
            return srgb_pixels(image)
    except (OSError, ValueError, SyntaxError) as exc:  # what Pillow's decoders raise
        raise doc.error(f"images[{source}]", f"does not decode as an image ({exc})") from None


SIXTEEN_BIT_GREY = ("I;16", "I;16B", "I;16L", "I;16N", "I")


def srgb_pixels(image):
    """A Pillow image as ``(H, W, 3)`` uint8 sRGB, the renderers' texture (alpha is not
    shaded): 16-bit grey scaled to 8 bits (Pillow's own conversion clips it at 255),
    every other mode (1-bit, grey, grey + alpha, palette, CMYK, YCbCr) by Pillow's
    conversion to RGB, so a white 1-bit pixel is 255 and a grey + alpha pixel is grey."""
    if image.mode in SIXTEEN_BIT_GREY:
        grey = np.clip(np.rint(np.asarray(image, dtype=np.float64) / 257.0), 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)
    return np.asarray(image.convert("RGB"), dtype=np.uint8)
