"""A pose-general prior under the learned model (issue 29, item 2): capsule shadowing
evaluated from the posed skeleton, with the full linear model of the joint angles fitted
to what the capsules miss, against the same linear model alone, the default export and
the capsule baselines.

    python benchmarks/capsule_prior.py [CHARACTER ...] [--priors A,B] [--dynamic 40] [--jobs 2] [--augment]
                                       [--max-frames N] [--clips-asset]

Each character's default asset (out/results/NAME.prt, exported on its standard split as
benchmarks/results.py does, if it is not there) is evaluated as ``artprt evaluate``
would, with the baselines named by ``--priors`` (capsule baselines of
exporter/baselines.py). For each prior P, the full linear model of the matrix features
is fitted by the export's ridge regression (λ by its folds) to T − P on the training
clips' frames, at the asset's rays; a frame's transfer is then P(pose) + the model's,
with the model's features unclamped (the paper's) or clamped to the training boxes
(the runtime's). Scored against 1024-ray truth on held-out clips, dynamic poses and
walks. Prints one JSON object per character and writes them into
benchmarks/results/capsule_prior.json, in place of the same characters' entries.
"""

import argparse
import json
import sys

import numpy as np

from common import ROOT, context, default_export, write_results

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.baselines import CAPSULE_BASELINES, LABELS, Model
from artprt.exporter.evaluate import EvaluateOptions, Evaluation
from artprt.exporter.export import AUGMENT_SEED, ExportOptions, export, sample_features
from artprt.exporter.fit import Fits, FitSums, full_model
from artprt.exporter.frames import dynamic_samples, fold_group, parse_clip_list
from results import CHARACTERS, SPLITS

SCORED = ("held_out", "dynamic", "walks")


class PriorPlusModel:
    """A capsule prior's transfer plus a learned model's correction of it."""

    def __init__(self, prior, model):
        self.prior, self.model = prior, model

    def transfer(self, sample):
        return self.prior.transfer(sample) + self.model.evaluate(sample.features)


def residual_models(run, prior, augment):
    """The full linear model fitted to what ``prior`` misses on the training frames, as the
    paper's (unclamped) and the runtime's (clamped to the training boxes); with
    ``augment``, also on one made pose per clip frame, the export's (its seed, so its
    bake is cached, and folds that hold out clip frames only)."""
    frames, training = list(run.train_frames), run.training.transfer
    if augment:
        made = dynamic_samples(run.character, frames, len(frames), AUGMENT_SEED)
        training = np.concatenate([training, run.bake(made, run.train_settings).transfer])
        frames += made
    features = sample_features(run.character, run.features, frames)
    sums = FitSums(features, [fold_group(f) for f in frames], training.shape[1], run.order)
    for index, sample in enumerate(run.samples(frames)):
        sums.add(index, training[index] - prior.transfer(sample))
    fit = Fits(sums, folds=run.options.folds)(None)
    return {"unclamped": full_model(fit, clamped=False).fit.model(), "clamped": full_model(fit).runtime_model(),
            "lambda": fit.ridge_}


def measure(name, priors, dynamic, jobs, cache, augment, max_frames=None, clips_asset=False):
    folder = ROOT / "out" / "results"
    folder.mkdir(parents=True, exist_ok=True)
    asset = folder / (f"{name}_clips.prt" if clips_asset else f"{name}.prt")
    if not asset.exists():
        if clips_asset:  # the export trained on the clips alone: half the bake of the default's
            export(CHARACTERS[name], asset, ExportOptions(train=parse_clip_list(SPLITS[name][0]),
                                                          validate=parse_clip_list(SPLITS[name][1]), augment=0),
                   jobs=jobs, cache=cache)
        else:
            default_export(CHARACTERS[name], *SPLITS[name], asset, cache, jobs)
    options = EvaluateOptions(dynamic=dynamic, baselines=("linear",) + tuple(priors), speed_frames=0, images=False,
                              progress=False, cache=cache, jobs=jobs, max_frames=max_frames)
    run = Evaluation(CHARACTERS[name], asset, options)
    run.train()
    methods = dict(run.methods)
    linear = full_model(run.fits(None)).runtime_model()
    methods["linear_clamped"] = Model(linear)
    lambdas = {}
    for prior in priors:
        models = residual_models(run, run.methods[prior], augment)
        lambdas[prior] = models.pop("lambda")
        for kind, model in models.items():
            methods[f"{prior}+linear_{kind}"] = PriorPlusModel(run.methods[prior], model)
    errors = {}
    for set_name in SCORED:
        truth = run.truth(set_name)
        if truth is not None:
            scores = run.score(set_name, truth, methods)
            errors[set_name] = {key: scores.summary(key)["error"] for key in methods}
    labels = {key: label(key) for key in methods}
    return {"name": "capsule_prior", "character": name, "training_frames": len(run.train_frames), "augment": augment,
            "asset": asset.name,
            "training_rays": run.train_settings.rays, "frames": {s: len(run.sample_sets[s]) for s in SCORED},
            "capsule_radius_scales": run.capsule_scales, "residual_lambdas": lambdas, "labels": labels,
            "errors": errors, **context()}


def label(key):
    if key == "linear_clamped":
        return "linear (full, clips), clamped to the training boxes"
    if "+linear_" in key:
        prior, kind = key.split("+linear_")
        return f"{LABELS[prior]} + linear of what it misses ({kind})"
    return LABELS.get(key, key)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("characters", nargs="*", default=["Fox", "RobotExpressive"])
    parser.add_argument("--priors", default="static_ao_capsule_ao,capsule_traced,static_ao_capsule_traced")
    parser.add_argument("--dynamic", type=int, default=40)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--max-frames", type=int, help="held-out frames scored, evenly spread (default: all)")
    parser.add_argument("--clips-asset", action="store_true",
                        help="score an export trained on the clips alone (NAME_clips.prt), not the default")
    parser.add_argument("--augment", action="store_true",
                        help="fit the residual on the export's made poses too (one per clip frame)")
    args = parser.parse_args()
    priors = [p for p in args.priors.split(",") if p]
    unknown = [p for p in priors if p not in CAPSULE_BASELINES]
    if unknown:
        sys.exit(f"--priors: {', '.join(unknown)} not among {', '.join(CAPSULE_BASELINES)}")
    cache = BakeCache(default_cache_folder())
    results = []
    for name in args.characters:
        results.append(measure(name, priors, args.dynamic, args.jobs, cache, args.augment, args.max_frames,
                                args.clips_asset))
        print(json.dumps(results[-1]), flush=True)
    write_results("capsule_prior", merged(results))


def merged(results):
    """The results file's entries with these characters' (with or without ``--augment``)
    replaced: one run per character fits the 2-core machine better than one long run."""
    path = ROOT / "benchmarks" / "results" / "capsule_prior.json"
    fresh = {(r["character"], r.get("augment", False)) for r in results}
    old = json.loads(path.read_text()) if path.exists() else []
    kept = [r for r in old if (r["character"], r.get("augment", False)) not in fresh]
    return kept + results


if __name__ == "__main__":
    main()
