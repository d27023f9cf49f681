"""How low a linear model of the pose features goes on held-out clips: the floor under
issue 21's "within one mesh" bound.

    python benchmarks/linear_floor.py [NAME.glb ...] [--cache DIR] [--jobs 2]

For each character (default RobotExpressive and Fox) on its standard split, in joint
frames (the default's), the full linear model's held-out E at every λ of the export's
grid (none of them chosen by cross-validation: the curve shows the best λ for the
held-out clips themselves), trained:

- ``default``: as the export trains, on the clips and its dynamic poses (one per clip frame);
- ``clips``: on the clips alone;
- ``dynamic weighted 0.1``: the dynamic poses weigh a tenth of a clip frame in the sums;
- ``chained features``: each joint's rotation composed with its parent's added to the
  features (features that see two joints at once), trained as the default;
- ``joints within H bones``: each joint frame's vertices fitted on the features of the
  joints at most H bones from its joint (per-vertex joint locality), as the default;
- ``oracle``: as the default, with the held-out frames themselves (their 1024-ray truth)
  added to the training: what the default's fit would reach had it seen those poses.

Beside them, the exported default (1 MB) and the export within one mesh's raw transfer,
as ``artprt export --budget-mb`` makes them, with their validation E, and the ratio of
the second to the ``default`` curve's best. λ is in units of the mean feature variance,
as the export's. The training bake is cached
(``exporter/bake_cache.py``); prints one JSON object per character, writes
benchmarks/results/linear_floor.json and linear_floor.png.
"""

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from common import ROOT, SHARED, STANDARD_SPLITS, context, write_results  # benchmarks/ is on sys.path

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.export import AUGMENT_SEED, ExportOptions, augmented_poses, export, sample_features
from artprt.exporter.fit import RIDGE_GRID
from artprt.exporter.frames import dynamic_samples, parse_clip_list, pose_of, select_samples
from artprt.exporter.joint_frames import frame_entries, to_joint_frames
from artprt.exporter.metrics import coefficient_weights
from artprt.runtime.features import PoseFeatures
from artprt.runtime.transforms import quat_multiply, quat_to_matrix

DYNAMIC_WEIGHT = 0.1
LOCAL_HOPS = (1, 2, 3, 4, 6)
TARGET, TARGET_CHARACTER = 0.07, "RobotExpressive"  # issue 21: held-out E within one mesh's raw transfer


def baked(character, frames, rays, cache, jobs):
    """Joint-frame transfer ``(N, V·n²)`` float32 of ``frames``, each coefficient scaled
    by the square root of its band weight, so a squared norm is E's numerator."""
    transfer = bake(character, frames, BakeSettings(rays=rays), jobs=jobs, cache=cache).transfer
    to_joint_frames(character, frames, transfer, transfer)
    transfer *= np.sqrt(coefficient_weights(transfer.shape[2])).astype(np.float32)
    return transfer.reshape(len(frames), -1)


def chained_features(character, features, frames):
    """Each skin joint's rotation composed with its parent's, relative to the same
    composition at rest, as matrix features ``(N, 9·J′)``, for the J′ joints whose parent
    is a joint other than the root (for the others it would repeat their own features)."""
    skeleton, pose = character.skeleton, character.skeleton.rest_pose()
    parents = skeleton.parents[features.joints]
    chained = (parents >= 0) & (parents != skeleton.root_joint)
    joints, parents = features.joints[chained], parents[chained]

    def composed(rotation):
        return quat_multiply(rotation[..., parents, :], rotation[..., joints, :])

    rest_inverse = composed(skeleton.rest.rotation) * (-1.0, -1.0, -1.0, 1.0)
    rotations = np.stack([pose_of(character, frame, pose).rotation.copy() for frame in frames])  # one pose, reused
    relative = quat_to_matrix(quat_multiply(rest_inverse, composed(rotations)))
    return (relative - np.eye(3)).reshape(len(frames), -1)


