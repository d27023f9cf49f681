"""The sample glTF playback: a clip of an exported character, shaded by artprt on the
GPU, written to a video, a GIF or a folder of PNGs.

The asset gives the skeleton, clips and transfer; the source glTF gives the base colour
textures. ``compare`` adds ray-traced ground truth and unshadowed shading beside
artprt, with a row of per-vertex error maps under them.
"""

import os
from dataclasses import dataclass
from math import pi
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..exporter.asset_content import open_exported
from ..exporter.light_sources import load_lighting
from ..exporter.textures import base_color_images
from ..runtime.render import Renderer, look_at, perspective
from ..runtime.sh import clamped_cosine

OUTPUT_SUFFIXES = (".mp4", ".gif", ".png")  # .png: one still image; no suffix: a folder of PNGs
MAX_FPS = 240.0
MAX_CROWD_VERTICES = 2 ** 24  # instances × vertices of a --crowd: the instances' buffers hold ~140 B each
ERROR_RANGE = 0.5  # error maps run from 0 to this |Δ luminance| / mean luminance


class PlaybackError(ValueError):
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


def play(source, asset, output, options):
    """Render ``options.clip`` of ``asset`` (exported from the glTF ``source``) to
    ``output`` (.mp4, .gif, .png for a still of the first frame, or a folder); returns a
    summary dict."""
    check_output(output)
    if not (0 < options.fps <= MAX_FPS):
        raise PlaybackError(f"--fps must be in (0, {MAX_FPS:g}], got {options.fps}")
    if options.crowd and options.compare:
        raise PlaybackError("--crowd and --compare do not go together: compare one instance")
    character, clip = open_clip(source, asset, options.clip)
    lighting = load_lighting(options.light, order=character.sh_order)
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
    with FrameWriter(output, options.fps) as writer:
        for i, t in enumerate(tqdm(times, unit="frame", desc="play", disable=not options.progress)):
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


def check_output(output):
    """Refuse an output that could not be written, before any work is done."""
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix and suffix not in OUTPUT_SUFFIXES:
        raise PlaybackError(f"-o {output}: write .mp4, .gif, .png (a still) or a folder name without a suffix")
    if suffix and output.is_dir():
        raise PlaybackError(f"-o {output}: is a folder; give a file name")
    if not suffix and output.exists() and not output.is_dir():
        raise PlaybackError(f"-o {output}: is a file, not a folder")
    if not output.parent.is_dir():
        raise PlaybackError(f"-o {output}: folder {output.parent} does not exist")


def clip_times(duration, fps, limit=None):
    """Frame times k / fps over ``[0, duration)`` (one frame for a still clip), at most
    ``limit`` of them evenly spread. Frames are counted before any is made, so a clip
    with a key at 10⁷ s costs nothing under a limit; more than MAX_FRAMES are refused."""
    from math import ceil

    from ..exporter.frames import MAX_FRAMES, evenly_spread

    count = max(1, ceil(duration * fps))
    if min(count, limit or count) > MAX_FRAMES:
        raise PlaybackError(f"the clip lasts {duration:g} s: {count:,} frames at {fps:g} fps are more than "
                            f"{MAX_FRAMES:,}; give --max-frames or a lower --fps")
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
    from ..exporter.frames import Frame

    frames = [Frame(clip, float(t)) for t in times]
    settings = BakeSettings(order=character.sh_order, rays=options.truth_rays)
    return bake(load_character(source), frames, settings, jobs=options.jobs, cache=options.cache,
                progress=options.progress).transfer


@dataclass
class CrowdLayout:
    """Where a crowd's instances stand and what they play: ``placements`` ``(N, 4, 4)``,
    each instance's clip, and how many seconds it runs ahead of the crowd's clock."""

    placements: np.ndarray
    clips: list
    offsets: np.ndarray

    @classmethod
    def single(cls, clip):
        """One instance where the file puts it, playing ``clip``."""
        return cls(np.eye(4)[None], [clip], np.zeros(1))

    def clip_times(self, t):
        """Each instance's clip time ``(N,)`` at crowd time ``t`` seconds, every clip
        looping once past its end."""
        durations = np.array([clip.duration for clip in self.clips])
        ahead = t + self.offsets
        return np.where(ahead > durations, np.mod(ahead, np.maximum(durations, 1e-9)), ahead)

    def new_instances(self, character):
        """The crowd's instances, placed."""
        instances = character.new_instances(len(self.clips))
        instances.placements[...] = self.placements
        return instances


