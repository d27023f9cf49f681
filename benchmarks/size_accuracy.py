"""Held-out E against model bytes: the size–accuracy curve of each character.

    python benchmarks/size_accuracy.py [NAME.glb ...] [--cache DIR] [--max-frames 100] [--jobs 2]

For each character of ../shared/assets (default: RobotExpressive, Fox and BrainStem,
standard splits of ATTRIBUTION.md) this exports the default asset (``artprt export``
with no model options: artprt's point) through the bake cache, then scores on the same
held-out frames (at most ``--max-frames``, evenly spread) against 1024-ray truth:

- the paper's reduction (PCA over pose features, one global vertex basis) over a grid
  of a′ × v′ × quantization, every point and its lower envelope;
- the paper's own points in float32: the full linear model, PCA (8, 22) and (15, 500);
- vertex blocks in joint frames (``exporter/blocks.py``, artprt's default layout), trained
  as the default is (the clips and one dynamic pose per clip frame), over a′ × block size
  × R × K, stored int8, every point and its lower envelope;
- vertex blocks in the character frame (the layout before), trained on the clips;
- the mean transfer, as the line a model must stay under.

Prints one JSON object per character, and writes benchmarks/results/size_accuracy.json
and size_accuracy.png (one panel per character, with one mesh's raw transfer marked).
"""

import argparse
import json
import tempfile
from itertools import chain
from pathlib import Path

import numpy as np

from common import ROOT, SHARED, STANDARD_SPLITS, context, default_export, write_results  # benchmarks/ is on sys.path

from artprt.exporter.bake import bake
from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.baselines import Model
from artprt.exporter.blocks import (BLOCK_ENCODINGS, JOINT_BLOCK_SIZES, BlockSpectra, block_model, block_rows,
                                    joint_block_rows)
from artprt.exporter.evaluate import EvaluateOptions, Evaluation
from artprt.exporter.export import AUGMENT_SEED, ExportOptions, augmented_poses, sample_features
from artprt.exporter.fit import ENCODING_CHOICES, Fits, FitSums, LinearTransferFit, reduce_vertices, vertex_spectrum
from artprt.exporter.frames import dynamic_samples
from artprt.exporter.joint_frames import in_joint_frames, to_joint_frames

POSE_GRID = (4, 8, 16, 32)
VERTEX_GRID = (4, 8, 16, 22, 32, 64, 128, 256)
PAPER_POINTS = ("linear", "pca_8_22", "pca_15_500")
BLOCK_GRID = {"pose_components": (32, 64), "block_size": (256, 512), "block_pose_components": (8, 12, 16, 20),
              "vertex_components": (8, 12, 16, 24, 32)}
JOINT_BLOCK_GRID = {**BLOCK_GRID, "block_size": JOINT_BLOCK_SIZES}
BLOCK_CHOICE = BLOCK_ENCODINGS[-1]  # int8 throughout: the smallest, and within 1 % of float16 (exporter/blocks.py)


def encoding_label(choice):
    basis, coefficients = choice["vertex_basis"], choice["coefficients"]
    return basis if basis == coefficients else f"{basis} basis, {coefficients} coefficients"


def paper_sweep(run, truth):
    """Every a′ × v′ × quantization point of the paper's reduction, scored on held-out frames."""
    points = []
    for a in (a for a in POSE_GRID if a <= run.sums.components):
        fit = LinearTransferFit(pose_components=a).fit(run.sums)
        spectrum = vertex_spectrum(fit)
        models = {}
        for k in (k for k in VERTEX_GRID if k <= len(spectrum[1])):
            for choice in ENCODING_CHOICES:
                reduced = reduce_vertices(fit, k, choice, spectrum, clamped=False)  # the paper's, as its points
                models[(a, k, encoding_label(choice))] = (Model(reduced.runtime_model()), reduced.bytes)
        scores = run.score("held_out", truth, {key: model for key, (model, _) in models.items()})
        points += [{"pose_components": a, "vertex_components": k, "encoding": label, "model_bytes": size,
                    "held_out_error": scores.summary((a, k, label))["error"]}
                   for (a, k, label), (_, size) in models.items()]
    return points