def ridge_squares(features, transfer, held_features, held_transfer, weights=None):
    """Held-out squared error at every λ of RIDGE_GRID of the ridge regression of ``transfer``
    on ``features``, each training frame weighing ``weights`` (default: alike), in closed
    form with one eigendecomposition for the grid. The exporter's fit has no frame weights."""
    weights = np.ones(len(features)) if weights is None else weights
    weights = weights / weights.sum()
    mean_features, mean_transfer = weights @ features, weights @ transfer
    centred = features - mean_features
    weighted = centred * weights[:, None]
    scale = max(float(np.sum(weights @ centred ** 2)) / features.shape[1], 1e-12)
    variances, axes = np.linalg.eigh(weighted.T @ centred)
    projected = axes.T @ (weighted.T @ (transfer - mean_transfer))
    held, residual = (held_features - mean_features) @ axes, held_transfer - mean_transfer
    return np.array([np.sum(((held / (variances + ridge * scale)) @ projected - residual) ** 2)
                     for ridge in RIDGE_GRID])


def local_squares(character, features, x, transfer, x_held, held_transfer, hops):
    """:func:`ridge_squares` summed over the vertices of each joint frame, each fitted on
    the features of the joints at most ``hops`` bones from its own: per-vertex joint
    locality (λ in units of those features' mean variance)."""
    entries = frame_entries(character.rig)
    nodes, parents = character.rig.mesh.palette_nodes, character.skeleton.parents
    width = features.count // len(features.joints)  # features per joint
    column = {int(joint): width * k for k, joint in enumerate(features.joints)}
    coefficients = transfer.shape[1] // character.mesh.vertex_count
    total = np.zeros(len(RIDGE_GRID))
    for entry in np.unique(entries):
        near = {int(nodes[entry])}
        for _ in range(hops):
            near |= {int(parents[n]) for n in near if parents[n] >= 0} | {
                j for j, p in enumerate(parents) if int(p) in near}
        columns = np.array(sorted(column[j] + k for j in near if j in column for k in range(width)), dtype=np.int64)
        rows = (np.flatnonzero(entries == entry)[:, None] * coefficients + np.arange(coefficients)).ravel()
        if len(columns) == 0:  # no joint near enough: the mean
            total += np.sum((held_transfer[:, rows] - transfer[:, rows].mean(axis=0)) ** 2)
            continue
        total += ridge_squares(x[:, columns], transfer[:, rows], x_held[:, columns], held_transfer[:, rows])
    return total


def exported_error(source, train, held, budget_mb, cache, jobs):
    """``artprt export`` within ``budget_mb`` on the split: its model bytes and validation E."""
    with tempfile.TemporaryDirectory() as folder:
        options = ExportOptions(train=parse_clip_list(train), validate=parse_clip_list(held), budget_mb=budget_mb)
        report = export(source, Path(folder) / "model.prt", options, jobs=jobs, cache=cache)
    return {"budget_mb": budget_mb, "model_bytes": report["model_bytes"], "held_out_error": report["validation_error"]}


