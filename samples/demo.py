"""``artprt demo``: the whole pipeline on the built-in sample character, in minutes.

Writes (or reuses) the sample character, exports it with a quick bake (64 training
rays, held-out crouch at 256), plays the wave clip under a turning sun, and renders
a still that compares ray-traced truth, artprt and unshadowed on a held-out pose. All
bakes go through a cache in the folder, so a second run only fits and renders.
"""

import json
from pathlib import Path

from ..exporter.bake_cache import BakeCache
from ..exporter.export import ExportOptions, export
from ..exporter.frames import parse_clip_list
from ..format.atomic import write_atomic
from .playback import PlaybackOptions, play
from .sample_character import write_sample_character

TRAIN, VALIDATE = "walk,wave,crouch@0%:50%", "crouch@50%:100%"
HELD_OUT_TIME = 1.5  # seconds into crouch: three quarters of the way, never trained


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
             "video": folder / "wave.mp4", "still": folder / "compare.png"}
    write_atomic(files["report"], (json.dumps(report, indent=2) + "\n").encode())
    play(source, asset, files["video"],
         PlaybackOptions(clip="wave", light="sky", rotate_light=True, progress=progress))
    play(source, asset, files["still"],
         PlaybackOptions(clip="crouch", light="sky", compare=True, times=(HELD_OUT_TIME,), size=(480, 480),
                         jobs=jobs, cache=cache, progress=progress))
    return {"files": {name: str(path) for name, path in files.items()}, "export": report}
