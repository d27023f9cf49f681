"""``artprt evaluate``: an asset and EVALUATION.md's baselines against ray-traced truth.

Four sets of frames are scored: training frames (a spread of them), held-out clips, and
two families of poses that no clip holds: ``dynamic``, the family the export augments
its training with (blends of two training clips, and training poses whose joints each
move part of the way to another frame's, as under IK or a ragdoll), and ``walks``, a
family no export trains on (every joint on its own random walk within the box of
rotations it takes in the training clips). Ground truth is baked
at ``gt_rays`` through the bake cache. The fitted baselines learn from the training
clips the asset records, baked at its rays and rate (not from any augmented poses it
also trained on, which the report counts); the capsule baselines are fitted to the skin
and take only a radius scale from training frames. Every method's cost per vertex is
timed on a few frames, each on a fresh sample.
"""

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..format import read_asset
from ..format.errors import ArtprtError
from ..runtime.character import open_exported
from ..runtime.features import PoseFeatures
from .asset_content import check_exported_from
from .bake import MAX_RAYS, BakeSettings, bake, posed_samples
from .baselines import (BASELINES, LABELS, PAPER_REDUCTIONS, AssetModel, Sample, fitted_baselines,
                        tune_capsule_radii)
from .export import sample_features
from .fit import FOLD_SCHEMES, Fits, FitSums
from .frames import (MAX_SAMPLES, PoseSample, dynamic_samples, evenly_spread, pose_of, parse_clip_list, select_samples,
                     walk_samples)
from .gltf_import import load_character
from .metrics import coefficient_weights, transfer_error
from .options import one_of, some_of, whole
from .speed import frame_timings

SETS = ("training", "held_out", "dynamic", "walks")
COST_FRAMES = 8  # frames each method's cost per vertex is timed on
CAPSULE_TUNING_FRAMES = 16  # training frames the capsules' radius scale is chosen on


class EvaluationError(ArtprtError):
    """Bad evaluation input, with a one-line message naming the file or option."""


@dataclass
class EvaluateOptions:
    held_out: list = None  # clip spans; None: the asset's validation clips
    train: list = None  # clip spans; None: the asset's training clips
    dynamic: int = 0  # poses of each family no clip holds (dynamic, walks) to add
    gt_rays: int = 1024
    baselines: tuple = BASELINES
    train_frames: int = 64  # training frames scored against ground truth (evenly spread)
    max_frames: int = None  # held-out frames scored, evenly spread; None: all
    seed: int = 0
    speed_frames: int = 500  # 0: no runtime timing
    folds: str = "blocks"
    jobs: int = 1
    cache: object = None
    progress: bool = True
    images: bool = True

    def __post_init__(self):
        self.dynamic = whole("dynamic", self.dynamic, 0, MAX_SAMPLES)
        self.gt_rays = whole("gt_rays", self.gt_rays, 1, MAX_RAYS)
        self.baselines = some_of("baselines", self.baselines, BASELINES)
        self.train_frames = whole("train_frames", self.train_frames, 1)
        self.max_frames = whole("max_frames", self.max_frames, 1, optional=True)
        self.seed = whole("seed", self.seed, 0)
        self.speed_frames = whole("speed_frames", self.speed_frames, 0, MAX_SAMPLES)
        one_of("folds", self.folds, FOLD_SCHEMES)
        self.jobs = whole("jobs", self.jobs, 1)


