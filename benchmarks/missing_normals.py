"""Which normals a glTF primitive without NORMAL should have, in the bake and the runtime.

    python benchmarks/missing_normals.py [--rays 256,1024] [--reference-rays 4096]
        [--frames-per-clip 3] [--timing-frames 500] [--crowd 32] [--no-fit]

Before this measurement the importer gave such a primitive area-weighted normals of its
rest triangles (flat for an unindexed mesh: every corner is its own vertex) and the bake
and the runtime skinned them per corner with the cofactor of the corner's blended matrix
("skinned rest normals"); it chose posed normals for unindexed ones from these figures
(``SkinnedMesh.flat_triangles``), and the choices here rebuild the old normals on purpose. The alternative is the normals of the posed triangles,
recomputed from the skinned positions every pose with the same function
(``vertex_normals``: flat for an unindexed mesh, area-weighted for an indexed one:
"posed normals"). Characters: Fox (unindexed, no NORMAL) and the sample character and
RobotExpressive with area-weighted rest normals in place of their NORMAL (on their shared
vertices, as the importer read such files before issue 32 gave every corner a vertex of
its own: ``smooth_rest_normals``), whose own normals serve as the author's intent.

Results (one JSON object each, also in benchmarks/results/missing_normals.json):

- ``missing_normals_angles``: the angle between skinned rest and posed normals, per
  corner (Fox) or vertex (indexed), percentiles over every frame of each clip.
- ``missing_normals_where``: Fox's large angles by cause. Per corner, the angle splits
  into the part from the corners' blends turning their normals differently (skinned
  rest normal against the rest face normal turned by the triangle's mean blend) and the
  part from the triangle's corners moving differently, which reshapes it (that turned
  normal against the posed face normal). Triangles are described by how differently
  their corners are weighted (half the L1 distance of the weight vectors, largest pair:
  0 = rigid, 1 = disjoint joints), their rest shape quality (4√3·area / Σ edge²) and
  whether the posed triangle is inverted against the skinned one.
- ``missing_normals_bake``: E (EVALUATION.md) of bakes with each choice of normals at
  the training ray counts against references at ``--reference-rays`` with each choice,
  and, for the indexed copy, with the author's NORMAL. Both choices trace the very same
  posed mesh with the same directions (``trace_sample``, what ``bake`` runs per frame).
- ``missing_normals_fit``: Fox's default export (train Survey, Walk; held out Run) with
  each choice of normals in its bake, each asset scored against truth baked with each
  choice at 1024 rays: what changing the bake gains and costs after the fit.
- ``missing_normals_runtime``: CPU cost per frame of posed normals from the skinned
  positions, against skinning alone, in alternating rounds (one core, one instance and
  a crowd), and the cost of the normal transform that they would replace.

Since this measurement, a primitive without NORMAL whose vertices are each in one
triangle (Fox) lists them as ``SkinnedMesh.flat_triangles``, and ``SkinnedMesh.skin``
gives their corners the posed face normal. The tables above still compare the two
choices: "skinned rest" is Fox skinned without its flat triangles
(``without_flat_triangles``). ``--flat-cost-only`` runs one more table on its own,
written to benchmarks/results/flat_normals.json:

- ``flat_normals_skin_cost``: ``SkinnedMesh.skin`` with Fox's flat triangles against
  the same mesh without them, alternating per frame (one core, one instance and a crowd).
"""

import argparse
import json
import os
import tempfile
import time
from contextlib import contextmanager
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from common import SHARED, context, default_export, write_results  # noqa: E402  (benchmarks/ is on sys.path)

from artprt.exporter import load_character  # noqa: E402
import artprt.exporter.bake as bake_module  # noqa: E402
from artprt.exporter.bake import (BakeSettings, frame_angles, hemisphere_directions, posed_samples,  # noqa: E402
                                  tangent_bases, trace_sample)
from artprt.exporter.bake_cache import BakeCache  # noqa: E402
from artprt.exporter.frames import dynamic_samples, pose_of, parse_clip_list, select_samples  # noqa: E402
from artprt.exporter.gltf_import import vertex_normals  # noqa: E402
from artprt.exporter.metrics import coefficient_weights, transfer_error  # noqa: E402
from artprt.runtime import Character  # noqa: E402
from artprt.runtime.rig import Rig  # noqa: E402
from artprt.runtime.sh import clamped_cosine  # noqa: E402
from artprt.runtime.skinning import SkinningWork, _transform_normals  # noqa: E402
from artprt.samples.sample_character import SAMPLE_PATH  # noqa: E402