def block_sweep(run, truth, fits, grid, partition, choice):
    """Every point of ``grid`` of vertex blocks from ``fits``, cut by ``partition(rig,
    size)`` (rows, and frames or None), stored as ``choice``, scored on held-out frames."""
    points = []
    for a in sorted({min(a, fits.sums.components) for a in grid["pose_components"]}):
        fit = fits(a)
        for size in grid["block_size"]:
            rows, frames = partition(run.character.rig, size)
            spectra = BlockSpectra(fit, rows, size, max(grid["block_pose_components"]), frames)
            models = {(r, k): block_model(spectra, r, k, choice)
                      for r in grid["block_pose_components"] for k in grid["vertex_components"]}
            scores = run.score("held_out", truth, {key: Model(m.runtime_model()) for key, m in models.items()})
            points += [{"pose_components": a, "block_size": size, "block_pose_components": r,
                        "vertex_components": k, "encoding": "I8", "model_bytes": model.bytes,
                        "held_out_error": scores.summary((r, k))["error"]}
                       for (r, k), model in models.items()]
    return points


def joint_frame_fits(run):
    """The fits of the default design: the training clips and one dynamic pose per clip
    frame (seeded as the export does), in joint frames."""
    count = augmented_poses(ExportOptions(), len(run.train_frames))
    augmented = dynamic_samples(run.character, run.train_frames, count, AUGMENT_SEED)
    o = run.options
    extra = bake(run.character, augmented, run.train_settings, jobs=o.jobs, cache=o.cache, progress=o.progress)
    frames = run.train_frames + augmented
    sums = FitSums(np.vstack([run.train_features, sample_features(run.character, run.features, augmented)]),
                   [f.clip for f in frames], run.training.transfer.shape[1], run.order)
    for index, transfer in enumerate(in_joint_frames(run.character, frames, chain(run.training.transfer, extra.transfer))):
        sums.add(index, transfer)
    return Fits(sums, folds=o.folds)


def lower_envelope(points):
    """The points no smaller point beats: the curve."""
    front, best = [], np.inf
    for point in sorted(points, key=lambda p: (p["model_bytes"], p["held_out_error"])):
        if point["held_out_error"] < best:
            front.append(point)
            best = point["held_out_error"]
    return front


