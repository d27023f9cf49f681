"""Crowds: N instances of one character per frame, on the CPU path and the GPU path.

    python benchmarks/crowd.py [ASSET.prt ...] [--counts 1 8 32 128] [--frames 100] [--budget-mb X ...] [--cache DIR]

With no assets, exports RobotExpressive and BrainStem as ``benchmarks/runtime.py`` does
(the default 1 MB model, or each ``--budget-mb``). For each asset and each instance count N, every instance on its
own clip (the asset's clips in turn) at its own phase, under its own turn of the ``sky``
preset, placed on a grid (``preview.camera.crowd_layout``):

- CPU path: ``frame`` (sample the poses, ``Character.evaluate``: skin and shade every
  instance) against ``skinning`` (sample, joint matrices, skin), medians over frames
  taken in alternating rounds (``exporter/speed.py``), and their ratio;
- GPU path: ``gpu_cpu`` (sample, ``evaluate_weights`` and the upload of palettes and
  block weights: all the CPU does per frame, timed on its own, since llvmpipe's drawing
  runs on the same cores and would evict its caches) in ms and per instance, and
  frames per second at 1280×720 of the whole frame (CPU work, one instanced draw per
  material, and ``glFinish``, no read-back), with the GL renderer's name;
- draw: the same instanced draw with PRT shading against unshadowed SH shading of the
  skinned normal (the shader without transfer), each ended by ``glFinish``, in
  alternating rounds, and their ratio. Each draw uploads what it shades with first, so
  PRT's includes the block weights (hundreds of KB against a few for the sky): the
  ratio leans against PRT.

Fewer frames are drawn for large N (at least 4), so a run takes minutes. Prints one
JSON object per asset and count and writes benchmarks/results/crowd.json.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from common import context, speed_assets, write_results  # benchmarks/ is on sys.path

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.speed import alternating_timings, median_ms, turning_skies
from artprt.runtime import Character
from artprt.runtime.render import Renderer, create_context
from artprt.preview.camera import Camera, crowd_layout

SIZE = (1280, 720)


class Crowd:
    """N instances of a character on the crowd layout, with a clip time and a light per frame."""

    def __init__(self, character, count, frames):
        self.character, self.count = character, count
        self.layout = crowd_layout(character, count)
        self.times = np.arange(frames + 50) / 30.0  # the crowd's clock, at 30 fps
        self.lights = turning_skies(character.sh_order, count)

    def new_instances(self):
        return self.layout.new_instances(self.character)

    def sample(self, instances, k):
        self.character.sample(instances, self.layout.clips, self.layout.clip_times(self.times[k]))

    def light(self, k):
        return self.lights[k % len(self.lights)]

    def skin(self, instances, k):
        """What a renderer does without artprt: sample, joint matrices, skin (the ratios' denominator)."""
        self.sample(instances, k)
        self.character.joint_matrices(instances)
        self.character.skin(instances)


def cpu_path(crowd, frames):
    character = crowd.character
    shaded, skinned = crowd.new_instances(), crowd.new_instances()

    def frame(k):
        crowd.sample(shaded, k)
        character.evaluate(shaded, crowd.light(k))

    medians = median_ms(alternating_timings({"frame": frame, "skinning": lambda k: crowd.skin(skinned, k)}, frames))
    return {"cpu_frame_ms": medians["frame"], "cpu_skinning_ms": medians["skinning"],
            "cpu_ratio": medians["frame"] / medians["skinning"]}


def gpu_path(crowd, frames, draw_frames, ctx):
    character = crowd.character
    instances = crowd.new_instances()
    renderer = Renderer(character, SIZE, ctx=ctx, instances=crowd.count)
    crowd.sample(instances, 0)
    character.joint_matrices(instances)
    character.skin(instances)
    view = Camera.around(instances.positions, SIZE).view_projection(0.0)

    def cpu(k):
        crowd.sample(instances, k)
        character.evaluate_weights(instances, crowd.light(k))
        renderer.show(instances)

    def whole(k):
        cpu(k)
        renderer.draw(view)
        ctx.finish()

    def draw_prt(k):
        renderer.set_weights(instances.weights)
        renderer.draw(view)
        ctx.finish()

    def draw_unshadowed(k):
        renderer.set_unshadowed(instances.world_lights)
        renderer.draw(view)
        ctx.finish()

    try:  # the CPU's share alone: beside llvmpipe's drawing, which runs on the same cores, it would pay for its cache
        seconds = {**alternating_timings({"cpu": cpu}, frames, warmup=10),
                   **alternating_timings({"whole": whole}, draw_frames, rounds=1, warmup=2)}
        cpu(0)
        draws = alternating_timings({"prt": draw_prt, "unshadowed": draw_unshadowed}, draw_frames, warmup=2, rewarm=1)
    finally:
        renderer.release()
    cpu_ms, whole_ms = (median_ms(seconds)[name] for name in ("cpu", "whole"))
    prt_ms, unshadowed_ms = (median_ms(draws)[name] for name in ("prt", "unshadowed"))
    return {"gpu_cpu_ms": cpu_ms, "gpu_cpu_ms_per_instance": cpu_ms / crowd.count,
            "gpu_fps": 1e3 / whole_ms, "draw_prt_ms": prt_ms,
            "draw_unshadowed_ms": unshadowed_ms, "draw_ratio": prt_ms / unshadowed_ms,
            "gpu_renderer": ctx.info["GL_RENDERER"], "gpu_size": list(SIZE)}


def measure(path, count, frames, ctx):
    character = Character.load(path)
    draw_frames = max(4, frames // max(1, count // 2))  # llvmpipe takes seconds to draw a large crowd
    crowd = Crowd(character, count, frames)
    model = character.model
    return {"name": "crowd", "asset": Path(path).name, "instances": count, "frames": frames,
            "draw_frames": draw_frames, "vertices": character.mesh.vertex_count, "blocks": model.block_count,
            "vertex_components": model.vertex_components,
            **cpu_path(crowd, frames), **gpu_path(crowd, frames, draw_frames, ctx)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("assets", nargs="*", type=Path)
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 8, 32, 128])
    parser.add_argument("--frames", type=int, default=100, help="frames timed on the CPU path (fewer drawn above N = 4)")
    parser.add_argument("--budget-mb", type=float, nargs="+", default=[None],
                        help="export the default characters at these model budgets (default: the default 1 MB)")
    parser.add_argument("--cache", type=Path, help="bake cache for the default exports (default: the user's)")
    args = parser.parse_args()
    ctx = create_context()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        cache = BakeCache(args.cache or default_cache_folder())
        assets = args.assets or [path for budget in args.budget_mb for path in speed_assets(folder, cache, budget)]
        for path in assets:
            for count in args.counts:
                result = {**measure(path, count, args.frames, ctx), **context()}
                print(json.dumps(result), flush=True)
                results.append(result)
    write_results("crowd", results)


if __name__ == "__main__":
    main()