def crowd_layout(character, count, clips=None):
    """``count`` instances on a square grid in the ground plane, a little more than one
    character apart, each on ``clips`` (default: all the asset's) in turn at its own
    phase: the crowd of ``artprt play --crowd`` and ``benchmarks/crowd.py``."""
    clips = list(character.clips.values()) if clips is None else list(clips)
    if not clips:
        raise PlaybackError(f"{character.name}: has no clips for a crowd to play")
    rest = character.new_instances()
    character.joint_matrices(rest)
    character.skin(rest)
    extent = np.ptp(rest.positions[0], axis=0)
    spacing = 1.3 * max(extent[0], extent[2], 1e-3)
    columns = int(np.ceil(np.sqrt(count)))
    row, column = np.divmod(np.arange(count), columns)
    placements = np.repeat(np.eye(4)[None], count, axis=0)
    placements[:, 0, 3] = (column - (columns - 1) / 2) * spacing
    placements[:, 2, 3] = (row - (row.max() / 2)) * spacing
    chosen = [clips[i % len(clips)] for i in range(count)]
    phases = np.mod(np.arange(count) * 0.6180339887, 1.0)  # golden-ratio steps: no two in step
    return CrowdLayout(placements, chosen, phases * np.array([clip.duration for clip in chosen]))


