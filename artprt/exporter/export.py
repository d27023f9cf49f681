"""glTF → .prt: bake the training frames, fit, reduce, measure, write the asset."""

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..format import SH_CONVENTION
from ..format.codec import prior_tensors
from ..runtime.features import FEATURE_KINDS, PoseFeatures
from ..runtime.sh import MAX_ORDER
from .asset_content import write_character_asset
from .bake import MAX_RAYS, BakedSamples, BakeSettings, one_blas_thread
from .blocks import BLOCK_SIZES, JOINT_BLOCK_SIZES, PROJECTED_POSE_GRID, BlockReduction, block_rows, joint_block_rows
from .fit import (FOLD_SCHEMES, POSE_GRID, FitSums, GlobalReduction, LinearTransferFit, full_model,
                  held_out_clip_errors, reduce_vertices, search_reduction, sketched_error)
from .frames import MAX_FPS, MAX_SAMPLES, ClipSpan, dynamic_samples, fold_group, pose_of, select_samples
from .gltf_import import load_character
from .joint_frames import JointFrameTurn
from .metrics import weighted_squares
from .options import OptionError, one_of, positive, whole
from .prior import PriorTransfers, export_prior
from .stages import StageTimes, stage_clock
from .training import fold_training, fold_transfer

DEFAULT_BUDGET_MB = 1.0
AUGMENT_SEED = 2007  # of the training's dynamic poses; artprt evaluate draws its own from seed 0


@dataclass
class ExportOptions:
    """What ``artprt export`` takes. ``pca``: None (search within the budget or the
    target error), ``"none"`` (the full linear model) or ``(a′, v′)``."""

    train: list = None  # clip spans; None: every clip
    validate: list = None
    order: int = 4
    rays: int = 256
    validate_rays: int = 1024
    fps: float = 30.0
    pca: object = None
    budget_mb: float = None
    target_error: float = None
    ridge: object = "auto"
    features: str = "matrix"
    folds: str = "blocks"
    store_clips: bool = True
    augment: int = None  # dynamic poses made from the training frames and trained on too; None: one per frame
    layout: str = "joint-blocks"  # of the searched model: see LAYOUTS
    prior: str = "capsules"  # the model learns what a capsule prior misses (runtime/prior.py), or "none"

    def __post_init__(self):
        self.order = whole("order", self.order, 1, MAX_ORDER)
        self.rays = whole("rays", self.rays, 1, MAX_RAYS)
        self.validate_rays = whole("validate_rays", self.validate_rays, 1, MAX_RAYS)
        self.fps = positive("fps", self.fps, MAX_FPS, optional=False)
        if self.pca not in (None, "none"):
            if not (isinstance(self.pca, (tuple, list)) and len(self.pca) == 2):
                raise OptionError("pca", f"must be None, 'none' or (a', v'), got {self.pca!r}")
            self.pca = tuple(whole("pca", count, 1) for count in self.pca)
        self.budget_mb = positive("budget_mb", self.budget_mb)
        self.target_error = positive("target_error", self.target_error)
        if self.ridge != "auto" and (isinstance(self.ridge, bool) or not isinstance(self.ridge, (int, float))
                                     or not 0 <= self.ridge < float("inf")):
            raise OptionError("ridge", f"must be auto or a finite number, at least 0, got {self.ridge!r}")
        one_of("features", self.features, FEATURE_KINDS)
        one_of("folds", self.folds, FOLD_SCHEMES)
        self.augment = whole("augment", self.augment, 0, MAX_SAMPLES, optional=True)
        one_of("layout", self.layout, LAYOUTS)
        one_of("prior", self.prior, PRIORS)

    @property
    def joint_frames(self):
        """Whether the model's transfer lives in joint frames (the searched joint-blocks layout)."""
        return self.pca is None and self.layout == "joint-blocks"


# the searched model's layout (FORMAT.md): vertex blocks in the frames of their joints (§3.6),
# vertex blocks in the character frame (§3.5), one vertex basis as the paper (§3.4)
LAYOUTS = ("joint-blocks", "blocks", "global")
PRIORS = ("capsules", "none")