PERCENTILES = (50, 90, 99, 99.9, 100)
WEIGHT_SPREAD_BINS = (0.0, 1e-6, 0.25, 0.5, 0.75, 1.0 + 1e-9)
QUALITY_BINS = (0.0, 0.1, 0.3, 0.5, 0.7, 1.0 + 1e-9)
LARGE_DEGREES = 30.0


# -- inputs ------------------------------------------------------------------------------


def smooth_rest_normals(character):
    """``character`` as the importer gave an indexed primitive without NORMAL before
    issue 32 (it now gives each corner a vertex of its own, flat): the author's shared
    vertices with area-weighted rest normals, skinned, which the tables below measure."""
    mesh = character.mesh
    normals = unit(vertex_normals(mesh.positions.astype(np.float64), mesh.triangles))
    return replace(character, rig=Rig(character.skeleton, replace(mesh, normals=normals, flat_triangles=None)))


def without_flat_triangles(character):
    """The character with its rest normals skinned everywhere: today's choice before
    flat triangles, which the tables below compare against posed normals."""
    mesh = replace(character.mesh, flat_triangles=None)
    return replace(character, rig=Rig(character.skeleton, mesh))


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def posed_normals(positions, triangles):
    """The importer's own missing-NORMAL rule applied to the posed positions."""
    return unit(vertex_normals(np.asarray(positions, dtype=np.float64), triangles))


def face_normals(positions, triangles):
    p = np.asarray(positions, dtype=np.float64)[triangles]
    return unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))


def degrees(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), axis=-1), -1.0, 1.0)))


def percentiles(values):
    values = np.asarray(values).ravel()
    return {f"p{p:g}": float(np.percentile(values, p)) for p in PERCENTILES}


def is_unindexed(character):
    triangles = character.mesh.triangles
    return bool(np.array_equal(triangles.ravel(), np.arange(character.mesh.vertex_count)))


def clip_frames(character, fps=30.0):
    return {clip.name: select_samples(character, parse_clip_list(_escaped(clip.name)), fps)
            for clip in character.clips.values()}


def _escaped(name):
    return name.replace("\\", "\\\\").replace("@", "\\@").replace(",", "\\,")


def few_frames(frames, count):
    """``count`` frames evenly spread over a clip, first and last included."""
    picks = np.unique(np.round(np.linspace(0, len(frames) - 1, count)).astype(int))
    return [frames[k] for k in picks]


# -- 1. angles ---------------------------------------------------------------------------


def angle_table(name, character, author=None):
    """Per clip: the angle between skinned rest and posed normals over every frame.

    For an indexed mesh also each choice against the author's normals (``author``: the
    same file with its NORMAL, skinned), where there are some.
    """
    triangles = character.mesh.triangles
    unindexed = is_unindexed(character)
    clips = {}
    for clip, frames in clip_frames(character).items():
        rows = {"between": []}
        if author is not None:
            rows.update(skinned_rest_vs_author=[], posed_vs_author=[])
        author_poses = posed_samples(author, frames) if author is not None else None
        for positions, skinned in posed_samples(character, frames):
            posed = posed_normals(positions, triangles)
            rows["between"].append(degrees(skinned, posed))
            if author_poses is not None:
                _, truth = next(author_poses)
                rows["skinned_rest_vs_author"].append(degrees(skinned, truth))
                rows["posed_vs_author"].append(degrees(posed, truth))
        clips[clip] = {"frames": len(frames), **{k: percentiles(v) for k, v in rows.items()}}
    return {"name": "missing_normals_angles", "character": name, "vertices": character.mesh.vertex_count,
            "triangles": len(triangles), "unindexed": unindexed,
            "per": "corner (= vertex: unindexed)" if unindexed else "vertex",
            "degrees": clips}


# -- 2. where the large angles are ------------------------------------------------------


def dense_weights(mesh):
    weights = np.zeros((mesh.vertex_count, mesh.palette_size))
    np.add.at(weights, (np.arange(mesh.vertex_count)[:, None], mesh.joints), mesh.weights)
    return weights


def cofactor(m):
    """|det| · inverse transpose of the 3×3 blocks ``(…, 3, 3)``: maps normals the right way round."""
    det = np.linalg.det(m)
    return np.abs(det)[..., None, None] * np.linalg.inv(m).swapaxes(-1, -2)


