"""The sample glTF playback: a clip of an exported character, shaded by artprt on the
GPU, written to a video, a GIF or a folder of PNGs.

The asset gives the skeleton, clips and transfer; the source glTF gives the base colour
textures. ``compare`` adds ray-traced ground truth and unshadowed shading beside
artprt, with a row of per-vertex error maps under them.
"""

from dataclasses import dataclass
from math import pi
from pathlib import Path

import numpy as np

from ..exporter.bake import MAX_RAYS
from ..exporter.light_sources import load_light_source
from ..exporter.metrics import transfer_error
from ..exporter.options import OptionError, is_whole, positive, whole
from ..exporter.textures import base_color_images
from ..preview import PreviewError
from ..preview.camera import MAX_CROWD, Camera, CrowdLayout, crowd_layout
from ..preview.pictures import (ERROR_SCALE_LABEL, Panels, colour_bar, exposure_for, label_grid, unshadowed_radiance,
                                unshadowed_transfer)
from ..preview.progress import progress_bar
from ..preview.video import MAX_FPS, FrameWriter, check_output
from ..runtime.character import open_exported
from ..runtime.render import Renderer

MAX_CROWD_VERTICES = 2 ** 24  # instances × vertices of a --crowd: the instances' buffers hold ~140 B each


class PlaybackError(PreviewError):
    """Bad playback input, with a one-line message naming the file or option."""


@dataclass
class PlaybackOptions:
    clip: str
    light: str = "sky"
    rotate_light: bool = False
    orbit: bool = False
    size: tuple = (640, 480)
    fps: float = 30.0
    compare: bool = False
    truth_rays: int = 256
    frames: int = None  # at most this many frames (None: the whole clip)
    times: tuple = None  # these clip times instead (seconds)
    jobs: int = 1
    cache: object = None  # a BakeCache for the ground truth
    progress: bool = True
    crowd: int = 0  # this many instances on a grid instead of one, each on its own clip and phase

    def __post_init__(self):
        self.fps = positive("fps", self.fps, MAX_FPS, optional=False)
        if not (isinstance(self.size, (tuple, list)) and len(self.size) == 2
                and all(is_whole(n) and 16 <= n <= 8192 and n % 2 == 0 for n in self.size)):
            raise OptionError("size", f"must be an even width and height from 16 to 8192, got {self.size!r}")
        self.size = tuple(int(n) for n in self.size)
        self.truth_rays = whole("truth_rays", self.truth_rays, 1, MAX_RAYS)
        self.frames = whole("frames", self.frames, 1, optional=True)
        self.jobs = whole("jobs", self.jobs, 1)
        self.crowd = whole("crowd", self.crowd, 0, MAX_CROWD)
        if self.crowd and self.compare:
            raise OptionError("crowd", "cannot be used with compare: compare one instance")


def play(source, asset, output, options):
    """Render ``options.clip`` of ``asset`` (exported from the glTF ``source``) to
    ``output`` (.mp4, .gif, .png for a still of the first frame, or a folder); returns a
    summary dict."""
    check_output(output)
    character, clip = open_clip(source, asset, options.clip)
    lighting = load_light_source(options.light, order=character.sh_order)
    times = (np.asarray(options.times, dtype=np.float64) if options.times is not None
             else clip_times(clip.duration, options.fps, options.frames))
    if Path(output).suffix.lower() == ".png":
        times = times[:1]  # a still: render (and bake) one frame only
    if options.crowd * character.mesh.vertex_count > MAX_CROWD_VERTICES:
        raise PlaybackError(f"--crowd {options.crowd}: {character.mesh.vertex_count:,} vertices each make more than "
                            f"{MAX_CROWD_VERTICES:,} instance vertices (about 140 bytes each); ask for fewer")
    layout = (crowd_layout(character, options.crowd, _starting_with(character, clip)) if options.crowd
              else CrowdLayout.single(clip))
    camera = Camera.framing(character, layout, times, options.size)
    truth = _ground_truth(source, clip.name, times, character, options) if options.compare else None
    renderer = Renderer(character, options.size, textures=base_color_images(source), instances=len(layout.clips))
    try:
        errors = _render(character, layout, lighting, times, camera, truth, renderer, output, options)
    finally:
        renderer.release()
    summary = {"output": str(output), "clip": clip.name, "frames": len(times), "fps": options.fps,
               "size": list(options.size), "light": options.light, "instances": len(layout.clips)}
    if errors:
        summary["shaded_error"] = float(np.sqrt(np.mean(np.square(errors))))
    return summary


def _starting_with(character, clip):
    """The asset's clips, ``clip`` first: what a crowd's instances play in turn."""
    return [clip] + [other for other in character.clips.values() if other is not clip]


