"""How much self-shadowing one still shows: the figures of ``artprt demo``'s compare.png.

The demo exists to show shadowing that unshadowed shading misses, so it measures that
directly, on the still's pose, light and camera: the mean |luminance difference| between
ray-traced truth and unshadowed (and artprt) over the pixels the body covers, relative
to the truth's mean luminance there (what a viewer sees: surfaces hidden inside the body
or from the camera do not count), the same over every vertex, and EVALUATION.md's E of
artprt and unshadowed on that pose.
"""

import numpy as np

from ..exporter import load_character
from ..exporter.bake import BakeSettings, bake, posed_samples
from ..exporter.frames import PoseSample
from ..exporter.light_sources import load_light_source
from ..exporter.metrics import transfer_error
from ..runtime.character import Character
from ..runtime.sh import clamped_cosine

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def still_figures(source, asset, clip, time, light, rays=256, cache=None, jobs=1, progress=False, size=(480, 480)):
    """Shading differences and E of artprt and unshadowed against ray-traced truth
    (``rays`` per vertex) at ``clip``'s ``time`` under ``light``, seen by the camera of
    ``artprt play`` at ``size``, as a dict."""
    imported = load_character(source)
    frame = PoseSample(clip, float(time))
    truth = bake(imported, [frame], BakeSettings(rays=rays), jobs=jobs, cache=cache, progress=progress).transfer[0]
    _, normals = next(posed_samples(imported, [frame]))
    unshadowed = clamped_cosine(normals.astype(np.float64), 4).astype(np.float32)
    character = Character.load(asset)
    instance = character.new_instances()
    character.sample(instance, clip, time)
    character.evaluate(instance, load_light_source(light, order=character.sh_order))
    artprt = character.transfer(instance.poses[0])
    light_in_character = instance.character_lights[0].astype(np.float64)
    truth_luminance = vertex_luminance(character, truth, light_in_character)
    pictures = luminance_pictures(character, instance, clip, time, size,
                                  [vertex_luminance(character, t, light_in_character) for t in (truth, artprt, unshadowed)])
    return {
        "clip": clip, "time": float(time), "light": light, "truth_rays": rays,
        "unshadowed_difference": picture_difference(pictures[2], pictures[0]),
        "artprt_difference": picture_difference(pictures[1], pictures[0]),
        "unshadowed_vertex_difference": shading_difference(
            vertex_luminance(character, unshadowed, light_in_character), truth_luminance),
        "artprt_vertex_difference": shading_difference(
            vertex_luminance(character, artprt, light_in_character), truth_luminance),
        "unshadowed_error": transfer_error(unshadowed, truth),
        "artprt_error": transfer_error(artprt, truth),
    }


def vertex_luminance(character, transfer, light):
    """Luminance of each vertex: albedo/π · T · L, with T and L in the character frame."""
    return (character.albedo_over_pi * (transfer.astype(np.float64) @ light)) @ LUMINANCE


def shading_difference(estimate, truth):
    """Mean |estimate − truth| over the vertices, relative to the truth's mean: how far
    the picture is off, as a fraction of how bright it is."""
    return float(np.mean(np.abs(estimate - truth)) / max(np.mean(truth), 1e-12))


def luminance_pictures(character, instance, clip, time, size, luminances):
    """Each of ``luminances`` (per vertex) rendered, linear, by the camera of ``artprt
    play``; pixels off the body are NaN."""
    from ..runtime.render import Renderer
    from ..preview.camera import Camera, CrowdLayout

    camera = Camera.framing(character, CrowdLayout.single(character.clips[clip]), np.array([time]), size)
    view = camera.view_projection(0.0)
    renderer = Renderer(character, size)
    try:
        renderer.set_palette(instance.palette)
        renderer.exposure = 1.0 / max(max(float(np.max(lum)) for lum in luminances), 1e-12)
        pictures, body = [], None
        for lum in luminances:
            renderer.set_vertex_radiance(np.repeat(lum[:, None], 3, axis=1).astype(np.float32))
            srgb = renderer.render(view, background=(0.0, 0.0, 0.0), textured=False)[..., 0] / 255.0
            linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
            if body is None:  # white where the body is, black elsewhere
                renderer.set_vertex_radiance(np.ones((len(lum), 3), np.float32) / renderer.exposure)
                body = renderer.render(view, background=(0.0, 0.0, 0.0), textured=False)[..., 0] == 255
                renderer.set_vertex_radiance(np.repeat(lum[:, None], 3, axis=1).astype(np.float32))
            pictures.append(np.where(body, linear / renderer.exposure, np.nan))
        return pictures
    finally:
        renderer.release()


def picture_difference(estimate, truth):
    """:func:`shading_difference` over the pixels the body covers."""
    body = np.isfinite(truth)
    return shading_difference(estimate[body], truth[body])
