"""Pictures of shaded vertices: exposure, error maps on one scale, labelled grids.

Error maps show |Δ luminance| / the reference's mean luminance, from 0 to
``ERROR_RANGE``, on matplotlib's ``inferno``; the same scale in every picture, so two
pictures can be compared by eye.
"""

import io

import numpy as np

from ..runtime.sh import clamped_cosine

ERROR_RANGE = 0.5  # error maps run from 0 to this |Δ luminance| / mean luminance
ERROR_SCALE_LABEL = f"|error| / mean: 0 ... {ERROR_RANGE:g}"
REC709 = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


def luminance(rgb):
    return rgb @ REC709


def exposure_for(radiance):
    """The exposure that puts the brightest 1 % of vertices just below white."""
    return 0.85 / max(float(np.percentile(luminance(radiance), 99)), 1e-6)


def unshadowed_radiance(character, instances, index=0):
    """albedo/π · E(n) of an evaluated instance's skinned normals under its world light
    (truncated to the asset's order, as artprt sees it): shading with no shadows at all."""
    lobes = clamped_cosine(instances.normals[index].astype(np.float64), character.sh_order)
    return character.albedo_over_pi * (lobes @ instances.world_lights[index])


def unshadowed_transfer(character, instances, index=0):
    """The clamped-cosine lobe of an evaluated instance's skinned normals, as transfer in
    the character frame (the frame its transfer and ground truth are in)."""
    rotation = instances.character_frames[index][:3, :3].astype(np.float64)  # character → scene
    return clamped_cosine(instances.normals[index].astype(np.float64) @ rotation, character.sh_order)


def error_colours(relative):
    """Per-vertex linear RGB of a 0 … ERROR_RANGE error on matplotlib's ``inferno``."""
    from matplotlib import colormaps

    srgb = colormaps["inferno"](np.clip(relative / ERROR_RANGE, 0.0, 1.0))[:, :3]
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4).astype(np.float32)


def colour_bar(shape):
    """A panel with the error maps' scale: ``inferno`` from 0 (left) to ERROR_RANGE."""
    from matplotlib import colormaps

    height, width = shape[:2]
    panel = np.full(shape, (20, 20, 26), np.uint8)
    bar = (colormaps["inferno"](np.linspace(0.0, 1.0, width * 3 // 4))[:, :3] * 255).astype(np.uint8)
    top = height // 2 - height // 16
    panel[top:top + height // 8, width // 8:width // 8 + len(bar)] = bar
    return panel


def label_grid(rows, labels):
    """Panels ``rows[r][c]`` (equal uint8 images) tiled, each with its label at the top left."""
    from PIL import Image, ImageDraw, ImageFont

    grid = np.vstack([np.hstack(row) for row in rows])
    image = Image.fromarray(grid)
    draw = ImageDraw.Draw(image)
    height, width = rows[0][0].shape[:2]
    font = ImageFont.load_default(size=max(12, height // 24))
    for r, row in enumerate(labels):
        for c, text in enumerate(row):
            draw.text((c * width + 8, r * height + 6), text, fill=(235, 235, 235), font=font)
    return np.asarray(image)


def png_bytes(image, optimize=True):
    """A uint8 image as PNG file bytes (``optimize``: smaller, slower)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", optimize=optimize)
    return buffer.getvalue()


class Panels:
    """One view of one posed instance (its palette already set on ``renderer``): shaded
    panels at one ``exposure``, and error maps against the ``reference`` radiance."""

    def __init__(self, renderer, view, reference, exposure):
        self.renderer, self.view, self.exposure = renderer, view, exposure
        self.reference = luminance(reference)
        self.scale = float(np.mean(self.reference)) + 1e-12

    def shaded(self, radiance):
        """The panel of per-vertex ``radiance`` ``(V, 3)``, textured."""
        self.renderer.exposure = self.exposure
        self.renderer.set_vertex_radiance(radiance)
        return self.renderer.render(self.view)

    def error_map(self, radiance):
        """The panel of ``radiance``'s relative luminance error against the reference."""
        self.renderer.exposure = 1.0
        relative = np.abs(luminance(radiance) - self.reference) / self.scale
        self.renderer.set_vertex_radiance(error_colours(relative))
        image = self.renderer.render(self.view, textured=False)
        self.renderer.exposure = self.exposure
        return image
