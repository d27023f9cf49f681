"""Where a runtime frame's time goes beyond skinning: its stages, timed inside the frame.

    python benchmarks/frame_stages.py [ASSET.prt ...] [--budget-mb 1 0.2] [--cache DIR] [--frames 500]

Each stage is the frame cut short after one more step (so it pays the cache misses the
step causes in the steps before it, as the whole frame does); the increments add up
to ``Character.evaluate``. The stages follow ``evaluate`` step by step, through the
character's internals, so this script changes with it:

- ``skinning``: sample the pose and skin (the ratio's denominator);
- ``checks``: plus the pose, frame and light checks and the character frame;
- ``features``: plus the pose features;
- ``lights``: plus the light turned into the model's frames;
- ``weights``: plus pose and light folded into the block weights;
- ``radiance``: plus the basis product and the gather into the frame;
- ``frame``: the whole ``evaluate`` (plus the weights copy and the albedo).

With no assets, times the assets ``benchmarks/runtime.py`` does (RobotExpressive and
BrainStem, default options) at each ``--budget-mb`` (1, the default budget, unless
told): a smaller model shows what is left when the model's numbers shrink. Rounds
alternate the stages, as ``exporter/speed.py`` does. Prints one JSON object per asset
(milliseconds, medians) and writes benchmarks/results/frame_stages.json.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from common import context, speed_assets, write_results  # benchmarks/ is on sys.path

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.speed import timings, turning_sky
from artprt.runtime import Character


def stage_steps(character, frames):
    """The frame's stages, each a function of the frame number (0 … frames + 49)."""
    clip = max(character.clips.values(), key=lambda c: c.duration)
    times = np.linspace(0.0, clip.duration, frames + 50)
    lights = turning_sky(character.sh_order)
    pose, frame = character.rest_pose(), character.new_frame()
    positions, normals = character.rig.empty_vertices(), character.rig.empty_vertices()
    model = character.model

    def skinning(k):
        clip.sample(times[k], out=pose)
        character.rig.pose(pose, positions, normals)

    def checks(k):
        clip.sample(times[k], out=pose)
        character._check_frame(frame)
        character.check_pose(pose)
        character._set_world_lighting(lights[k % len(lights)])
        character.rig.pose(pose, frame.positions, frame.normals, out_frame=frame.character_frame)

    def features(k):
        checks(k)
        return character.pose_features(pose)

    def lights_(k):
        return features(k), character._lighting(frame)

    def weights(k):
        model.lighting_weights(*lights_(k))

    def radiance(k):
        model.irradiance(*lights_(k), out=frame.radiance)

    def full(k):
        clip.sample(times[k], out=pose)
        character.evaluate(pose, lights[k % len(lights)], out=frame)

    return {"skinning": skinning, "checks": checks, "features": features, "lights": lights_, "weights": weights,
            "radiance": radiance, "frame": full}


def measure(path, frames, rounds=10):
    character = Character.load(path)
    steps = stage_steps(character, frames)
    run = max(frames // rounds, 1)
    seconds = {name: [timings(step, run, warmup=50)] for name, step in steps.items()}
    for first in range(45 + run, 45 + run * rounds, run):  # as exporter/speed.py's rounds
        for name, step in steps.items():
            seconds[name].append(timings(step, run, warmup=5, first=first))
    medians = {name: 1e3 * float(np.median(np.concatenate(s))) for name, s in seconds.items()}
    names = list(medians)
    return {"name": "frame_stages", "asset": Path(path).name, "frames": run * rounds, "stages_ms": medians,
            "increments_ms": {b: medians[b] - medians[a] for a, b in zip(names, names[1:])},
            "ratio": medians["frame"] / medians["skinning"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("assets", nargs="*", type=Path)
    parser.add_argument("--budget-mb", type=float, nargs="+", default=[1.0])
    parser.add_argument("--cache", type=Path, help="bake cache for the default exports (default: the user's)")
    parser.add_argument("--frames", type=int, default=500)
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        cache = BakeCache(args.cache or default_cache_folder())
        assets = args.assets or [path for budget in args.budget_mb for path in speed_assets(folder, cache, budget)]
        for path in assets:
            result = {**measure(path, args.frames), **context()}
            print(json.dumps(result), flush=True)
            results.append(result)
    write_results("frame_stages", results)


if __name__ == "__main__":
    main()