def measure(name, asset, options):
    run = Evaluation(SHARED / name, asset, options)
    run.train()
    truth = run.truth("held_out")
    scores = run.score("held_out", truth)
    points = paper_sweep(run, truth)
    blocks = block_sweep(run, truth, run.fits, BLOCK_GRID, lambda rig, size: (block_rows(rig.mesh, size), None),
                         BLOCK_CHOICE)
    joint_truth = to_joint_frames(run.character, run.sample_sets["held_out"], truth, np.empty_like(truth))  # E is the same there
    joints = block_sweep(run, joint_truth, joint_frame_fits(run), JOINT_BLOCK_GRID, joint_block_rows,
                         BLOCK_CHOICE)

    def point(method_name):
        method, row = run.methods[method_name], scores.summary(method_name)
        a, v = method.components
        return {"pose_components": a, "vertex_components": v, "model_bytes": int(method.model_bytes),
                "held_out_error": row["error"]}

    return {
        "name": "size_accuracy", "character": name, "asset": Path(asset).name,
        "vertices": run.runtime.mesh.vertex_count, "held_out_frames": len(run.sample_sets["held_out"]),
        "ground_truth_rays": options.gt_rays, "mesh_transfer_bytes": run.runtime.mesh.vertex_count * run.order ** 2 * 4,
        "mean_transfer_error": scores.summary("mean")["error"],
        "artprt": point("artprt"), "paper": {n: point(n) for n in PAPER_POINTS},
        "paper_envelope": lower_envelope(points), "paper_sweep": points,
        "blocks_envelope": lower_envelope(blocks), "blocks_sweep": blocks,
        "joint_blocks_envelope": lower_envelope(joints), "joint_blocks_sweep": joints,
    }


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.2), squeeze=False)
    for ax, result in zip(axes[0], results):
        sweep, envelope = result["paper_sweep"], result["paper_envelope"]
        ax.scatter([p["model_bytes"] for p in sweep], [p["held_out_error"] for p in sweep], s=8, color="#bbbbbb",
                   label="paper's reduction: a′ × v′ × quantization")
        ax.plot([p["model_bytes"] for p in envelope], [p["held_out_error"] for p in envelope], color="#5a5a9e",
                label="its lower envelope")
        markers = {"linear": ("s", "full linear"), "pca_8_22": ("D", "PCA (8, 22)"), "pca_15_500": ("^", "PCA (15, 500)")}
        for key, (marker, label) in markers.items():
            p = result["paper"][key]
            ax.scatter(p["model_bytes"], p["held_out_error"], marker=marker, s=50, color="#c0504d", zorder=3,
                       label=f"paper {label}")
        blocks = result["blocks_envelope"]
        ax.plot([p["model_bytes"] for p in blocks], [p["held_out_error"] for p in blocks], color="#d9a441",
                marker="o", markersize=3, label="vertex blocks, character frame: lower envelope")
        joints = result["joint_blocks_envelope"]
        ax.scatter([p["model_bytes"] for p in result["joint_blocks_sweep"]],
                   [p["held_out_error"] for p in result["joint_blocks_sweep"]], s=8, color="#a8d5ba",
                   label="vertex blocks in joint frames: a′ × S × R × K, int8")
        ax.plot([p["model_bytes"] for p in joints], [p["held_out_error"] for p in joints], color="#2e8b57",
                marker="o", markersize=3, label="their lower envelope")
        p = result["artprt"]
        ax.scatter(p["model_bytes"], p["held_out_error"], marker="*", s=160, color="#2e8b57", zorder=4,
                   label="artprt default")
        ax.axhline(result["mean_transfer_error"], color="#6b8fb8", linestyle="--", linewidth=1, label="mean transfer")
        ax.axvline(result["mesh_transfer_bytes"], color="k", linestyle=":", linewidth=1, label="one mesh's raw transfer")
        ax.set(xscale="log", xlabel="model bytes", ylabel="held-out E", ylim=(0, None),
               title=f"{result['character']} ({result['held_out_frames']} held-out frames)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, fontsize=8, frameon=False)
    figure.savefig(path, dpi=110, bbox_inches="tight")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("characters", nargs="*", default=list(STANDARD_SPLITS), help="file names in ../shared/assets")
    parser.add_argument("--cache", type=Path, help="bake cache (default: the user's)")
    parser.add_argument("--max-frames", type=int, default=100, help="held-out frames scored, evenly spread")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    cache = BakeCache(args.cache or default_cache_folder())
    options = EvaluateOptions(baselines=("mean",) + PAPER_POINTS, max_frames=args.max_frames, jobs=args.jobs,
                              cache=cache)
    results = []
    with tempfile.TemporaryDirectory() as folder:
        for name in args.characters:
            asset = Path(folder) / name.replace(".glb", ".prt")
            default_export(SHARED / name, *STANDARD_SPLITS[name], asset, cache, args.jobs)
            result = {**measure(name, asset, options), **context()}
            print(json.dumps({k: v for k, v in result.items() if not k.endswith("_sweep")}), flush=True)
            results.append(result)
    write_results("size_accuracy", results)
    plot(results, ROOT / "benchmarks" / "results" / "size_accuracy.png")


if __name__ == "__main__":
    main()
