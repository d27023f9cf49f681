"""Base colour textures for renderers: each material's decoded image, and one error line
for an image that cannot be read, naming it once."""

import numpy as np
import pytest
from gltf_files import png_bytes, textured_file

from artprt.exporter import GltfError
from artprt.exporter.textures import base_color_images

PIXELS = np.arange(4 * 8 * 3, dtype=np.uint8).reshape(4, 8, 3)


def corrupted_pixels(data):
    """A PNG whose header is sound but whose compressed pixels are not."""
    start = data.index(b"IDAT") + 4
    return data[:start] + bytes(b ^ 0x5A for b in data[start:start + 16]) + data[start + 16:]


def test_materials_sharing_an_image_get_its_pixels_decoded_once(tmp_path):
    images = base_color_images(textured_file(tmp_path, png_bytes(PIXELS), materials=2))
    np.testing.assert_array_equal(images[0], PIXELS)
    assert images[1] is images[0]


def test_an_image_refused_by_its_header_is_named_once(tmp_path):
    path = textured_file(tmp_path, png_bytes(PIXELS)[:20])
    with pytest.raises(GltfError) as caught:
        base_color_images(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: images[0]: does not decode as an image: ")
    assert message.count("images[0]") == 1 and str(path) not in message[len(str(path)):]


def test_an_image_whose_pixels_do_not_decode_is_named_once(tmp_path):
    path = textured_file(tmp_path, corrupted_pixels(png_bytes(PIXELS)))
    with pytest.raises(GltfError) as caught:
        base_color_images(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: images[0]: does not decode as an image (")
    assert message.count("images[0]") == 1