@dataclass
class Camera:
    """A perspective camera that keeps the whole clip in view, orbiting about +y."""

    target: np.ndarray
    distance: float
    height: float
    projection: np.ndarray

    @classmethod
    def framing(cls, character, layout, times, size, fov_y=np.radians(35.0)):
        """A camera that keeps a :class:`CrowdLayout` in view at up to 16 of ``times``
        (looking down on a crowd of more than one)."""
        instances, points = layout.new_instances(character), []
        for t in times[np.linspace(0, len(times) - 1, min(len(times), 16)).astype(int)]:
            character.sample(instances, layout.clips, layout.clip_times(t))
            character.joint_matrices(instances)
            points.append(character.skin(instances)[0].reshape(-1, 3).copy())
        return cls.around(np.concatenate(points), size, fov_y, np.radians(25.0) if len(layout.clips) > 1 else None)

    @classmethod
    def around(cls, points, size, fov_y=np.radians(35.0), elevation=None):
        """A camera that keeps every one of the scene-space ``points`` ``(…, 3)`` in view,
        from a little above them, or looking down by ``elevation`` (radians) on a crowd."""
        points = np.asarray(points).reshape(-1, 3)
        low, high = points.min(axis=0), points.max(axis=0)
        target, radius = (low + high) / 2, max(np.linalg.norm(high - low) / 2, 1e-6)
        across = max(np.hypot(high[0] - low[0], high[2] - low[2]) / 2, 1e-6)  # any turn about +y
        up = max((high[1] - low[1]) / 2, 1e-6)
        aspect = size[0] / size[1]
        tan_y = np.tan(fov_y / 2)
        if elevation is None:  # in view at any turn about +y
            distance = across + 1.1 * max(across / (tan_y * aspect), up / tan_y)
            height = 0.15 * radius
        else:  # from the front, the ground's depth seen foreshortened
            width, depth = (high[0] - low[0]) / 2, (high[2] - low[2]) / 2
            seen_up = up * np.cos(elevation) + depth * np.sin(elevation)
            distance = depth + 1.1 * max(width / (tan_y * aspect), seen_up / tan_y)
            height = distance * np.tan(elevation)
        return cls(target, distance, height, perspective(fov_y, aspect, distance / 100, distance + 4 * radius))

    def view_projection(self, angle):
        """Looking at the clip from +z (the glTF front) turned by ``angle`` about +y."""
        eye = self.target + np.array([self.distance * np.sin(angle), self.height, self.distance * np.cos(angle)])
        return self.projection @ look_at(eye, self.target)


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
        one evaluated instance. Returns the image and artprt's relative RMS radiance
        error on this frame."""
        radiance = instance.radiance[0]
        truth_radiance = self.character.albedo_over_pi * (truth @ instance.character_lights[0])
        unshadowed = unshadowed_radiance(self.character, instance)
        self._expose(truth_radiance)
        self.renderer.set_palette(instance.palette)
        truth_luminance = luminance(truth_radiance)
        scale = np.mean(truth_luminance) + 1e-12
        top, bottom = [], []
        for shown in (truth_radiance, radiance, unshadowed):
            self.renderer.exposure = self.exposure
            self.renderer.set_vertex_radiance(shown)
            top.append(self.renderer.render(view))
            if shown is truth_radiance:
                bottom.append(colour_bar(top[0].shape))  # truth has no error: the scale goes here
                continue
            self.renderer.exposure = 1.0
            relative = np.abs(luminance(shown) - truth_luminance) / scale
            self.renderer.set_vertex_radiance(error_colours(relative))
            bottom.append(self.renderer.render(view, textured=False))
        self.renderer.exposure = self.exposure
        error = np.sqrt(np.sum((radiance - truth_radiance) ** 2) / np.sum(truth_radiance ** 2))
        return label_grid([top, bottom], [["ground truth", "artprt", "unshadowed"],
                                          ["|error| / mean: 0 ... 0.5", f"artprt error {error:.3f}", "unshadowed error"]]), error

    def _expose(self, radiance):
        """Fix the exposure on the first frame (bright parts just below white), then hold it."""
        if self.exposure is None:
            self.exposure = exposure_for(radiance)
        self.renderer.exposure = self.exposure


def exposure_for(radiance):
    """The exposure that puts the brightest 1 % of vertices just below white."""
    return 0.85 / max(float(np.percentile(luminance(radiance), 99)), 1e-6)


def unshadowed_radiance(character, instances, index=0):
    """albedo/π · E(n) of an evaluated instance's skinned normals under its world light
    (truncated to the asset's order, as artprt sees it): shading with no shadows at all."""
    lobes = clamped_cosine(instances.normals[index].astype(np.float64), character.sh_order)
    return character.albedo_over_pi * (lobes @ instances.world_lights[index])


def luminance(rgb):
    return rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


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


class FrameWriter:
    """Writes frames to ``.mp4`` (H.264), ``.gif``, ``.png`` (the first frame, a still)
    or, for any other path, a folder of ``frame_NNNN.png``. A file is written beside its target and renamed at the end, so
    an interrupted run leaves the old file as it was."""

    MIN_FPS = 100 / 65535  # a frame per 655.35 s, GIF's longest delay (imageio turns MP4 rates below 5e-7 into 0)
    MAX_GIF_FPS = 100.0  # GIF delays are whole centiseconds

    def __init__(self, output, fps):
        self.output, self.fps = Path(output), fps
        self.folder = self.output.suffix.lower() not in OUTPUT_SUFFIXES
        self._check_rate()
        self._writer, self._count = None, 0
        self._temporary = self.output.with_name(f".{self.output.stem}.partial{self.output.suffix}")

    def _check_rate(self):
        """Refuse a rate the file cannot hold, before anything is written."""
        suffix = self.output.suffix.lower()
        high = self.MAX_GIF_FPS if suffix == ".gif" else MAX_FPS
        if suffix in (".gif", ".mp4") and not self.MIN_FPS <= self.fps <= high:
            raise PlaybackError(f"-o {self.output}: a {suffix} file plays {self.MIN_FPS:.4g} to {high:g} frames "
                                f"per second, not --fps {self.fps:g}")

    def __enter__(self):
        if self.folder:
            self.output.mkdir(parents=True, exist_ok=True)
        return self

    def write(self, image):
        import imageio.v2 as imageio

        if self.folder:
            imageio.imwrite(self.output / f"frame_{self._count:04d}.png", image)
        elif self.output.suffix.lower() == ".png":
            if self._count == 0:
                imageio.imwrite(self._temporary, image)
        else:
            if self._writer is None:
                self._writer = self._open(imageio)
            self._writer.append_data(image)
        self._count += 1

    def _open(self, imageio):
        if self.output.suffix.lower() == ".gif":
            return imageio.get_writer(self._temporary, mode="I", duration=1000.0 / self.fps, loop=0)
        return imageio.get_writer(self._temporary, fps=self.fps, codec="libx264", quality=8,
                                  macro_block_size=2, ffmpeg_log_level="error")

    def __exit__(self, kind, value, traceback):
        try:
            if self._writer is not None:
                self._writer.close()
            if kind is None and self._count and not self.folder:
                os.replace(self._temporary, self.output)
        finally:
            if not self.folder:
                self._temporary.unlink(missing_ok=True)
        return False