def where_table(name, character, clips):
    """Fox's per-corner angles split by cause and described by their triangles."""
    mesh, rig = character.mesh, character.rig.clone()
    triangles = mesh.triangles
    weights = dense_weights(mesh)
    corner_weights = weights[triangles]  # (F, 3, P)
    spread = np.max([0.5 * np.abs(corner_weights[:, i] - corner_weights[:, j]).sum(-1)
                     for i, j in ((0, 1), (1, 2), (0, 2))], axis=0)
    rest = mesh.positions.astype(np.float64)[triangles]
    area = 0.5 * np.linalg.norm(np.cross(rest[:, 1] - rest[:, 0], rest[:, 2] - rest[:, 0]), axis=1)
    edges2 = sum(np.sum((rest[:, i] - rest[:, j]) ** 2, axis=1) for i, j in ((0, 1), (1, 2), (0, 2)))
    quality = 4 * np.sqrt(3) * area / edges2
    rest_face = face_normals(mesh.positions, triangles)
    names = character.skeleton.names

    total, turned, reshaped, inverted, skin_check = [], [], [], [], 0.0
    pose = character.skeleton.rest_pose()
    for clip in clips:
        for frame in clip_frames(character)[clip]:
            pose_of(character, frame, pose)
            positions, skinned = rig.skin(pose)
            palette = rig.joint_matrices[:, :3, :].astype(np.float64)  # (P, 3, 4)
            blend = np.einsum("vp,pij->vij", weights, palette)  # (V, 3, 4)
            mine = unit(np.einsum("vij,vj->vi", cofactor(blend[:, :, :3]), mesh.normals.astype(np.float64)))
            skin_check = max(skin_check, float(np.max(degrees(mine, skinned))))
            mean_blend = blend[triangles].mean(axis=1)  # (F, 3, 4): the triangle moved as one
            whole = unit(np.einsum("fij,fj->fi", cofactor(mean_blend[:, :, :3]), rest_face))
            posed_face = face_normals(positions, triangles)
            total.append(degrees(skinned[triangles], posed_face[:, None]))
            turned.append(degrees(skinned[triangles], whole[:, None]))
            reshaped.append(np.broadcast_to(degrees(whole, posed_face)[:, None], (len(triangles), 3)))
            inverted.append(np.broadcast_to((np.sum(whole * posed_face, axis=1) < 0)[:, None], (len(triangles), 3)))
    total, turned, reshaped, inverted = (np.array(a) for a in (total, turned, reshaped, inverted))
    corner_spread = np.broadcast_to(spread[None, :, None], total.shape)
    corner_quality = np.broadcast_to(quality[None, :, None], total.shape)
    large = total > LARGE_DEGREES
    p99 = float(np.percentile(total, 99))
    top = total >= p99

    def share(mask, of):
        return float(np.count_nonzero(mask & of) / max(1, np.count_nonzero(of)))

    def binned(values, bins):
        rows = []
        for lo, hi in zip(bins[:-1], bins[1:]):
            inside = (values >= lo) & (values < hi)
            if inside.any():
                rows.append({"from": lo, "to": min(hi, 1.0), "corners": int(np.count_nonzero(inside[0])),
                             "p50": float(np.percentile(total[inside], 50)),
                             "p99": float(np.percentile(total[inside], 99)),
                             "share_of_large": share(inside, large)})
        return rows

    worst = np.argsort(-total.max(axis=(0, 2)))[:12]
    worst_triangles = []
    for t in worst:
        heavy = np.argsort(-corner_weights[t].sum(0))[:3]
        worst_triangles.append({
            "triangle": int(t), "max_degrees": float(total[:, t].max()),
            "frames_inverted": float(inverted[:, t, 0].mean()), "weight_spread": float(spread[t]),
            "quality": float(quality[t]), "area_over_median": float(area[t] / np.median(area)),
            "corner_weights": {names[mesh.palette_nodes[j]]: corner_weights[t, :, j].round(2).tolist()
                               for j in heavy if corner_weights[t, :, j].any()}})
    joints_of_large = {}
    heaviest = mesh.joints[np.arange(mesh.vertex_count), np.argmax(mesh.weights, axis=1)]
    for v in np.flatnonzero(large.any(axis=0).ravel()):
        joint = names[mesh.palette_nodes[heaviest[triangles.ravel()[v]]]]
        joints_of_large[joint] = joints_of_large.get(joint, 0) + 1
    return {
        "name": "missing_normals_where", "character": name, "clips": list(clips),
        "corner_frames": int(total.size),
        "skinning_check_max_degrees": skin_check,
        "degrees": percentiles(total),
        "turned_by_corner_blends_degrees": percentiles(turned),
        "reshaped_triangle_degrees": percentiles(reshaped),
        "large_means_degrees_over": LARGE_DEGREES,
        "large_share_of_corner_frames": float(large.mean()),
        "p99_degrees": p99,
        "corners_ever_large": int(np.count_nonzero(large.any(axis=0))),
        "triangles_ever_large": int(np.count_nonzero(large.any(axis=(0, 2)))),
        "of_large": {
            "weight_spread_at_least_0.5": share(corner_spread >= 0.5, large),
            "rigid_triangle": share(corner_spread < 1e-6, large),
            "sliver_quality_below_0.1": share(corner_quality < 0.1, large),
            "inverted_triangle": share(inverted, large),
            "reshaping_exceeds_turning": share(reshaped > turned, large),
        },
        "of_top_1_percent": {
            "weight_spread_at_least_0.5": share(corner_spread >= 0.5, top),
            "inverted_triangle": share(inverted, top),
            "sliver_quality_below_0.1": share(corner_quality < 0.1, top),
        },
        "all_triangles": {"quality_median": float(np.median(quality)), "quality_min": float(quality.min()),
                          "weight_spread_median": float(np.median(spread)),
                          "weight_spread_at_least_0.5": float(np.mean(spread >= 0.5)),
                          "rigid": float(np.mean(spread < 1e-6))},
        "by_weight_spread": binned(corner_spread, WEIGHT_SPREAD_BINS),
        "by_quality": binned(corner_quality, QUALITY_BINS),
        "corners_ever_large_by_heaviest_joint": dict(sorted(joints_of_large.items(), key=lambda kv: -kv[1])),
        "worst_triangles": worst_triangles,
    }


