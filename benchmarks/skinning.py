"""Median time to sample a pose and skin a character, per frame, on one core.

    python benchmarks/skinning.py [--frames 500] [FILE.glb ...]

Defaults to the sample character and, when ``../shared/assets`` is there, BrainStem.
Prints one JSON object per character and writes them to benchmarks/results/skinning.json.
"""

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the target says
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from common import SHARED, context, write_results  # noqa: E402  (benchmarks/ is on sys.path)

from artprt.exporter import load_character  # noqa: E402
from artprt.samples.sample_character import SAMPLE_PATH  # noqa: E402


def measure(path, frames, warmup=50):
    character = load_character(path)
    clip = max(character.clips.values(), key=lambda c: c.duration)
    rig, pose = character.rig, character.skeleton.rest_pose()
    positions, normals = rig.empty_vertices(), rig.empty_vertices()
    times = np.linspace(0.0, clip.duration, warmup + frames)
    sample_s, total_s = [], []
    for k, t in enumerate(times):
        start = time.perf_counter()
        clip.sample(t, out=pose)
        sampled = time.perf_counter()
        rig.skin(pose, positions, normals)
        end = time.perf_counter()
        if k >= warmup:
            sample_s.append(sampled - start)
            total_s.append(end - start)
    return {
        "name": "skinning",
        "character": Path(path).name,
        "vertices": character.mesh.vertex_count,
        "influences": int(character.mesh.joints.shape[1]),
        "clip": clip.name,
        "frames": frames,
        "median_ms": 1e3 * float(np.median(total_s)),
        "p99_ms": 1e3 * float(np.percentile(total_s, 99)),
        "median_sample_ms": 1e3 * float(np.median(sample_s)),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--frames", type=int, default=500)
    args = parser.parse_args()
    files = args.files or [SAMPLE_PATH] + ([SHARED / "BrainStem.glb"] if SHARED.is_dir() else [])
    run = context()
    results = []
    for path in files:
        result = {**measure(path, args.frames), **run}
        print(json.dumps(result))
        results.append(result)
    write_results("skinning", results)


if __name__ == "__main__":
    main()