def _render(character, layout, lighting, times, camera, truth, renderer, output, options):
    """Write every frame; returns the per-frame shaded errors of a comparison."""
    shading, errors = Shading(character, renderer), []
    instances = layout.new_instances(character)
    bar = progress_bar(len(times), "play", "frame", options.progress)
    with FrameWriter(output, options.fps) as writer, bar:
        for i, t in enumerate(times):
            bar.update()
            character.sample(instances, layout.clips, layout.clip_times(t))
            light = lighting.rotated_about_y(2 * pi * i / len(times)) if options.rotate_light else lighting
            view = camera.view_projection(2 * pi * i / len(times) if options.orbit else 0.0)
            if truth is None:
                character.evaluate_weights(instances, light)  # the GPU path: no vertex work here
                writer.write(shading.artprt(instances, view))
            else:
                character.evaluate(instances, light)
                panels, error = shading.compare(instances, truth[i], view)
                errors.append(error)
                writer.write(panels)
    return errors


def clip_times(duration, fps, limit=None):
    """Frame times k / fps over ``[0, duration)`` (one frame for a still clip), at most
    ``limit`` of them evenly spread. Frames are counted before any is made, so a clip
    with a key at 10⁷ s costs nothing under a limit; more than MAX_SAMPLES are refused."""
    from math import ceil

    from ..exporter.frames import MAX_SAMPLES, evenly_spread

    count = max(1, ceil(duration * fps))
    if min(count, limit or count) > MAX_SAMPLES:
        raise PlaybackError(f"the clip lasts {duration:g} s: {count:,} frames at {fps:g} fps are more than "
                            f"{MAX_SAMPLES:,}; give --max-frames or a lower --fps")
    if count >= 2**53:  # frame numbers would no longer be exact
        raise PlaybackError(f"the clip lasts {duration:g} s: too many frames to count at {fps:g} fps")
    return evenly_spread(count, limit) / fps


def open_clip(source, asset, clip):
    """The asset's character and clip ``clip``, checked against the glTF ``source`` it
    was exported from (whose textures a renderer takes): by the SHA-256 the asset
    records, or else by the skeleton and mesh."""
    from ..exporter import load_character
    from ..exporter.asset_content import check_exported_from

    character = open_exported(source, asset, PlaybackError)
    if not character.metadata.get("source", {}).get("sha256"):
        check_exported_from(character, load_character(source), source, asset, PlaybackError)
    if clip not in character.clips:
        raise PlaybackError(f"{asset}: no clip {clip!r} (clips: {', '.join(character.clips) or 'none'})")
    return character, character.clips[clip]


def _ground_truth(source, clip, times, character, options):
    """Ray-traced transfer ``(N, V, C)`` of every played frame, through the bake cache."""
    from ..exporter import load_character
    from ..exporter.bake import BakeSettings, bake
    from ..exporter.frames import PoseSample

    frames = [PoseSample(clip, float(t)) for t in times]
    settings = BakeSettings(order=character.sh_order, rays=options.truth_rays)
    return bake(load_character(source), frames, settings, jobs=options.jobs, cache=options.cache,
                progress=options.progress).transfer


class Shading:
    """The images of one frame: artprt alone, or the comparison grid."""

    def __init__(self, character, renderer):
        self.character, self.renderer = character, renderer
        self.exposure = None

    def artprt(self, instance, view):
        """artprt's image of one instance after ``evaluate_weights``."""
        self.renderer.show(instance)
        if self.exposure is None:  # once, from the first frame's radiance shaded on the CPU
            self._expose(self.character.shade(instance)[0])
        return self.renderer.render(view)

    def compare(self, instance, truth, view):
        """Top row: ground truth, artprt, unshadowed; bottom row: their error maps, for
        one evaluated instance, each labelled with its E against the truth (EVALUATION.md:
        the same figure as the demo's caption and ``artprt evaluate``). Returns the image
        and artprt's relative RMS radiance error on this frame, under this light."""
        radiance = instance.radiance[0]
        truth_radiance = self.character.albedo_over_pi * (truth @ instance.character_lights[0])
        unshadowed = unshadowed_radiance(self.character, instance)
        self._expose(truth_radiance)
        self.renderer.set_palette(instance.palette)
        panels = Panels(self.renderer, view, truth_radiance, self.exposure)
        top = [panels.shaded(shown) for shown in (truth_radiance, radiance, unshadowed)]
        bottom = [colour_bar(top[0].shape), panels.error_map(radiance), panels.error_map(unshadowed)]
        error = np.sqrt(np.sum((radiance - truth_radiance) ** 2) / np.sum(truth_radiance ** 2))
        artprt_e = transfer_error(self.character.transfer(instance.poses[0]), truth)
        unshadowed_e = transfer_error(unshadowed_transfer(self.character, instance), truth)
        return label_grid([top, bottom], [["ground truth", "artprt", "unshadowed"],
                                          [ERROR_SCALE_LABEL, f"artprt E {artprt_e:.3f}",
                                           f"unshadowed E {unshadowed_e:.3f}"]]), error

    def _expose(self, radiance):
        """Fix the exposure on the first frame (bright parts just below white), then hold it."""
        if self.exposure is None:
            self.exposure = exposure_for(radiance)
        self.renderer.exposure = self.exposure