# -- 3. the bake -------------------------------------------------------------------------


def trace_all(poses, triangles, settings, threads):
    """Transfer ``(frames, V, n²)`` of each (positions, normals); frame k uses seed k."""
    with ThreadPoolExecutor(threads) as pool, threadpool_limits(limits=1, user_api="blas"):
        jobs = [pool.submit(trace_sample, p, n, triangles, settings, k) for k, (p, n) in enumerate(poses)]
        return np.array([job.result() for job in jobs])


def vertex_errors(estimate, truth):
    """Per-vertex E over the frames (vertices the light reaches), as ``artprt evaluate``."""
    w = coefficient_weights(truth.shape[-1])
    squared = (((estimate - truth).astype(np.float64) ** 2) @ w).sum(0)
    energy = ((truth.astype(np.float64) ** 2) @ w).sum(0)
    lit = energy > 1e-9 * energy.mean()
    return np.sqrt(squared[lit] / energy[lit])


def error_row(estimate, truth):
    vertex = vertex_errors(estimate, truth)
    return {"E": transfer_error(estimate, truth), "vertex_E_median": float(np.median(vertex)),
            "vertex_E_p90": float(np.percentile(vertex, 90)), "vertex_E_p99": float(np.percentile(vertex, 99))}


def bake_table(name, character, frames, rays, reference_rays, threads, author=None, split=None):
    """E of each choice at each ray count against the references (seed 1000 for references)."""
    triangles = character.mesh.triangles
    poses = [(p, n) for p, n in posed_samples(character, frames)]
    choices = {"skinned_rest": poses, "posed": [(p, posed_normals(p, triangles)) for p, _ in poses]}
    if author is not None:
        choices["author"] = list(posed_samples(author, frames))
    start = time.perf_counter()
    references = {c: trace_all(choices[c], triangles, BakeSettings(rays=reference_rays, seed=1000), threads)
                  for c in choices}
    baked = {(c, r): trace_all(choices[c], triangles, BakeSettings(rays=r), threads)
             for c in ("skinned_rest", "posed") for r in rays}
    seconds = time.perf_counter() - start
    angle = np.array([degrees(n, posed_n) for (_, n), (_, posed_n) in zip(poses, choices["posed"])])
    rows = []
    order = BakeSettings().order
    true_normals = choices["author"] if author is not None else choices["posed"]
    below = {c: below_surface([n for _, n in choices[c]], [n for _, n in true_normals])
             for c in ("skinned_rest", "posed")}
    for truth_name, truth in references.items():
        for (choice, r), estimate in baked.items():
            rows.append({"truth": f"{truth_name}@{reference_rays}", "baked": f"{choice}@{r}",
                         **error_row(estimate, truth)})
        for choice in ("skinned_rest", "posed"):  # EVALUATION.md's unshadowed baseline with each normal
            lobe = np.array([clamped_cosine(unit(n), order) for _, n in choices[choice]], dtype=np.float32)
            rows.append({"truth": f"{truth_name}@{reference_rays}", "baked": f"unshadowed lobe of {choice}",
                         **error_row(lobe, truth)})
        for other, reference in references.items():
            if other != truth_name:
                rows.append({"truth": f"{truth_name}@{reference_rays}", "baked": f"{other}@{reference_rays}",
                             **error_row(reference, truth)})
    result = {"name": "missing_normals_bake", "character": name, "vertices": character.mesh.vertex_count,
              "frames": [f"{f.clip}@{f.time:.4f}s" for f in frames], "reference_rays": reference_rays,
              "reference_seed": 1000, "seconds": seconds, "table": rows,
              "rays_below_the_surface": {"against": "author" if author is not None else "posed", **below}}
    truth = references["posed"]
    w = coefficient_weights(truth.shape[-1])
    squared = (((references["skinned_rest"] - truth).astype(np.float64) ** 2) @ w)  # (frames, V)
    for limit in (5.0, LARGE_DEGREES, 90.0):
        above = angle > limit
        result[f"share_of_bias_from_vertices_over_{limit:g}_degrees"] = {
            "vertex_frames": float(above.mean()), "squared_error": float(squared[above].sum() / squared.sum())}
    if split:  # E by clip role (train / held-out), today's normals against the posed reference
        for role, clips in split.items():
            keep = np.array([f.clip in clips for f in frames])
            if keep.any():
                result[f"E_skinned_rest_vs_posed_reference_{role}"] = transfer_error(
                    references["skinned_rest"][keep], truth[keep])
    return result


