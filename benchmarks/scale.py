"""Export time by stage and peak memory as the work grows: vertices × training frames.

    python benchmarks/scale.py [--vertices 3600,12000,28000] [--frames 300,3000] [--rays 8]

The character is the sample character made large by the project itself: the same
implicit body polygonised on a finer grid (``build_sample_character(spacing)``), so the
skeleton, skin and clips stay those of the sample. Training frames are half clip frames
(the clips sampled at the frame rate that gives them) and half the export's dynamic
poses. Each point is one default export (joint blocks within 1 MB, no validation, no
cache, 2 threads) in a process of its own, whose peak resident memory is the point's
memory. The bake runs at a low ray count: the fit's cost does not depend on it.

Writes benchmarks/results/scale.json and scale.png (``--name``) (time by stage, and peak memory,
against vertices × frames).
"""

import argparse
import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from common import ROOT, context, write_results  # noqa: E402  (benchmarks/ is on sys.path)

CLIP_SECONDS = 7.0  # the sample's four clips
SAMPLE_VERTICES, SAMPLE_SPACING = 3598, 0.026  # vertices go as 1 / spacing²


def spacing_for(vertices):
    return SAMPLE_SPACING * (SAMPLE_VERTICES / vertices) ** 0.5


def character_file(folder, vertices):
    """The sample character polygonised for about ``vertices`` vertices (built once)."""
    from artprt.samples.sample_character import build_sample_character
    from artprt.format.atomic import write_atomic

    path = Path(folder) / f"sample_{vertices}.glb"
    if not path.exists():
        write_atomic(path, build_sample_character(spacing_for(vertices)))
    return path


def one_point(source, frames, rays, output):
    """One export in this process: its report and this process's peak memory."""
    from artprt.exporter.export import ExportOptions, export

    clip_frames = frames // 2
    options = ExportOptions(rays=rays, fps=clip_frames / CLIP_SECONDS, augment=frames - clip_frames)
    report = export(source, output, options, jobs=2, cache=None, progress=False)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kilobytes on Linux
    return {"vertices": None, "frames": report["training_frames"], "rays": rays, "seconds": report["seconds"],
            "bake_seconds": report["bake_seconds"], "fit_seconds": report["fit_seconds"],
            "fit_over_bake": report["fit_seconds"] / max(report["bake_seconds"], 1e-9),
            "stage_seconds": report["stage_seconds"], "peak_bytes": peak, "model_bytes": report["model_bytes"]}


def measure(folder, vertices, frames, rays):
    """One point, in a process of its own (so its peak memory is its own)."""
    source = character_file(folder, vertices)
    command = [sys.executable, __file__, "--point", str(source), str(frames), str(rays)]
    result = subprocess.run(command, capture_output=True, text=True, check=True)
    point = json.loads(result.stdout.strip().splitlines()[-1])
    from artprt.exporter import load_character

    point["vertices"] = load_character(source).mesh.vertex_count
    return point


def plot(points, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = sorted(points, key=lambda p: p["vertices"] * p["frames"])
    stages = sorted({s for p in points for s in p["stage_seconds"]},
                    key=lambda s: -max(p["stage_seconds"].get(s, 0) for p in points))
    meshes = sorted({p["vertices"] for p in points})
    figure, (times, memory) = plt.subplots(1, 2, figsize=(12, 4.8))
    for colour, stage in enumerate(stages[:8]):  # one colour a stage, one line (frames) per mesh
        for marker, vertices in zip("osD^v", meshes):
            mine = [p for p in points if p["vertices"] == vertices]
            times.plot([p["vertices"] * p["frames"] for p in mine],
                       [max(p["stage_seconds"].get(stage, 0.0), 1e-3) for p in mine], f"{marker}-",
                       color=f"C{colour}", label=stage if vertices == meshes[0] else None)
    times.set(xscale="log", yscale="log", xlabel="vertices × training frames", ylabel="seconds",
              title="export time by stage (" + ", ".join(f"{m} {v:,}" for m, v in zip("○□◇△▽", meshes))
              + " vertices)")
    times.legend(fontsize=8)
    for vertices in meshes:
        mine = [p for p in points if p["vertices"] == vertices]
        memory.plot([p["vertices"] * p["frames"] for p in mine], [p["peak_bytes"] / 2**20 for p in mine], "o-",
                    label=f"{vertices:,} vertices")
    memory.set(xscale="log", xlabel="vertices × training frames", ylabel="peak resident memory (MiB)",
               title="export peak memory")
    memory.set_ylim(bottom=0)
    memory.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vertices", default="3600,12000,28000")
    parser.add_argument("--frames", default="300,3000")
    parser.add_argument("--rays", type=int, default=8)
    parser.add_argument("--name", default="scale", help="of the results: benchmarks/results/NAME.json and .png")
    parser.add_argument("--point", nargs=3, help=argparse.SUPPRESS)  # SOURCE FRAMES RAYS: one export, here
    args = parser.parse_args()
    if args.point:
        source, frames, rays = args.point
        with tempfile.TemporaryDirectory() as folder:
            print(json.dumps(one_point(Path(source), int(frames), int(rays), Path(folder) / "scale.prt")))
        return
    run, results = context(), []
    with tempfile.TemporaryDirectory() as folder:
        for vertices in (int(v) for v in args.vertices.split(",")):
            for frames in (int(f) for f in args.frames.split(",")):
                point = {"name": args.name, **measure(folder, vertices, frames, args.rays), **run}
                print(json.dumps(point), flush=True)
                results.append(point)
    write_results(args.name, results)
    plot(results, ROOT / "benchmarks" / "results" / f"{args.name}.png")


if __name__ == "__main__":
    main()
