"""CPU time of one runtime frame against skinning alone, and GPU frames per second.

    python benchmarks/runtime.py [--frames 500] [ASSET.prt ...] [--cache DIR]

With no assets, exports RobotExpressive and BrainStem from ../shared/assets with the
default model budget (1 MB) through the bake cache (a quick 64-ray, 10 fps training
bake: speed depends on the model's sizes, not on its accuracy). For each asset, over the
frames of its longest clip under the turning ``sky`` preset:

- ``frame``: sample the pose, skin, evaluate transfer and shade (``Character.evaluate``);
- ``skinning``: sample the pose and skin (what a renderer does without artprt), and
  ``skin_only`` without the sampling;
- ``gpu``: the GPU path: sample, ``evaluate_weights`` (no vertex work on the CPU),
  upload palette and weights, draw 640×480 and read it back.

``ratio`` is frame ÷ skinning (medians). BLAS runs on one thread (``exporter/speed.py``
says why). Prints one JSON object per asset and writes
benchmarks/results/runtime.json.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from common import context, speed_assets, write_results  # benchmarks/ is on sys.path

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.speed import frame_timings, timings, turning_sky
from artprt.runtime import Character
from artprt.runtime.render import Renderer, create_context


def measure(path, frames, gpu_frames, ctx):
    character = Character.load(path)
    result = frame_timings(character, frames)
    clip = character.clips[result["clip"]]
    times = np.linspace(0.0, clip.duration, gpu_frames + 5)
    lights = turning_sky(character.sh_order)
    instance = character.new_instances()
    renderer = Renderer(character, (640, 480), ctx=ctx)

    def gpu(k):
        clip.sample(times[k], out=instance.poses[0])
        character.evaluate_weights(instance, lights[k % len(lights)])
        renderer.show(instance)
        renderer.render(np.eye(4))

    gpu_s = timings(gpu, gpu_frames, warmup=5)
    renderer.release()
    model = character.model
    return {
        "name": "runtime", "asset": Path(path).name, "vertices": character.mesh.vertex_count,
        "pose_components": model.pose_components, "vertex_components": model.vertex_components,
        **({"blocks": character.metadata["fit"]["blocks"]} if "blocks" in character.metadata.get("fit", {}) else {}),
        **result, "gpu_fps": float(1.0 / np.median(gpu_s)), "gpu_frames": gpu_frames,
        "gpu_renderer": ctx.info["GL_RENDERER"],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("assets", nargs="*", type=Path)
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--gpu-frames", type=int, default=100)
    parser.add_argument("--cache", type=Path, help="bake cache for the default exports (default: the user's)")
    args = parser.parse_args()
    ctx = create_context()
    with tempfile.TemporaryDirectory() as folder:
        assets = args.assets or speed_assets(folder, BakeCache(args.cache or default_cache_folder()))
        results = []
        for path in assets:
            result = {**measure(path, args.frames, args.gpu_frames, ctx), **context()}
            print(json.dumps(result), flush=True)
            results.append(result)
    write_results("runtime", results)


if __name__ == "__main__":
    main()