def below_surface(used, true, rays=256):
    """Share of the cosine-distributed directions about the ``used`` normals that leave
    below the plane of the ``true`` ones: rays that start on the surface and enter the
    body (occluded by its inside in a closed mesh), which no surface point has."""
    local = hemisphere_directions(rays, 0)
    shares = []
    for n, truth in zip(used, true):
        frames = tangent_bases(*frame_angles(unit(n)))  # (V, 3, 3): columns t, b, n
        height = np.einsum("vc,vcr,kr->vk", unit(truth), frames, local)  # true normal · direction
        shares.append(np.mean(height < 0, axis=1))
    shares = np.array(shares)
    return {"mean": float(shares.mean()), "p99": float(np.percentile(shares, 99)),
            "vertex_frames_over_10_percent": float(np.mean(shares > 0.1))}


@contextmanager
def posed_normals_in_bake():
    """``bake`` (and so ``export``) with posed normals instead of skinned rest normals."""
    original = bake_module.posed_samples

    def posed(character, frames):
        for positions, _ in original(character, frames):
            yield positions, posed_normals(positions, character.mesh.triangles).astype(np.float32)

    bake_module.posed_samples = posed
    try:
        yield
    finally:
        bake_module.posed_samples = original


@contextmanager
def skinned_rest_normals_in_bake():
    """``bake`` (and so ``export``) with skinned rest normals on flat triangles too."""
    original = bake_module.posed_samples

    def skinned_rest(character, frames):
        yield from original(without_flat_triangles(character), frames)

    bake_module.posed_samples = skinned_rest
    try:
        yield
    finally:
        bake_module.posed_samples = original


def vertex_weight_spread(mesh):
    """Per vertex, the largest weight spread (see ``where_table``) of its triangles."""
    corner_weights = dense_weights(mesh)[mesh.triangles]
    spread = np.max([0.5 * np.abs(corner_weights[:, i] - corner_weights[:, j]).sum(-1)
                     for i, j in ((0, 1), (1, 2), (0, 2))], axis=0)
    out = np.zeros(mesh.vertex_count)
    for k in range(3):
        np.maximum.at(out, mesh.triangles[:, k], spread)
    return out


def subset_error(estimate, truth, keep):
    return transfer_error(np.asarray(estimate)[:, keep], np.asarray(truth)[:, keep])