@dataclass
class Scores:
    """Weighted squared error per vertex and per frame of each method, and the truth's energy."""

    vertex_count: int
    frame_count: int
    squared: dict = field(default_factory=dict)
    frame_squared: dict = field(default_factory=dict)

    def __post_init__(self):
        self.energy = np.zeros(self.vertex_count)
        self.frame_energy = np.zeros(self.frame_count)

    def add_truth(self, index, truth, weights):
        energy = (truth.astype(np.float64) ** 2) @ weights
        self.energy += energy
        self.frame_energy[index] = energy.sum()

    def add(self, name, index, estimate, truth, weights):
        squared = ((estimate - truth).astype(np.float64) ** 2) @ weights
        self.squared.setdefault(name, np.zeros(self.vertex_count))
        self.frame_squared.setdefault(name, np.zeros(self.frame_count))
        self.squared[name] += squared
        self.frame_squared[name][index] = squared.sum()

    def summary(self, name):
        """E over the set, per-vertex E percentiles, and E of each frame."""
        vertex = self.vertex_errors(name)
        return {"error": float(np.sqrt(self.squared[name].sum() / self.energy.sum())),
                "vertex_error_median": float(np.median(vertex)),
                "vertex_error_p90": float(np.percentile(vertex, 90)),
                "vertex_error_p99": float(np.percentile(vertex, 99)),
                "frame_errors": np.sqrt(self.frame_squared[name] / self.frame_energy).tolist()}

    def vertex_errors(self, name):
        """E of each vertex that the light reaches in some frame (a vertex always fully
        shadowed, inside the mesh, has no relative error)."""
        lit = self.energy > 1e-9 * self.energy.mean()
        return np.sqrt(self.squared[name][lit] / self.energy[lit])


def recorded_spans(character, key, asset):
    """The clip spans the asset records under ``key`` (training_clips or validation_clips),
    or None when it records none. A garbled record is an EvaluationError naming the asset
    and the key: no option the user gave is at fault, so the span alone would not say
    where to look."""
    spans = character.metadata.get(key)
    if not spans:
        return None
    where = f"{asset}: metadata.{key}"
    if not isinstance(spans, list):
        raise EvaluationError(f"{where}: must be a list of clip spans, got {type(spans).__name__}")
    for index, span in enumerate(spans):
        if not isinstance(span, str):
            raise EvaluationError(f"{where}[{index}]: must be a clip span (a string), got {type(span).__name__}")
    try:
        return parse_clip_list(",".join(spans))
    except ValueError as exc:  # frames.SpanError
        raise EvaluationError(f"{where}: {exc}") from None