def measure(name, cache, jobs):
    source = SHARED / name
    train, held = STANDARD_SPLITS[name]
    character = load_character(source)
    default = ExportOptions()  # the training the export gives, rays and made poses alike
    clips = select_samples(character, parse_clip_list(train), default.fps)
    frames = clips + dynamic_samples(character, clips, augmented_poses(default, len(clips)), AUGMENT_SEED)
    held_frames = select_samples(character, parse_clip_list(held), default.fps)
    transfer = baked(character, frames, default.rays, cache, jobs)
    held_transfer = baked(character, held_frames, default.validate_rays, cache, jobs)
    features = PoseFeatures(character.skeleton, "matrix")
    x, x_held = sample_features(character, features, frames), sample_features(character, features, held_frames)
    chained = np.hstack([x, chained_features(character, features, frames)])
    chained_held = np.hstack([x_held, chained_features(character, features, held_frames)])
    clip = np.arange(len(frames)) < len(clips)
    variants = {
        "default": (x, transfer, x_held, None),
        "clips": (x[clip], transfer[clip], x_held, None),
        f"dynamic weighted {DYNAMIC_WEIGHT:g}": (x, transfer, x_held, np.where(clip, 1.0, DYNAMIC_WEIGHT)),
        "chained features": (chained, transfer, chained_held, None),
        "oracle": (np.vstack([x, x_held]), np.vstack([transfer, held_transfer]), x_held, None),
    }
    squares = {label: ridge_squares(f, t, h, held_transfer, w) for label, (f, t, h, w) in variants.items()}
    for hops in LOCAL_HOPS:
        label = f"joints within {hops} bone{'s' if hops > 1 else ''}"
        squares[label] = local_squares(character, features, x, transfer, x_held, held_transfer, hops)
    energy = float(np.sum(held_transfer.astype(np.float64) ** 2))
    curves = {label: np.sqrt(s / energy).tolist() for label, s in squares.items()}
    best = {label: min(curve) for label, curve in curves.items()}
    mesh_mb = transfer.shape[1] * 4 / 1e6  # one mesh's raw transfer, float32
    exported = [exported_error(source, train, held, budget, cache, jobs) for budget in (1.0, mesh_mb)]
    return {"name": "linear_floor", "character": name, "vertices": character.mesh.vertex_count,
            "training_frames": len(frames), "clip_frames": len(clips), "held_out_frames": len(held_frames),
            "features": x.shape[1], "ridges": RIDGE_GRID.tolist(), "curves": curves, "best": best, "exported": exported,
            # the proposed bound: the reduction's loss, against the full linear model on the same frames
            "within_mesh_over_full_linear": exported[1]["held_out_error"] / best["default"]}


def plot(results, path):
    """One panel per character: each variant's E over λ, the exports and the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(results), figsize=(6 * len(results), 4.2), squeeze=False)
    for ax, result in zip(axes[0], results):
        for label, curve in result["curves"].items():
            local = label.startswith("joints within")
            ax.plot(result["ridges"], curve, marker="" if local else "o", markersize=3, label=f"full linear, {label}",
                    linestyle="--" if label == "oracle" else "-", linewidth=0.8 if local else 1.5)
        for point, style in zip(result["exported"], ("-.", (0, (5, 1)))):
            ax.axhline(point["held_out_error"], color="#444444", linestyle=style, linewidth=1,
                       label=f"artprt export, {point['model_bytes'] / 1e3:.0f} KB")
        if Path(result["character"]).stem == TARGET_CHARACTER:
            ax.axhline(TARGET, color="k", linestyle=":", linewidth=1, label=f"issue 21's {TARGET:g} within one mesh")
        top = 1.5 * max(max(result["best"].values()), *(p["held_out_error"] for p in result["exported"]))
        ax.set(xscale="log", xlabel="λ (× mean feature variance)", ylabel="held-out E", ylim=(0, top),
               title=f"{Path(result['character']).stem} ({result['held_out_frames']} held-out frames)")
        handles, labels = ax.get_legend_handles_labels()
        lines = len(result["curves"])  # the curves' legend is the figure's; the lines' the panel's
        ax.legend(handles[lines:], labels[lines:], fontsize=7)
    handles, labels = axes[0][0].get_legend_handles_labels()
    curves = len(results[0]["curves"])
    figure.legend(handles[:curves], labels[:curves], loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4,
                  fontsize=8, frameon=False)
    figure.savefig(path, dpi=110, bbox_inches="tight")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("characters", nargs="*", default=["RobotExpressive.glb", "Fox.glb"],
                        help="file names in ../shared/assets")
    parser.add_argument("--cache", type=Path, help="bake cache (default: the user's)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    cache = BakeCache(args.cache or default_cache_folder())
    results = []
    for name in args.characters:
        result = {**measure(name, cache, args.jobs), **context()}
        print(json.dumps({k: v for k, v in result.items() if k != "curves"}), flush=True)
        results.append(result)
    write_results("linear_floor", results)
    plot(results, ROOT / "benchmarks" / "results" / "linear_floor.png")


if __name__ == "__main__":
    main()