def fit_table(name, path, train, held_out, folder, truth_rays, threads, training_frames=16, dynamic=16):
    """The default export with each choice of normals, each scored against truth with
    each choice on training frames, held-out frames and dynamic poses (seed 1, not the
    export's augmentation seed), beside the mean transfer of each choice's training
    bake (the best constant): what changing the bake gains and costs after the fit."""
    character = without_flat_triangles(load_character(path))
    triangles = character.mesh.triangles
    cache = BakeCache(Path(folder) / "cache")
    train_frames = select_samples(character, parse_clip_list(train))
    frames = {"train": few_frames(train_frames, training_frames),
              "held_out": select_samples(character, parse_clip_list(held_out)),
              "dynamic": dynamic_samples(character, train_frames, dynamic, seed=1)}
    models, exports = {}, {}
    for choice in ("skinned_rest", "posed"):
        output = Path(folder) / f"{choice}.prt"
        with posed_normals_in_bake() if choice == "posed" else skinned_rest_normals_in_bake():
            report = default_export(path, train, held_out, output, cache, jobs=threads)
            training = bake_module.bake(character, train_frames, BakeSettings(), cache=cache, progress=False)
        asset = Character.load(output)
        models[f"asset_{choice}"] = asset.transfer
        mean = training.transfer.mean(axis=0)
        models[f"mean_transfer_{choice}"] = lambda pose, mean=mean: mean
        exports[choice] = {k: report.get(k) for k in ("model_bytes", "training_error", "cross_validation_error",
                                                     "validation_error", "mean_transfer_validation_error",
                                                     "seconds")}
        exports[choice]["training_bake_cached_frames"] = training.cached_frames
    joint_spanning = vertex_weight_spread(character.mesh) >= 0.5
    rows = []
    for role, role_frames in frames.items():
        poses = list(posed_samples(character, role_frames))
        truths = {"skinned_rest": poses, "posed": [(p, posed_normals(p, triangles)) for p, _ in poses]}
        truths = {c: trace_all(t, triangles, BakeSettings(rays=truth_rays, seed=1000), threads)
                  for c, t in truths.items()}
        pose = character.skeleton.rest_pose()
        predicted = {c: [] for c in models}
        for frame in role_frames:
            pose_of(character, frame, pose)
            for c, model in models.items():
                predicted[c].append(np.array(model(pose), dtype=np.float32))
        for c, estimate in predicted.items():
            for t, truth in truths.items():
                rows.append({"frames": role, "model": c, "truth": f"{t}@{truth_rays}",
                             **error_row(np.array(estimate), truth),
                             "E_joint_spanning_vertices": subset_error(estimate, truth, joint_spanning),
                             "E_other_vertices": subset_error(estimate, truth, ~joint_spanning)})
    return {"name": "missing_normals_fit", "character": name, "train": train, "held_out": held_out,
            "frames_scored": {k: len(v) for k, v in frames.items()}, "dynamic_seed": 1,
            "joint_spanning_vertices": float(joint_spanning.mean()),
            "exports": exports, "table": rows}


# -- 4. the runtime ----------------------------------------------------------------------


class FlatNormals:
    """Posed flat normals of an unindexed mesh (corners 3t, 3t+1, 3t+2), caller-owned
    buffers: what the runtime's CPU path would add after skinning, as measured before
    ``SkinnedMesh.skin`` came to do it."""

    def __init__(self, count, vertices):
        faces = vertices // 3
        self.e1, self.e2, self.n = np.empty((3, count, faces, 3), np.float32)
        self.tmp, self.norm = np.empty((2, count, faces), np.float32)

    def __call__(self, positions, out):
        corners = positions.reshape(len(positions), -1, 3, 3)
        np.subtract(corners[:, :, 1], corners[:, :, 0], out=self.e1)
        np.subtract(corners[:, :, 2], corners[:, :, 0], out=self.e2)
        a, b, n, tmp = self.e1, self.e2, self.n, self.tmp
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            np.multiply(a[..., j], b[..., k], out=n[..., i])
            np.multiply(a[..., k], b[..., j], out=tmp)
            n[..., i] -= tmp
        np.einsum("ifc,ifc->if", n, n, out=self.norm)
        np.sqrt(self.norm, out=self.norm)
        self.norm[self.norm == 0] = 1.0
        n /= self.norm[..., None]
        out.reshape(n.shape[0], -1, 3, 3)[:] = n[:, :, None, :]
        return out


