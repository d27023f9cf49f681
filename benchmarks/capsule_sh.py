"""The closed-form capsule SH visibility (``runtime.capsules.occluded_sh``) against the
same capsules traced exactly, with no bake: how close the prior of a transfer model is
to its ceiling, and what it costs.

    python benchmarks/capsule_sh.py [CHARACTER ...] [--frames 12] [--directions 2048] [--scales 1.0,1.6]

On frames spread over each character's clips (``--frames`` shared out among them, at
least one each, at 30 fps; at most 6000 of its vertices, evenly strided), its fitted
capsules (``exporter/capsules.py``) with radii × each of ``--scales`` are traced over
``--directions`` directions (``hidden_directions``, the reference) and over the
baselines' 512. Each method's transfer, lobe − occluded, is compared with the
reference's: E (EVALUATION.md's weighted relative RMS over vertices and frames) and
E of the l = 0 row alone (the coverage; the rest is the shape). Methods: ``closed_form``
(today's ``occluded_sh``), ``one_sphere`` (the first closed form, kept here to measure
against: the nearest sphere's uniform cap about the direction to it, overlaps by the
product rule), ``capsule_ao`` (lobe × capsule AO) and ``traced_512``. Cost: the median
over frames of seconds per vertex (numpy, this machine, one thread policy as is), and
its ratio to capsule AO's in the same run.

What was tried on the way (mean E over Fox, RobotExpressive, BrainStem at scales 1.0
and 1.6, 4096-direction reference): one sphere, uniform cap 0.144; + the clamped
cosine's exact SH over a horizon-clipped cap 0.121 (over the cap unclipped: 0.78, the
part below the horizon counts negative); + two neighbours at ±1.5 radii with fixed
weights 0.5–1.0, product rule 0.108–0.114; the same with the union a p-norm (p = 1.5,
2) 0.115–0.121; with the union halfway between the product rule and the largest
capsule 0.094; neighbours weighted by their disc's share outside the nearest one's
(foreshortened) 0.093–0.096; such neighbours dropped where the segment runs on less
than half their spacing 0.0905 (kept).

Prints one JSON object per character and writes them to benchmarks/results/capsule_sh.json.
"""

import argparse
import json
import time
from math import pi

import numpy as np

from common import SHARED, context, write_results

from artprt.exporter.bake import posed_samples
from artprt.exporter.capsules import fit_capsules
from artprt.exporter.frames import ClipSpan, evenly_spread, pose_of, select_samples
from artprt.exporter.gltf_import import load_character
from artprt.exporter.metrics import band_weights
from artprt.runtime.capsules import (cap_bands, cosine_visibility, hidden_directions, hidden_transfer,
                                     nearest_on_segments, occluded_sh, sphere_directions, sphere_form_factor)
from artprt.runtime.sh import clamped_cosine, sh_basis

ORDER = 4
MOST_VERTICES = 6000


def one_sphere_sh(positions, normals, ends, radii, ignored, order):
    """The first closed form: each capsule's nearest sphere, its exact F, a uniform cap
    about the direction to it; every share scaled to sum to 1 − Π(1 − F)."""
    to_segment = nearest_on_segments(positions, ends)
    distance = np.linalg.norm(to_segment, axis=-1)
    ratio = distance / radii
    rows, columns = np.nonzero((ratio > 1.0) & ~ignored)
    hidden = np.zeros((len(positions), order * order))
    if not len(rows):
        return hidden
    direction = to_segment[rows, columns] / distance[rows, columns, None]
    factor = sphere_form_factor(np.einsum("mk,mk->m", normals[rows], direction), ratio[rows, columns])
    sums = np.bincount(rows, weights=factor, minlength=len(positions))
    logs = np.bincount(rows, weights=np.log1p(-np.minimum(factor, 1.0 - 1e-9)), minlength=len(positions))
    share = np.divide(-np.expm1(logs), sums, out=np.zeros_like(sums), where=sums > 0.0)
    band = cap_bands(np.sqrt(1.0 - 1.0 / ratio[rows, columns] ** 2), order)
    band = band[:, np.repeat(np.arange(order), 2 * np.arange(order) + 1)]
    amount = (pi * factor * share[rows])[:, None] * band * sh_basis(direction, order)
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    hidden[rows[starts]] = np.add.reduceat(amount, starts, axis=0)
    return hidden


