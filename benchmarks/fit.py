"""Fit time against bake time for the same frames, and the fit's peak memory against
one float32 copy of the training transfer.

    python benchmarks/fit.py [--file RobotExpressive.glb] [--train CLIPS] [--rays 256]

Bakes the training clips and the export's default dynamic poses (one per clip frame;
no cache, so the bake time is real), then fits each model the export offers: the
default (vertex blocks in joint frames, best E within 1 MB), the same within one mesh's
raw transfer (0.4618 MB), the paper's PCA (8, 22) and the full linear model. The fit
folds the frames into its sums run by run, as an export does (the turn into joint
frames counts as fit time), and its own stages are timed as the export report times
them (joint frames, sums, ridge fits, candidates, build and quantize). Memory is the
tracemalloc peak of the fit alone (numpy reports its buffers to tracemalloc). Prints
one JSON object per model and writes them to benchmarks/results/fit.json.
"""

import argparse
import json
import time
import tracemalloc
from pathlib import Path

from common import SHARED, STANDARD_SPLITS, context, write_results  # noqa: E402  (benchmarks/ is on sys.path)

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.export import (AUGMENT_SEED, ExportOptions, augmented_poses, fitted_model, sample_features,
                                    search_layout)
from artprt.exporter.frames import dynamic_samples, parse_clip_list, select_samples
from artprt.exporter.stages import StageTimes
from artprt.runtime.features import PoseFeatures

MODELS = {"default (1 MB budget)": {}, "one mesh's raw transfer (0.4618 MB budget)": {"budget_mb": 0.4618},
          "paper PCA (8, 22)": {"pca": (8, 22)}, "full linear": {"pca": "none"}}


def measure(character, frames, features, baked, bake_seconds, name, asked):
    options = ExportOptions(**asked)
    layout = search_layout(options.layout, character.rig)  # before the bake in an export: not fit time
    times = StageTimes()
    tracemalloc.start()
    start = time.perf_counter()
    model = fitted_model(character, frames, features, baked.transfer, options, layout, times)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return {
        "name": "fit", "model": name, "character": character.source.name, "frames": len(frames),
        "vertices": character.mesh.vertex_count, "features": features.shape[1],
        "pose_components": model.pose_components, "vertex_components": model.vertex_components,
        **({"blocks": model.blocks} if model.blocks else {}), "model_bytes": model.bytes, "fit_seconds": seconds,
        "bake_seconds": bake_seconds,
        "fit_over_bake": seconds / bake_seconds, "stage_seconds": times.rounded(), "fit_peak_bytes": peak,
        "training_transfer_bytes": baked.transfer.nbytes, "peak_over_training_copy": peak / baked.transfer.nbytes,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=SHARED / "RobotExpressive.glb")
    parser.add_argument("--train", default=STANDARD_SPLITS["RobotExpressive.glb"][0])
    parser.add_argument("--rays", type=int, default=256)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    character = load_character(args.file)
    frames = select_samples(character, parse_clip_list(args.train))
    frames += dynamic_samples(character, frames, augmented_poses(ExportOptions(), len(frames)), AUGMENT_SEED)
    features = sample_features(character, PoseFeatures(character.skeleton, ExportOptions().features), frames)
    baked = bake(character, frames, BakeSettings(rays=args.rays), jobs=args.jobs, progress=False)
    run, results = context(), []
    for name, asked in MODELS.items():
        result = {**measure(character, frames, features, baked, baked.seconds, name, asked), **run}
        print(json.dumps(result))
        results.append(result)
    write_results("fit", results)


if __name__ == "__main__":
    main()