def export(source, output, options, *, jobs=1, executor=None, cache=None, progress=True):
    """Write ``output`` (.prt) from the glTF ``source``; returns the report (a dict)."""
    start, stage = time.perf_counter(), StageTimes()
    with stage("import"):
        character = load_character(source)
        layout = search_layout(options.layout, character.rig)
        settings = BakeSettings(order=options.order, rays=options.rays)
        frames = select_samples(character, options.train, options.fps)
        augment = augmented_poses(options, len(frames))
        frames += dynamic_samples(character, frames, augment, AUGMENT_SEED)
        held = select_samples(character, options.validate, options.fps) if options.validate else None  # fail early
        features = PoseFeatures(character.skeleton, options.features)
        train_features = sample_features(character, features, frames)
    fit_start = time.perf_counter()

    def new_sums():
        return FitSums(train_features, [fold_group(f) for f in frames], character.mesh.vertex_count, options.order,
                       components=components_needed(options))

    def fold_into(sums, prior_transfers):
        return fold_training(character, frames, sums, settings, joint_frames=options.joint_frames, jobs=jobs,
                             executor=executor, cache=cache, progress=progress, times=stage, prior=prior_transfers)

    sums = new_sums()
    static = static_reason(features, sums)
    options = static_options(options, static)
    prior = prior_transfers = None
    if options.prior == "capsules" and not static:
        with stage("prior"):
            prior = export_prior(character, frames, settings, jobs=jobs, cache=cache, progress=progress)
        prior_transfers = PriorTransfers(character, prior, options.order)
    fold = fold_into(sums, prior_transfers)
    with stage("form"):
        forms = held_out_clip_errors(sums, options.folds)
    if prior is not None and forms.get("whole", np.inf) < forms.get("learned", np.inf):
        prior = prior_transfers = None  # held-out clips fare better without it: the model alone, refolded
        sums = new_sums()
        fold = fold_into(sums, None)
    model = choose_model(sums, options, layout, stage)
    bake_seconds = stage.seconds["bake"]  # its own time: the folding between its frames is the fit's
    fit_seconds = time.perf_counter() - fit_start - bake_seconds
    runtime_model = model.runtime_model()
    # cross-validated and training E are in the model's frames (E is the same in either; the
    # mean transfer of joint frames is a better baseline than the character frame's, which
    # the held-out "mean_transfer_validation_error" keeps)
    report = {
        "source": str(source), "output": str(output), "training_frames": len(frames),
        "bake_seconds": round(bake_seconds, 2), "fit_seconds": round(fit_seconds, 2),
        "rays_per_second": fold.rays_traced / bake_seconds if bake_seconds > 0 else 0.0,
        **model.describe(), "ridge": model.fit.ridge_,
        "cross_validation_error": model.fit.cv_error_, "mean_transfer_cv_error": model.fit.cv_["mean_transfer_error"],
        **({"static_transfer": static} if static else {}),
        **held_out_clip_report(forms, prior is not None),
    }
    with stage("training error"):
        report["training_error"] = sketched_error(runtime_model, sums)
    if held is not None:
        with stage("validation"):
            validation = validation_errors(character, held, runtime_model, features, fold.mean_transfer, options,
                                           jobs=jobs, executor=executor, cache=cache, progress=progress,
                                           prior=prior_transfers)
        report.update(validation_frames=len(held), validation_rays=options.validate_rays, **validation)
    with stage("write"):
        metadata = model_metadata(character, options, features, settings, model, report, augment, prior)
        tensors = model.stored()
        if prior is not None:
            c = prior.capsules
            tensors.update(prior_tensors(c.joints, c.ends, c.radii, prior.occlusion, character.mesh.palette_size))
        write_character_asset(character, output, tensors, metadata, clips=options.store_clips)
    report["total_bytes"] = Path(output).stat().st_size
    report["seconds"] = round(time.perf_counter() - start, 2)
    report["stage_seconds"] = stage.rounded()
    return report


def held_out_clip_report(forms, with_prior):
    """The held-out-clip estimates of the form chosen and of the other (``fit.held_out_clip_errors``)."""
    if not forms:
        return {}
    if "whole" not in forms:
        return {"held_out_clip_cv_error": forms["learned"]}
    return {"held_out_clip_cv_error": forms["learned" if with_prior else "whole"], "form_held_out_clip_cv_errors":
            {"capsule prior": forms["learned"], "no prior": forms["whole"]}}


def augmented_poses(options, training_frames):
    """How many dynamic poses the training adds: one per clip frame unless told (the
    measurements that chose it: docs/NOTEBOOK.md, "Augmentation")."""
    return training_frames if options.augment is None else options.augment


def model_metadata(character, options, features, settings, model, report, augment, prior=None):
    """The metadata of the model: how it was made and what it measured."""
    return {
        **({"prior": {"kind": "capsules", "capsules": prior.capsule_count}} if prior is not None else {}),
        "sh": {"order": options.order, "convention": SH_CONVENTION},
        "pose_features": {"kind": features.kind, "count": features.count},
        "fit": {"ridge": model.fit.ridge_, "pose_components": model.pose_components,
                "vertex_components": model.vertex_components, **({"blocks": model.blocks} if model.blocks else {}),
                "encodings": model.tensor_encodings()},
        "bake": {**settings.as_dict(), "fps": options.fps, "augment": augment, "augment_seed": AUGMENT_SEED},
        "training_clips": [str(s) for s in options.train or [ClipSpan(name) for name in character.clips]],
        "validation_clips": [str(s) for s in options.validate or []],
        "errors": {k: report[k] for k in ("training_error", "cross_validation_error", "held_out_clip_cv_error",
                                          "estimated_error", "validation_error") if k in report},
    }