class SmoothNormals:
    """Posed area-weighted normals of an indexed mesh (``vertex_normals`` per pose):
    face normals from gathered corners, summed per vertex over its corners sorted by
    vertex (``np.add.reduceat``), rows of structure-of-arrays as the skinning keeps them."""

    def __init__(self, triangles, count, vertices):
        corners = triangles.ravel()
        order = np.argsort(corners, kind="stable")
        self.corners = [np.ascontiguousarray(triangles[:, k]) for k in range(3)]
        self.face_of_corner = (order // 3).astype(np.intp)  # faces in corner-by-vertex order
        self.starts = np.flatnonzero(np.r_[True, np.diff(corners[order]) != 0])
        self.complete = len(self.starts) == vertices  # every vertex in some triangle
        faces = len(triangles)
        self.p = np.empty((3, 3, count, faces), np.float32)  # corner, axis, instance, face
        self.face = np.empty((3, count, faces), np.float32)
        self.tmp = np.empty((count, faces), np.float32)
        self.gathered = np.empty((3, count, len(corners)), np.float32)
        self.sums = np.empty((3, count, vertices), np.float32)
        self.norm = np.empty((count, vertices), np.float32)

    def __call__(self, positions, out):
        assert self.complete, "a vertex outside every triangle has no posed normal"
        p, face, tmp = self.p, self.face, self.tmp
        for k in range(3):
            for c in range(3):
                np.take(positions[:, :, c], self.corners[k], axis=1, out=p[k, c])
        p[1] -= p[0]
        p[2] -= p[0]
        a, b = p[1], p[2]
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            np.multiply(a[j], b[k], out=face[i])
            np.multiply(a[k], b[j], out=tmp)
            face[i] -= tmp
        np.take(face, self.face_of_corner, axis=2, out=self.gathered)
        np.add.reduceat(self.gathered, self.starts, axis=2, out=self.sums)
        s, norm = self.sums, self.norm
        np.multiply(s[0], s[0], out=norm)
        for i in (1, 2):
            norm += s[i] * s[i]
        np.sqrt(norm, out=norm)
        norm[norm == 0] = 1.0
        for i in range(3):
            np.divide(s[i], norm, out=out[:, :, i])
        return out


def runtime_table(name, character, frames_count, count, warmup=50):
    """Median and p99 ms per frame of skinning alone, skinning + posed normals, and the
    normal transform that posed normals would make unnecessary, alternating per frame."""
    mesh = character.mesh
    clip = max(character.clips.values(), key=lambda c: c.duration)
    rig, pose = character.rig.clone(), character.skeleton.rest_pose()
    times = np.linspace(0.0, clip.duration, warmup + frames_count)
    palettes = []
    for t in times:
        clip.sample(t, out=pose)
        palettes.append(np.repeat(rig.palette(pose)[None].copy(), count, axis=0))
    positions, normals = np.empty((2, count, mesh.vertex_count, 3), np.float32)
    work = SkinningWork(mesh, count)
    posed = (FlatNormals(count, mesh.vertex_count) if is_unindexed(character)
             else SmoothNormals(mesh.triangles, count, mesh.vertex_count))
    posed_out = np.empty_like(normals)
    plan = mesh._plan
    timings = {"skin": [], "posed_normals": [], "normal_transform": []}
    with threadpool_limits(limits=1, user_api="blas"):
        for k, palette in enumerate(palettes):
            t0 = time.perf_counter()
            mesh.skin(palette, positions, normals, work)
            t1 = time.perf_counter()
            posed(positions, posed_out)
            t2 = time.perf_counter()
            _transform_normals(work.blend[12:], plan.normals, work.result, work)
            t3 = time.perf_counter()
            if k >= warmup:
                timings["skin"].append(t1 - t0)
                timings["posed_normals"].append(t2 - t1)
                timings["normal_transform"].append(t3 - t2)
    check = posed_normals(positions[0], mesh.triangles)
    result = {"name": "missing_normals_runtime", "character": name, "vertices": mesh.vertex_count,
              "triangles": len(mesh.triangles), "instances": count, "frames": frames_count,
              "posed_normals_method": type(posed).__name__,
              "posed_normals_max_degrees_from_reference": float(np.max(degrees(posed_out[0], check)))}
    for key, values in timings.items():
        result[f"{key}_median_ms"] = 1e3 * float(np.median(values))
        result[f"{key}_p99_ms"] = 1e3 * float(np.percentile(values, 99))
    result["posed_normals_over_skin"] = result["posed_normals_median_ms"] / result["skin_median_ms"]
    result["normal_transform_over_skin"] = result["normal_transform_median_ms"] / result["skin_median_ms"]
    return result


def flat_cost_table(name, character, frames_count, count, warmup=50):
    """Median and p99 ms per frame of ``SkinnedMesh.skin`` with the flat triangles
    against the same mesh without them, alternating per frame, BLAS on one thread."""
    flat_mesh = character.mesh
    plain_mesh = replace(flat_mesh, flat_triangles=None)
    clip = max(character.clips.values(), key=lambda c: c.duration)
    rig, pose = character.rig.clone(), character.skeleton.rest_pose()
    palettes = []
    for t in np.linspace(0.0, clip.duration, warmup + frames_count):
        clip.sample(t, out=pose)
        palettes.append(np.repeat(rig.palette(pose)[None].copy(), count, axis=0))
    positions, normals = np.empty((2, count, flat_mesh.vertex_count, 3), np.float32)
    meshes = {"skin_without_flat": plain_mesh, "skin_with_flat": flat_mesh}
    works = {key: SkinningWork(mesh, count) for key, mesh in meshes.items()}
    timings = {key: [] for key in meshes}
    with threadpool_limits(limits=1, user_api="blas"):
        for k, palette in enumerate(palettes):
            for key, mesh in meshes.items():
                start = time.perf_counter()
                mesh.skin(palette, positions, normals, works[key])
                if k >= warmup:
                    timings[key].append(time.perf_counter() - start)
    face = face_normals(positions[0], flat_mesh.triangles[flat_mesh.flat_triangles])
    flat_normals = normals[0][flat_mesh.triangles[flat_mesh.flat_triangles]]
    result = {"name": "flat_normals_skin_cost", "character": name, "vertices": flat_mesh.vertex_count,
              "triangles": len(flat_mesh.triangles), "flat_triangles": len(flat_mesh.flat_triangles),
              "instances": count, "frames": frames_count,
              "max_degrees_from_face_normal": float(np.max(degrees(flat_normals, face[:, None])))}
    for key, values in timings.items():
        result[f"{key}_median_ms"] = 1e3 * float(np.median(values))
        result[f"{key}_p99_ms"] = 1e3 * float(np.percentile(values, 99))
    result["added_median_ms"] = result["skin_with_flat_median_ms"] - result["skin_without_flat_median_ms"]
    result["with_over_without"] = result["skin_with_flat_median_ms"] / result["skin_without_flat_median_ms"]
    return result


def flat_cost_main(args, run):
    """Only ``flat_normals_skin_cost`` on Fox, into benchmarks/results/flat_normals.json."""
    fox = load_character(SHARED / "Fox.glb")
    results = []
    for count in (1, args.crowd):
        result = {**flat_cost_table("Fox.glb", fox, args.timing_frames, count), **run}
        print(json.dumps(result), flush=True)
        results.append(result)
    write_results("flat_normals", results)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", default="256,1024", help="training ray counts, comma-separated")
    parser.add_argument("--reference-rays", type=int, default=4096)
    parser.add_argument("--frames-per-clip", type=int, default=3, help="frames of each clip baked")
    parser.add_argument("--timing-frames", type=int, default=500)
    parser.add_argument("--crowd", type=int, default=32)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-fit", dest="fit", action="store_false",
                        help="skip the two default exports of Fox (about 3 minutes on 2 cores)")
    parser.add_argument("--flat-cost-only", action="store_true",
                        help="only time SkinnedMesh.skin with and without Fox's flat triangles (seconds)")
    args = parser.parse_args()
    rays = [int(r) for r in args.rays.split(",")]
    run = context()
    if args.flat_cost_only:
        return flat_cost_main(args, run)
    results = []

    def emit(result):
        result = {**result, **run}
        print(json.dumps(result), flush=True)
        results.append(result)

    fox_path = SHARED / "Fox.glb"
    with tempfile.TemporaryDirectory() as folder:
        fox = without_flat_triangles(load_character(fox_path))
        sample = smooth_rest_normals(load_character(SAMPLE_PATH))
        sample_author = load_character(SAMPLE_PATH)
        robot = smooth_rest_normals(load_character(SHARED / "RobotExpressive.glb"))
        robot_author = load_character(SHARED / "RobotExpressive.glb")
        emit(angle_table("Fox.glb", fox))
        emit(angle_table("sample_character.glb without NORMAL", sample, sample_author))
        emit(angle_table("RobotExpressive.glb without NORMAL", robot, robot_author))
        emit(where_table("Fox.glb", fox, ["Walk"]))
        emit(where_table("Fox.glb", fox, list(fox.clips)))
        fox_frames = [f for frames in clip_frames(fox).values() for f in few_frames(frames, args.frames_per_clip)]
        emit(bake_table("Fox.glb", fox, fox_frames, rays, args.reference_rays, args.threads,
                        split={"train": ("Survey", "Walk"), "held_out": ("Run",)}))
        sample_frames = [f for frames in clip_frames(sample).values()
                         for f in few_frames(frames, max(2, args.frames_per_clip - 1))]
        emit(bake_table("sample_character.glb without NORMAL", sample, sample_frames, rays,
                        args.reference_rays, args.threads, author=sample_author))
        if args.fit:
            emit(fit_table("Fox.glb", fox_path, "Survey,Walk", "Run", folder, 1024, args.threads))
        for count in (1, args.crowd):
            emit(runtime_table("Fox.glb", fox, args.timing_frames, count))
        emit(runtime_table("sample_character.glb without NORMAL", sample, args.timing_frames, 1))
    write_results("missing_normals", results)


if __name__ == "__main__":
    main()