def capsule_ao_sh(positions, normals, ends, radii, ignored, order):
    """Capsule AO as an occluded SH: the lobe times 1 − its visibility."""
    return clamped_cosine(normals, order) * (1.0 - cosine_visibility(positions, normals, ends, radii, ignored))[:, None]


def frames_of(character, count):
    """``count`` frames shared out among the clips, evenly spread in each (at least one)."""
    frames = []
    for name in character.clips:
        clip_frames = select_samples(character, [ClipSpan(name)], 30.0)
        frames += [clip_frames[i] for i in evenly_spread(len(clip_frames), max(1, count // len(character.clips)))]
    return frames


def posed(character, frames, kept):
    """Positions, normals (float64, the ``kept`` vertices) and joint matrices of each frame."""
    pose, rig = character.skeleton.rest_pose(), character.rig.clone()
    for frame, (positions, normals) in zip(frames, posed_samples(character, frames)):
        pose_of(character, frame, pose)
        joint_matrices = np.linalg.inv(rig.character_frame(pose)) @ rig.palette(pose)
        yield positions[kept].astype(np.float64), normals[kept].astype(np.float64), joint_matrices


def error(estimate, truth, lobe, rows=slice(None)):
    """E of the transfers lobe − estimate against lobe − truth (over the ``rows`` given)."""
    weights = band_weights(ORDER)[rows]
    ours, theirs = (lobe - estimate)[..., rows], (lobe - truth)[..., rows]
    return float(np.sqrt(np.sum(weights * (ours - theirs) ** 2) / np.sum(weights * theirs ** 2)))


METHODS = {"closed_form": occluded_sh, "one_sphere": one_sphere_sh, "capsule_ao": capsule_ao_sh}


def measure(name, frame_count, directions, scales):
    character = load_character(SHARED / f"{name}.glb")
    frames = frames_of(character, frame_count)
    capsules = fit_capsules(character.mesh)
    vertices = character.mesh.vertex_count
    kept = np.arange(0, vertices, -(-vertices // MOST_VERTICES))
    ignored = capsules.ignored[kept]
    reference_set, baseline_set = sphere_directions(directions), sphere_directions(512)
    reference_basis, baseline_basis = sh_basis(reference_set, ORDER), sh_basis(baseline_set, ORDER)
    results = {}
    seconds = {key: [] for key in METHODS}
    for scale in scales:
        occluded = {key: [] for key in [*METHODS, "traced_512", "reference"]}
        lobes = []
        for positions, normals, joint_matrices in posed(character, frames, kept):
            ends, radii = capsules.posed(joint_matrices)
            radii = radii * scale
            lobes.append(clamped_cosine(normals, ORDER))
            for key, method in METHODS.items():
                start = time.perf_counter()
                occluded[key].append(method(positions, normals, ends, radii, ignored, ORDER))
                seconds[key].append((time.perf_counter() - start) / len(kept))
            for key, found, basis in (("reference", reference_set, reference_basis),
                                      ("traced_512", baseline_set, baseline_basis)):
                hidden = hidden_directions(positions, normals, ends, radii, ignored, found)
                occluded[key].append(hidden_transfer(hidden, np.maximum(normals @ found.T, 0.0), basis))
        lobe, truth = np.stack(lobes), np.stack(occluded.pop("reference"))
        results[f"{scale:g}"] = {key: {"error": round(error(np.stack(v), truth, lobe), 4),
                                       "error_l0": round(error(np.stack(v), truth, lobe, slice(0, 1)), 4)}
                                 for key, v in occluded.items()}
    cost = {key: float(np.median(v)) for key, v in seconds.items()}
    return {"name": "capsule_sh", "character": name, "frames": len(frames), "clips": len(character.clips),
            "vertices": int(len(kept)), "capsules": capsules.count, "reference_directions": directions,
            "order": ORDER, "errors_by_radius_scale": results,
            "seconds_per_vertex": {key: float(f"{value:.3g}") for key, value in cost.items()},
            "cost_over_capsule_ao": {key: round(value / cost["capsule_ao"], 2) for key, value in cost.items()},
            **context()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("characters", nargs="*", default=["Fox", "RobotExpressive", "BrainStem"])
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--directions", type=int, default=2048)
    parser.add_argument("--scales", default="1.0,1.6")
    args = parser.parse_args()
    scales = [float(s) for s in args.scales.split(",")]
    results = []
    for name in args.characters:
        results.append(measure(name, args.frames, args.directions, scales))
        print(json.dumps(results[-1]), flush=True)
    write_results("capsule_sh", results)


if __name__ == "__main__":
    main()
