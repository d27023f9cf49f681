"""Every kind of PNG and JPEG Pillow reads decodes to the RGB the file means: 1-bit,
grey, grey + alpha, palette (with transparency), 16-bit grey, RGBA, CMYK and grey JPEG."""

import io

import numpy as np
import pytest
from PIL import Image

from artprt.exporter.textures import base_color_images
from gltf_files import textured_file

# A 4 × 6 picture in eight colours, with a white and a black pixel in every row.
COLOURS = np.array([[255, 255, 255], [0, 0, 0], [200, 30, 30], [30, 200, 30], [30, 30, 200],
                    [128, 128, 128], [250, 200, 10], [10, 90, 160]], dtype=np.uint8)
INDEX = np.array([[0, 1, 2, 3, 4, 5], [1, 0, 6, 7, 2, 3], [0, 5, 4, 1, 6, 7], [7, 6, 1, 0, 5, 4]])
RGB = COLOURS[INDEX]
GREY = np.array([[0, 255, 17, 128, 200, 64]] * 4, dtype=np.uint8)


def encoded(image, kind="PNG", **options):
    out = io.BytesIO()
    image.save(out, kind, **options)
    return out.getvalue()


def decoded(tmp_path, data):
    return base_color_images(textured_file(tmp_path, data))[0]


def grey_rgb(grey):
    return np.repeat(grey[..., None], 3, axis=2)


def test_one_bit_white_is_white(tmp_path):
    bits = GREY > 100
    pixels = decoded(tmp_path, encoded(Image.fromarray(bits)))
    assert Image.open(io.BytesIO(encoded(Image.fromarray(bits)))).mode == "1"
    np.testing.assert_array_equal(pixels, grey_rgb(np.where(bits, 255, 0).astype(np.uint8)))


def test_grey_and_grey_with_alpha_are_grey(tmp_path):
    np.testing.assert_array_equal(decoded(tmp_path, encoded(Image.fromarray(GREY, "L"))), grey_rgb(GREY))
    alpha = np.stack([GREY, 255 - GREY], axis=2)
    data = encoded(Image.fromarray(alpha, "LA"))
    assert Image.open(io.BytesIO(data)).mode == "LA"
    np.testing.assert_array_equal(decoded(tmp_path, data), grey_rgb(GREY))


def test_palette_with_transparency_is_its_colours(tmp_path):
    image = Image.fromarray(INDEX.astype(np.uint8), "P")
    image.putpalette(COLOURS.ravel().tolist())
    data = encoded(image, transparency=3)
    assert Image.open(io.BytesIO(data)).mode == "P"
    np.testing.assert_array_equal(decoded(tmp_path, data), RGB)


def test_sixteen_bit_grey_is_scaled_not_clipped(tmp_path):
    deep = (GREY.astype(np.uint16) * 257)
    data = encoded(Image.fromarray(deep))
    assert Image.open(io.BytesIO(data)).mode.startswith("I")
    np.testing.assert_array_equal(decoded(tmp_path, data), grey_rgb(GREY))


def test_rgba_drops_alpha_and_keeps_colour(tmp_path):
    rgba = np.concatenate([RGB, np.full((4, 6, 1), 40, np.uint8)], axis=2)
    np.testing.assert_array_equal(decoded(tmp_path, encoded(Image.fromarray(rgba, "RGBA"))), RGB)


@pytest.mark.parametrize("mode", ["CMYK", "L", "RGB"])
def test_jpeg_of_every_colour_model_is_near_its_rgb(tmp_path, mode):
    big = np.kron(RGB, np.ones((8, 8, 1), np.uint8))  # whole 8 × 8 blocks: JPEG keeps flat blocks
    image = Image.fromarray(big, "RGB").convert(mode)
    data = encoded(image, "JPEG", quality=98, subsampling=0)
    assert Image.open(io.BytesIO(data)).mode == mode
    expected = np.asarray(image.convert("RGB"), dtype=np.float64)
    pixels = decoded(tmp_path, data)
    assert pixels.shape == big.shape and pixels.dtype == np.uint8
    assert np.abs(pixels - expected).mean() < 2.0
    if mode == "CMYK":  # Pillow's naive CMYK → RGB of the picture: what the colours mean, to a few levels
        assert np.abs(pixels.astype(float) - big).mean() < 3.0
