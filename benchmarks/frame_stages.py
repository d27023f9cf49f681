"""Where a runtime frame's time goes beyond skinning: its public stages, timed inside the frame.

    python benchmarks/frame_stages.py [ASSET.prt ...] [--budget-mb 1 0.2] [--instances 1] [--cache DIR] [--frames 500]

The instances are ``benchmarks/crowd.py``'s crowd (one, or ``--instances``), each on its
own clip and phase under its own turn of the sky. Each stage is the frame cut short
after one more public stage of ``Character`` (so it
pays the cache misses the stage causes in the ones before it, as the whole frame
does); the increments add up to ``Character.evaluate``:

- ``skinning``: sample the poses, joint matrices and skin (the ratio's denominator);
- ``sample``: the poses alone;
- ``checks``: plus the checks of the instances, their poses and placements;
- ``joint_matrices``: plus the global matrices, palette and character frames;
- ``features``: plus the pose features;
- ``lights``: plus the lights turned into the model's frames;
- ``weights``: plus pose and light folded into the block weights (``evaluate_weights``:
  all the GPU path does on the CPU);
- ``skin``: plus skinning;
- ``frame``: plus the radiance, the whole ``evaluate``.

With no assets, times the assets ``benchmarks/runtime.py`` does (RobotExpressive and
BrainStem, default options) at each ``--budget-mb`` (1, the default budget, unless
told): a smaller model shows what is left when the model's numbers shrink. Rounds
alternate the stages (``exporter/speed.py``). Prints one JSON object per asset
(milliseconds per frame, medians) and writes benchmarks/results/frame_stages.json.
"""

import argparse
import json
import tempfile
from pathlib import Path

from common import context, speed_assets, write_results  # benchmarks/ is on sys.path
from crowd import Crowd

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.speed import alternating_timings, median_ms
from artprt.runtime import Character


def stage_steps(character, frames, count=1):
    """The frame's stages on ``count`` instances of ``benchmarks/crowd.py``'s crowd, each a
    function of the frame number (0 … frames + 49)."""
    crowd = Crowd(character, count, frames)
    shaded, skinned = crowd.new_instances(), crowd.new_instances()
    steps = [("sample", lambda k: crowd.sample(shaded, k)),
             ("checks", lambda k: shaded.check(character)),
             ("joint_matrices", lambda k: character.joint_matrices(shaded)),
             ("features", lambda k: character.pose_features(shaded)),
             ("lights", lambda k: character.light(shaded, crowd.light(k))),
             ("weights", lambda k: character.block_weights(shaded)),
             ("skin", lambda k: character.skin(shaded)),
             ("frame", lambda k: character.shade(shaded))]

    def cut_after(last):
        def run(k):
            for _, step in steps[:last + 1]:
                step(k)
        return run

    return {"skinning": lambda k: crowd.skin(skinned, k), **{name: cut_after(i) for i, (name, _) in enumerate(steps)}}


def measure(path, frames, count=1, rounds=10):
    character = Character.load(path)
    seconds = alternating_timings(stage_steps(character, frames, count), frames, rounds)
    medians = median_ms(seconds)
    names = list(medians)[1:]  # the cumulative stages, after skinning
    return {"name": "frame_stages", "asset": Path(path).name, "instances": count, "frames": len(seconds["frame"]),
            "stages_ms": medians,
            "increments_ms": {b: medians[b] - medians[a] for a, b in zip(names, names[1:])},
            "ratio": medians["frame"] / medians["skinning"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("assets", nargs="*", type=Path)
    parser.add_argument("--budget-mb", type=float, nargs="+", default=[1.0])
    parser.add_argument("--cache", type=Path, help="bake cache for the default exports (default: the user's)")
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--instances", type=int, default=1, help="evaluate this many instances per frame")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        cache = BakeCache(args.cache or default_cache_folder())
        assets = args.assets or [path for budget in args.budget_mb for path in speed_assets(folder, cache, budget)]
        for path in assets:
            result = {**measure(path, args.frames, args.instances), **context()}
            print(json.dumps(result), flush=True)
            results.append(result)
    write_results("frame_stages", results)


if __name__ == "__main__":
    main()