class Evaluation:
    """The data of one run: the characters, the frame sets, their truth and the methods.

    ``evaluate`` runs it end to end; benchmarks use its parts to score other models on
    the same truth.
    """

    def __init__(self, source, asset, options):
        self.source, self.asset_path, self.options = Path(source), Path(asset), options
        self.runtime = open_exported(source, asset, EvaluationError)
        self.character = load_character(source)
        check_exported_from(self.runtime, self.character, source, asset, EvaluationError)
        doc = self.runtime.metadata
        self.order = self.runtime.sh_order
        bake_doc = doc.get("bake", {})
        recorded = {k: bake_doc[k] for k in ("rays", "seed", "directions", "offset") if k in bake_doc}
        self.train_settings = BakeSettings(**{"rays": 256, **recorded, "order": self.order})
        self.truth_settings = replace(self.train_settings, rays=options.gt_rays)
        self.fps = float(bake_doc.get("fps", 30.0))
        self.augmented = int(bake_doc.get("augment", 0))
        if options.dynamic and self.augmented and bake_doc.get("augment_seed") == options.seed:
            raise EvaluationError(f"{asset}: was trained on the dynamic poses of seed {options.seed}; "
                                  "give --seed another value")
        train_spans = options.train or recorded_spans(self.runtime, "training_clips", asset)
        held_spans = options.held_out or recorded_spans(self.runtime, "validation_clips", asset)
        self.train_frames = select_samples(self.character, train_spans, self.fps)
        if len(self.train_frames) < 2:
            raise EvaluationError(f"{asset}: the training clips give {len(self.train_frames)} frame(s) at "
                                  f"{self.fps:g} fps; the baselines need at least two")
        self.scored_training = evenly_spread(len(self.train_frames), options.train_frames)
        self.sample_sets = {"training": [self.train_frames[i] for i in self.scored_training],
                           "held_out": select_samples(self.character, held_spans, 30.0, max_frames=options.max_frames)
                           if held_spans else [],
                           "dynamic": dynamic_samples(self.character, self.train_frames, options.dynamic, options.seed),
                           "walks": walk_samples(self.character, self.train_frames, options.dynamic, options.seed)}
        self.features = PoseFeatures(self.character.skeleton, "matrix")
        self.weights = coefficient_weights(self.order ** 2)
        v, c = self.runtime.mesh.vertex_count, self.order ** 2
        self.mesh_transfer_bytes = v * c * 4  # the seed paper's storage units
        self.training_data_bytes = len(self.train_frames) * self.mesh_transfer_bytes
        self._samples = {}

    def bake(self, frames, settings):
        o = self.options
        return bake(self.character, frames, settings, jobs=o.jobs, cache=o.cache, progress=o.progress)

    def train(self):
        """Bake the training frames and fit the baselines; returns the training bake."""
        o = self.options
        self.training = self.bake(self.train_frames, self.train_settings)
        transfer = self.training.transfer
        groups = [f.clip for f in self.train_frames]
        self.train_features = sample_features(self.character, self.features, self.train_frames)
        self.sums = FitSums(self.train_features, groups, transfer.shape[1], self.order)
        for index, frame_transfer in enumerate(transfer):
            self.sums.add(index, frame_transfer)
        rest = self.bake([PoseSample("rest pose", 0.0, pose=self.character.skeleton.rest_pose())], self.train_settings)
        self.fits = Fits(self.sums, folds=o.folds)
        self.methods = fitted_baselines(o.baselines, self.fits, self.train_features, groups, transfer, rest.transfer[0],
                                        self.character.mesh)
        tuned = evenly_spread(len(self.scored_training), CAPSULE_TUNING_FRAMES)
        self.capsule_scales = tune_capsule_radii(self.methods, [self.set_samples("training")[i] for i in tuned],
                                                 transfer[self.scored_training][tuned])
        model = self.runtime.model
        self.methods["artprt"] = AssetModel(self.runtime, read_asset(self.asset_path).model_bytes,
                                       (model.pose_components, model.vertex_components))
        return self.training

    def truth(self, name):
        """Ground-truth transfer ``(N, V, n²)`` of a frame set (empty when the set is)."""
        frames = self.sample_sets[name]
        if not frames:
            return None
        return self.bake(frames, self.truth_settings).transfer

    def set_samples(self, name):
        """The samples of frame set ``name``, made once (scoring many models reuses them)."""
        if name not in self._samples:
            self._samples[name] = list(self.samples(self.sample_sets[name]))
        return self._samples[name]

    def samples(self, frames):
        """A :class:`Sample` of each frame, in order."""
        pose, rig = self.character.skeleton.rest_pose(), self.character.rig.clone()
        for frame, (positions, normals) in zip(frames, posed_samples(self.character, frames)):
            pose_of(self.character, frame, pose)
            joint_matrices = np.linalg.inv(rig.character_frame(pose)) @ rig.palette(pose)
            yield Sample(self.features.compute(pose), pose.copy(), normals, self.order, positions, joint_matrices)

    def score(self, name, truth, methods=None):
        """Scores of ``methods`` (default: all) on frame set ``name``."""
        methods = self.methods if methods is None else methods
        frames = self.sample_sets[name]
        scores = Scores(truth.shape[1], len(frames))
        for index, kept in enumerate(self.set_samples(name)):
            sample = replace(kept)  # a copy per pass: its lobe, made once, goes when the frame is done
            scores.add_truth(index, truth[index], self.weights)
            for method_name, method in methods.items():
                scores.add(method_name, index, method.transfer(sample), truth[index], self.weights)
        return scores

    def costs(self, methods=None, frames=COST_FRAMES):
        """Each method's median seconds per vertex to give a frame's transfer, on up to
        ``frames`` frames of the first set scored, each on a fresh sample (nothing shared)."""
        methods = self.methods if methods is None else methods
        name = next(n for n in ("held_out", "training") if self.sample_sets[n])
        kept = self.set_samples(name)
        kept = [kept[i] for i in evenly_spread(len(kept), frames)]
        costs = {}
        for method_name, method in methods.items():
            seconds = []
            for sample in kept:
                fresh = replace(sample)
                start = time.perf_counter()
                method.transfer(fresh)
                seconds.append(time.perf_counter() - start)
            costs[method_name] = float(np.median(seconds)) / len(sample.normals)
        return costs

    def storage(self, method):
        """The seed paper's storage columns for a model of ``method.model_bytes``."""
        return {"model_bytes": int(method.model_bytes),
                "percent_of_training_data": 100.0 * method.model_bytes / self.training_data_bytes,
                "percent_of_mesh_transfer": 100.0 * method.model_bytes / self.mesh_transfer_bytes}