def sample_features(character, features, frames):
    """Pose features ``(N, F)`` of each frame."""
    pose = character.skeleton.rest_pose()
    out = np.empty((len(frames), features.count))
    for row, frame in enumerate(frames):
        features.compute(pose_of(character, frame, pose), out=out[row])
    return out


def components_needed(options):
    """How many principal feature axes the sums must keep for the model asked for."""
    if options.pca == "none":
        return None
    if options.pca is not None:
        return options.pca[0]
    return max(POSE_GRID if options.layout == "global" else PROJECTED_POSE_GRID)


def fitted_model(character, frames, features, transfer, options, layout, times=None):
    """The stored model of ``frames``' baked ``transfer`` (in the character frame, in
    memory), folded run by run as an export folds its bake: what its fit time measures;
    ``times`` (``stages.StageTimes``) takes each stage's seconds."""
    sums = FitSums(features, [fold_group(f) for f in frames], transfer.shape[1], options.order,
                   components=components_needed(options))
    options = static_options(options, sums.components == 0)
    fold_transfer(character, frames, transfer, sums, joint_frames=options.joint_frames, times=times)
    return choose_model(sums, options, layout, times)


def static_options(options, static):
    """The options as the fit takes them: when nothing varies, the full model (no
    feature, so its intercept, the mean transfer) in the character frame, since there
    is nothing to reduce and no joint frame to turn."""
    return replace(options, pca="none") if static else options


def static_reason(features, sums):
    """Why the model is the static transfer (the mean of the training frames), or None
    when some pose feature varies over them and there is something to fit."""
    if sums.components:
        return None
    if features.count == 0:
        return "the skeleton has no joint but its root: no pose features, the transfer is stored static"
    return "no pose feature varies over the training frames: the transfer is stored static"


def choose_model(sums, options, layout, times=None):
    """The stored model (with the fit it came from), as the options ask."""
    stage = stage_clock(times)
    if options.pca == "none":  # the sums are not needed again: the model takes their memory
        with stage("ridge fits"):
            return full_model(LinearTransferFit(ridge=options.ridge, folds=options.folds).fit(sums, consume=True))
    if options.pca is not None:
        a, v = options.pca
        with stage("ridge fits"):
            fit = LinearTransferFit(ridge=options.ridge, pose_components=a, folds=options.folds).fit(sums)
        with stage("build and quantize"):
            return reduce_vertices(fit, v)
    budget = options.budget_mb
    if budget is None and options.target_error is None:
        budget = DEFAULT_BUDGET_MB
    return search_reduction(sums, budget_bytes=None if budget is None else budget * 1e6,
                            target_error=options.target_error, ridge=options.ridge, folds=options.folds,
                            layout=layout, times=times)


def search_layout(name, rig):
    """The layout ``search_reduction`` searches (one of LAYOUTS) for a character's rig."""
    if name == "global":
        return GlobalReduction()
    if name == "blocks":
        return BlockReduction({size: (block_rows(rig.mesh, size), None) for size in BLOCK_SIZES})
    return BlockReduction({size: joint_block_rows(rig, size) for size in JOINT_BLOCK_SIZES})


def validation_errors(character, held, model, features, mean, options, *, jobs=1, executor=None, cache=None,
                      progress=True, prior=None):
    """E of ``model`` (plus ``prior``'s transfer, ``prior.PriorTransfers``, when given)
    and of the ``mean`` transfer (character frame) on the ``held`` frames, baked at the
    validation rays one frame at a time."""
    settings = BakeSettings(order=options.order, rays=options.validate_rays)
    held_features = sample_features(character, features, held)
    turn = JointFrameTurn(character) if options.joint_frames else None
    model_sums, mean_sums = np.zeros(2), np.zeros(2)
    estimate = np.empty((character.mesh.vertex_count, settings.coefficients), dtype=np.float32)
    with one_blas_thread():
        for index, truth in BakedSamples(character, held, settings, jobs=jobs, executor=executor, cache=cache,
                                         progress=progress):
            mean_sums += weighted_squares(mean, truth)
            model.evaluate(held_features[index], out=estimate)
            learned = truth if prior is None else truth - prior(held[index])  # what the model is to give
            squared, _ = weighted_squares(estimate, learned if turn is None else turn(held[index], learned))
            model_sums += (squared, weighted_squares(truth, truth)[1])
    return {"validation_error": float(np.sqrt(model_sums[0] / max(model_sums[1], 1e-300))),
            "mean_transfer_validation_error": float(np.sqrt(mean_sums[0] / max(mean_sums[1], 1e-300)))}
