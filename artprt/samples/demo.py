"""``artprt demo``: the whole pipeline on the built-in sample character, in a minute or two.

Writes (or reuses) the sample character, exports it with a quick bake (64 training
rays, held-out crouch at 256), plays the wave clip under a turning sun, and renders
a still that compares ray-traced truth, artprt and unshadowed on a held-out pose, with
a caption of how far each is from the truth (``still_figures``). The light is the
``sun`` preset, a sun high and a little behind the character, so the camera in front
sees the side the body shades; with the sky's sun in front of it the three pictures look
alike and only the error maps tell them apart. All bakes go through a cache in the
folder, so a second run only fits and renders.
"""

import json
from pathlib import Path

from ..exporter.bake_cache import BakeCache
from ..exporter.export import ExportOptions, export
from ..exporter.frames import parse_clip_list
from ..format.atomic import write_atomic
from .playback import PlaybackOptions, play
from .sample_character import write_sample_character
from .still_figures import still_figures

TRAIN, VALIDATE = "walk,wave,reach,crouch@0%:50%", "crouch@50%:100%"
HELD_OUT_TIME = 1.0  # seconds into crouch: the bottom of the squat, arms round the knees, never trained
LIGHT = "sun"
STILL_SIZE = (480, 480)


def demo(folder, jobs=1, progress=True):
    """Run the demo into ``folder``; returns ``{"files": {...}, "export": report}``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cache = BakeCache(folder / "cache")
    source = folder / "sample.glb"
    if not source.exists():
        write_sample_character(source)
    asset = folder / "sample.prt"
    options = ExportOptions(train=parse_clip_list(TRAIN), validate=parse_clip_list(VALIDATE),
                            rays=64, validate_rays=256)
    report = export(source, asset, options, jobs=jobs, cache=cache, progress=progress)
    files = {"glTF": source, "asset": asset, "report": folder / "export.json",
             "video": folder / "wave.mp4", "still": folder / "compare.png", "figures": folder / "still.json"}
    write_atomic(files["report"], (json.dumps(report, indent=2) + "\n").encode())
    play(source, asset, files["video"],
         PlaybackOptions(clip="wave", light=LIGHT, rotate_light=True, progress=progress))
    play(source, asset, files["still"],
         PlaybackOptions(clip="crouch", light=LIGHT, compare=True, times=(HELD_OUT_TIME,), size=STILL_SIZE,
                         jobs=jobs, cache=cache, progress=progress))
    figures = still_figures(source, asset, "crouch", HELD_OUT_TIME, LIGHT, cache=cache, jobs=jobs, size=STILL_SIZE)
    write_atomic(files["figures"], (json.dumps(figures, indent=2) + "\n").encode())
    add_caption(files["still"], caption(figures))
    return {"files": {name: str(path) for name, path in files.items()}, "export": report, "still": figures}


def caption(figures):
    """The still's caption, two lines: what it shows and how far each picture is from the truth."""
    return [f"Held-out crouch at {figures['time']:g} s under the {figures['light']} light; ground truth traced with "
            f"{figures['truth_rays']} rays per vertex.",
            f"E against the truth: artprt {figures['artprt_error']:.3f}, unshadowed {figures['unshadowed_error']:.3f}.  "
            f"Mean luminance difference over the body, of its mean: artprt {figures['artprt_difference']:.2f}, "
            f"unshadowed {figures['unshadowed_difference']:.2f}."]


def add_caption(path, lines):
    """Write ``lines`` of text in a strip under the image at ``path`` (replacing the file)."""
    from io import BytesIO

    import numpy as np
    from PIL import Image, ImageDraw, ImageFont

    image = np.asarray(Image.open(path).convert("RGB"))
    line_height = max(16, image.shape[0] // 36)
    font = ImageFont.load_default(size=int(line_height * 0.75))
    strip = Image.new("RGB", (image.shape[1], line_height * len(lines) + line_height // 2), (20, 20, 26))
    draw = ImageDraw.Draw(strip)
    for row, text in enumerate(lines):
        draw.text((8, line_height // 4 + row * line_height), text, fill=(235, 235, 235), font=font)
    out = BytesIO()
    Image.fromarray(np.vstack([image, np.asarray(strip)])).save(out, format="PNG")
    write_atomic(path, out.getvalue())