def evaluate(source, asset, output, options):
    """Score the asset and the baselines, write ``report.json`` and ``report.html`` into
    the folder ``output``; returns the report (a dict)."""
    from .report import write_report

    output = Path(output)
    if output.exists() and not output.is_dir():
        raise EvaluationError(f"{output}: exists and is not a folder")
    if not output.parent.is_dir():
        raise EvaluationError(f"{output.parent}: no such folder")
    run = Evaluation(source, asset, options)
    if not run.sample_sets["held_out"] and not options.dynamic:
        raise EvaluationError(f"{asset}: records no held-out clips; give --clips or --dynamic")
    training = run.train()
    truths, scores = {}, {}
    for name in SETS:
        truths[name] = run.truth(name)
        if truths[name] is not None:
            scores[name] = run.score(name, truths[name])
    report = summarize(run, training, truths, scores)
    output.mkdir(exist_ok=True)
    write_report(output, report, run, truths, scores)
    return report


def summarize(run, training, truths, scores):
    """The report's numbers: every method's errors on every set, sizes, noise and speed."""
    noise = {}
    if truths["training"] is not None:  # the training bake against the truth on the same frames
        noise = {"rays": run.train_settings.rays,
                 "error": transfer_error(training.transfer[run.scored_training], truths["training"])}
    methods, costs = {}, run.costs()
    for name, method in run.methods.items():
        row = {"label": LABELS.get(name, name), "cost_ns_per_vertex": 1e9 * costs[name]}
        for set_name, set_scores in scores.items():
            row[set_name] = set_scores.summary(name)
        row.update(run.storage(method), components=None if method.components is None else list(method.components))
        if name in PAPER_REDUCTIONS and method.components[1] < PAPER_REDUCTIONS[name][1]:
            row["label"] += f", v′ capped at its rank {method.components[1]}"
        blocks = run.runtime.metadata.get("fit", {}).get("blocks")
        if name == "artprt" and blocks:
            row["blocks"] = blocks
        methods[name] = row
    report = {
        "source": str(run.source), "asset": str(run.asset_path), "character": run.runtime.name,
        "vertices": run.runtime.mesh.vertex_count, "sh_order": run.order, "pose_features": run.features.kind,
        "asset_pose_features": run.runtime.features.kind, "asset_bytes": run.asset_path.stat().st_size,
        "mesh_transfer_bytes": run.mesh_transfer_bytes, "training_data_bytes": run.training_data_bytes,
        "training_frames": len(run.train_frames), "training_rays": run.train_settings.rays,
        "asset_augmented_poses": run.augmented,
        "ground_truth_rays": run.truth_settings.rays, "seed": run.options.seed,
        "frames": {name: len(frames) for name, frames in run.sample_sets.items()},
        "frame_labels": {name: [f.label or f"{f.clip} @ {f.time:g}" for f in frames]
                         for name, frames in run.sample_sets.items()},
        "noise": noise, "methods": methods, "capsule_radius_scales": run.capsule_scales,
        "pose_variances": run.sums.variances.tolist(),
    }
    if run.options.speed_frames and run.runtime.clips:  # the timing samples a clip
        report["speed"] = frame_timings(run.runtime, run.options.speed_frames)
    return report
