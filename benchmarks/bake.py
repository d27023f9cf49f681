"""Bake speed against bare Embree on the same rays, thread scaling, and noise by ray count.

    python benchmarks/bake.py [--file BrainStem.glb] [--time 10] [--rays 256] [--threads 2]

On one posed frame: the whole bake's rays per second (posing, ray set-up, tracing,
projection) with 1 and N threads, and the rays per second of bare embreex occlusion
queries for the very same rays on N threads, measured in the same run (best of
``--repeat``). Then E (EVALUATION.md) against a 4096-ray reference at 64 … 512 rays for
both direction schemes, for one frame and for the mean of ``--frames`` frames (what a
fit, which averages over frames, sees of the noise). Prints one JSON object per result
and writes them to benchmarks/results/bake.json.
"""

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from common import SHARED, context, write_results  # noqa: E402  (benchmarks/ is on sys.path)

from artprt.exporter import load_character
from artprt.exporter.bake import DIRECTION_SCHEMES, BakeSettings, SampleTracer, bake, posed_samples
from artprt.exporter.frames import PoseSample
from artprt.exporter.metrics import transfer_error

TABLE_RAYS = (64, 128, 256, 512)


def speed(character, frame, rays, threads, repeat):
    settings = BakeSettings(rays=rays)
    bake_rate = {}
    for jobs in sorted({1, threads}):
        runs = [bake(character, [frame], settings, jobs=jobs, progress=False) for _ in range(repeat)]
        bake_rate[jobs] = max(r.rays_per_second for r in runs)
    positions, normals = next(posed_samples(character, [frame]))
    tracer = SampleTracer(positions, normals, character.mesh.triangles, settings)
    rays_of_chunks = [tracer.rays(chunk) for chunk in tracer.chunks]
    count = sum(len(origins) for origins, _ in rays_of_chunks)
    bare = []
    with ThreadPoolExecutor(threads) as pool:
        for _ in range(repeat):
            start = time.perf_counter()
            list(pool.map(lambda r: tracer.scene.run(r[0], r[1], query="OCCLUDED"), rays_of_chunks))
            bare.append(count / (time.perf_counter() - start))
    return {
        "name": "bake_speed", "character": character.source.name, "vertices": tracer.vertex_count,
        "frame": f"{frame.clip}@{frame.time:g}s", "rays_per_vertex": rays, "threads": threads,
        "bake_rays_per_second_1_thread": bake_rate[1],
        "bake_rays_per_second": bake_rate[threads],
        "bare_embree_rays_per_second": max(bare),
        "ratio_to_bare_embree": bake_rate[threads] / max(bare),
        "speedup_over_1_thread": bake_rate[threads] / bake_rate[1],
    }


def noise_table(character, frames, threads, reference_rays):
    """E of each scheme and ray count against a reference of another seed and scheme mix."""
    def transfer(rays, directions, seed):
        settings = BakeSettings(rays=rays, directions=directions, seed=seed)
        return bake(character, frames, settings, jobs=threads, progress=False).transfer

    # the reference averages both schemes so that it favours neither
    reference = np.mean([transfer(reference_rays, d, 1000 + i) for i, d in enumerate(DIRECTION_SCHEMES)], axis=0)
    rows = []
    for directions in DIRECTION_SCHEMES:
        for rays in TABLE_RAYS:
            baked = transfer(rays, directions, 0)
            rows.append({"directions": directions, "rays": rays,
                         "E_one_frame": transfer_error(baked[0], reference[0]),
                         "E_mean_of_frames": transfer_error(baked.mean(0), reference.mean(0))})
    return {"name": "bake_noise", "character": character.source.name, "frames": len(frames),
            "reference_rays": f"{reference_rays} per scheme, both schemes averaged", "table": rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=SHARED / "BrainStem.glb")
    parser.add_argument("--clip", help="default: the first clip")
    parser.add_argument("--time", type=float, default=10.0, help="seconds into the clip")
    parser.add_argument("--rays", type=int, default=256)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--frames", type=int, default=4, help="frames for the mean-of-frames column")
    parser.add_argument("--reference-rays", type=int, default=4096)
    args = parser.parse_args()
    character = load_character(args.file)
    clip = args.clip or next(iter(character.clips))
    frames = [PoseSample(clip, args.time + k / 30) for k in range(args.frames)]
    run = context()
    results = []
    with threadpool_limits(limits=1, user_api="blas"):  # as the bake itself runs
        for measure in (lambda: speed(character, frames[0], args.rays, args.threads, args.repeat),
                        lambda: noise_table(character, frames, args.threads, args.reference_rays)):
            result = {**measure(), **run}
            print(json.dumps(result))
            results.append(result)
    write_results("bake", results)


if __name__ == "__main__":
    main()
