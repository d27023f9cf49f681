"""The methods of EVALUATION.md's table, each a way to get a frame's transfer.

Every method answers ``transfer(sample)`` with ``(V, n²)`` float32 in the character
frame, where ``sample`` carries what a runtime would know about the frame: the pose
features (for the baselines' fits and for the asset's own kind) and the skinned normals.
The fitted baselines learn from the training clips the asset was fitted to; the capsule
baselines from the skin alone (``exporter/capsules.py``), posed with the skeleton.
"""

from dataclasses import dataclass, field, replace
from functools import cached_property
from math import pi, sqrt

import numpy as np

from ..runtime.capsules import (cosine_visibility, hidden_directions, hidden_transfer, occluded_sh,
                                sphere_directions)
from ..runtime.sh import clamped_cosine, sh_basis
from .capsules import fit_capsules
from .fit import FitSums, LinearTransferFit, full_model, reduce_vertices
from .metrics import transfer_error

CAPSULE_BASELINES = ("capsule_ao", "static_ao_capsule_ao", "mean_capsule_ao",
                     "capsule_sh", "static_ao_capsule_sh", "mean_capsule_sh",
                     "capsule_traced", "static_ao_capsule_traced", "mean_capsule_traced")
BASELINES = ("unshadowed", "static_ao", "dynamic_ao", "mean", "linear", "pca_8_22", "pca_15_500") + CAPSULE_BASELINES
TRACED_DIRECTIONS = 512  # over the whole sphere: about 256 above each vertex's horizon
RADIUS_SCALES = (0.7, 1.0, 1.3, 1.6, 2.0)  # of the fitted radii, one chosen per base on training frames
PAPER_REDUCTIONS = {"pca_8_22": (8, 22), "pca_15_500": (15, 500)}
LABELS = {"unshadowed": "unshadowed", "static_ao": "static AO", "dynamic_ao": "dynamic AO (K&A 2006)",
          "mean": "mean transfer", "linear": "linear (paper, full)", "pca_8_22": "paper PCA (8, 22)",
          "pca_15_500": "paper PCA (15, 500)", "capsule_ao": "capsule AO",
          "static_ao_capsule_ao": "static AO × capsule AO", "mean_capsule_ao": "mean transfer × capsule AO",
          "capsule_sh": "capsule SH visibility", "static_ao_capsule_sh": "static AO × capsule SH visibility",
          "mean_capsule_sh": "mean transfer × capsule SH visibility",
          "capsule_traced": "capsule visibility, traced",
          "static_ao_capsule_traced": "static AO × capsule visibility, traced",
          "mean_capsule_traced": "mean transfer × capsule visibility, traced", "artprt": "artprt (the asset)"}
_LOBE_DC = sqrt(pi) / 2  # the clamped-cosine lobe's l = 0 coefficient, for any unit normal


@dataclass
class Sample:
    """What a method may know about one frame."""

    features: np.ndarray  # the baselines' pose features (F,)
    pose: object  # the runtime Pose, for the asset
    normals: np.ndarray  # skinned unit normals (V, 3), character frame
    order: int
    positions: np.ndarray = None  # skinned positions (V, 3), character frame
    joint_matrices: np.ndarray = None  # (P, 4, 4) global × inverse bind, character frame
    shared: dict = field(default_factory=dict, init=False, repr=False)  # what methods of one frame share

    @cached_property
    def lobe(self):
        """The unshadowed transfer of the frame: the clamped-cosine lobe of each normal."""
        return clamped_cosine(self.normals, self.order).astype(np.float32)


def ambient_occlusion(transfer):
    """Cosine-weighted ambient occlusion ``(..., V)`` of transfer ``(..., V, n²)``: its
    l = 0 coefficient over the unshadowed lobe's (1 = open)."""
    return transfer[..., 0] / _LOBE_DC


class Unshadowed:
    model_bytes, components = 0, None

    def transfer(self, sample):
        return sample.lobe

    def directional(self, sample, directions, basis):
        """The transfer's value ``(V, D)`` in each of ``directions`` (their SH: ``basis``)."""
        return np.maximum(sample.normals.astype(np.float64) @ directions.T, 0.0)


class StaticAO:
    """AO baked once in the rest pose (the glTF's own node transforms: glTF defines a bind
    pose per skin only, and none for rigid parts), times the lobe of the skinned normal."""

    components = None

    def __init__(self, rest_transfer):
        self.occlusion = ambient_occlusion(rest_transfer)[:, None]
        self.model_bytes = self.occlusion.size * 4

    def transfer(self, sample):
        return self.occlusion * sample.lobe

    def directional(self, sample, directions, basis):
        return self.occlusion * Unshadowed().directional(sample, directions, basis)


class DynamicAO:
    """AO as a ridge-regressed linear function of the pose features (Kontkanen & Aila
    2006), times the lobe; λ cross-validated as the transfer fit's is."""

    def __init__(self, features, groups, transfer, folds):
        sums = FitSums(features, groups, transfer.shape[1], 1)
        for index, frame in enumerate(transfer):
            sums.add(index, ambient_occlusion(frame)[:, None])
        stored = full_model(LinearTransferFit(folds=folds).fit(sums, consume=True), clamped=False)
        self.model, self.model_bytes = stored.fit.model(), stored.bytes
        self.components = (stored.pose_components, None)

    def transfer(self, sample):
        occlusion = np.clip(self.model.evaluate(sample.features), 0.0, 1.0)
        return occlusion * sample.lobe


class Constant:
    """One transfer for every pose: the mean of the training transfer."""

    components = None

    def __init__(self, transfer):
        self.value = transfer
        self.model_bytes = transfer.size * 4

    def transfer(self, sample):
        return self.value

    def directional(self, sample, directions, basis):
        """The transfer in each direction, its negative lobes (ringing) cut off."""
        return np.maximum(self.value.astype(np.float64) @ basis.T, 0.0)


class CapsuleAO:
    """Capsule AO as engines ship it (``runtime/capsules.py``), multiplied onto ``base``:
    the unshadowed lobe alone, or a static transfer, as engines combine it with baked AO."""

    components = None

    def __init__(self, capsules, base):
        self.capsules, self.base = capsules, base
        self.model_bytes = capsules.stored_bytes + base.model_bytes

    def transfer(self, sample):
        key = ("capsule_ao", id(self.capsules))
        if key not in sample.shared:
            ends, radii = self.capsules.posed(sample.joint_matrices)
            sample.shared[key] = cosine_visibility(sample.positions, sample.normals, ends, radii,
                                                   self.capsules.ignored).astype(np.float32)
        return sample.shared[key][:, None] * self.base.transfer(sample)


class CapsuleSH:
    """The capsules' SH visibility in closed form (``runtime.capsules.occluded_sh``):
    what they hide of the unshadowed lobe, times ``base``'s own AO, taken off ``base``."""

    components = None

    def __init__(self, capsules, base, order):
        self.capsules, self.base, self.order = capsules, base, order
        self.model_bytes = capsules.stored_bytes + base.model_bytes

    def transfer(self, sample):
        key = ("capsule_sh", id(self.capsules))
        if key not in sample.shared:
            ends, radii = self.capsules.posed(sample.joint_matrices)
            sample.shared[key] = occluded_sh(sample.positions, sample.normals, ends, radii, self.capsules.ignored,
                                             self.order).astype(np.float32)
        base = self.base.transfer(sample)
        return base - ambient_occlusion(base)[..., None] * sample.shared[key]


class CapsuleTraced:
    """The capsules' visibility traced exactly over ``directions`` spread on the sphere,
    what they hide taken off ``base`` direction by direction: the product of the two
    visibilities, projected to SH (the ceiling of any capsule method)."""

    components = None

    def __init__(self, capsules, base, order, directions=TRACED_DIRECTIONS):
        self.capsules, self.base = capsules, base
        self.model_bytes = capsules.stored_bytes + base.model_bytes
        self.directions = sphere_directions(directions)
        self.basis = sh_basis(self.directions, order)

    def transfer(self, sample):
        key = ("capsule_traced", id(self.capsules), len(self.directions))
        if key not in sample.shared:
            ends, radii = self.capsules.posed(sample.joint_matrices)
            sample.shared[key] = hidden_directions(sample.positions, sample.normals, ends, radii,
                                                   self.capsules.ignored, self.directions)
        hidden = sample.shared[key]
        taken = hidden_transfer(hidden, self.base.directional(sample, self.directions, self.basis), self.basis)
        return (self.base.transfer(sample) - taken).astype(np.float32)


class Model:
    """A TransferModel evaluated on the baselines' features."""

    def __init__(self, model, model_bytes=None, components=None):
        self.model, self.model_bytes, self.components = model, model_bytes, components

    def transfer(self, sample):
        return self.model.evaluate(sample.features)


class AssetModel:
    """The asset's own transfer, as its runtime gives it (in the character frame)."""

    def __init__(self, character, model_bytes, components):
        self.character, self.model_bytes, self.components = character, model_bytes, components

    def transfer(self, sample):
        return self.character.transfer(sample.pose)


def fitted_baselines(names, fit, features, groups, transfer, rest_transfer, mesh):
    """The methods ``names`` (of BASELINES) from the training data: ``fit`` (:class:`fit.Fits`
    of sums over every feature axis), the features ``(N, F)`` and clip of each frame,
    its transfer, and the skinned mesh the capsules are fitted to."""
    methods, sums = {}, fit.sums
    order = round(sqrt(transfer.shape[2]))
    if any(name in CAPSULE_BASELINES for name in names):
        capsules = fit_capsules(mesh)
        bases = {"capsule": Unshadowed(), "static_ao_capsule": StaticAO(rest_transfer),
                 "mean_capsule": Constant(_mean_transfer(sums, transfer.shape[1:]))}

    for name in names:
        if name == "unshadowed":
            methods[name] = Unshadowed()
        elif name == "static_ao":
            methods[name] = StaticAO(rest_transfer)
        elif name == "dynamic_ao":
            methods[name] = DynamicAO(features, groups, transfer, fit.folds)
        elif name == "mean":
            methods[name] = Constant(_mean_transfer(sums, transfer.shape[1:]))
        elif name == "linear":
            full = full_model(fit(None), clamped=False)
            methods[name] = Model(full.fit.model(), model_bytes=full.bytes, components=(full.pose_components, None))
        elif name in PAPER_REDUCTIONS:
            a, v = PAPER_REDUCTIONS[name]
            reduced = reduce_vertices(fit(a), v, clamped=False)
            methods[name] = Model(reduced.runtime_model(), model_bytes=reduced.bytes,
                                  components=(reduced.pose_components, reduced.vertex_components))
        elif name in CAPSULE_BASELINES:
            base, kind = name.rsplit("_", 1)
            methods[name] = (CapsuleAO(capsules, bases[base]) if kind == "ao"
                             else CapsuleSH(capsules, bases[base], order) if kind == "sh"
                             else CapsuleTraced(capsules, bases[base], order))
        else:
            raise ValueError(f"unknown baseline {name!r} (known: {', '.join(BASELINES)})")
    return methods


def tune_capsule_radii(methods, samples, transfer):
    """Give the capsule baselines on each base (the lobe, static AO, the mean transfer)
    the radius scale of RADIUS_SCALES whose capsule AO on that base has the least E on
    training ``samples`` against their ``transfer``: what a user would tune by eye. The
    traced row takes its AO sibling's scale (tracing every candidate costs ~30× more).
    Returns the scale of each base. Methods of one scale share one Capsules, so a frame
    traces it once."""
    chosen, scaled = {}, {}
    for name, method in methods.items():
        if name not in CAPSULE_BASELINES:
            continue
        base_name = name.rsplit("_", 1)[0]
        if base_name not in chosen:
            capsules = method.capsules

            def error(scale):
                trial = CapsuleAO(replace(capsules, radii=capsules.radii * scale), method.base)
                return transfer_error(np.stack([trial.transfer(replace(s)) for s in samples]), transfer)

            chosen[base_name] = min(RADIUS_SCALES, key=error)
        scale = chosen[base_name]
        if scale not in scaled:
            scaled[scale] = replace(method.capsules, radii=method.capsules.radii * scale)
        method.capsules = scaled[scale]
    return chosen


def _mean_transfer(sums, shape):
    return (sums.sum_y / sums.count).reshape(shape).astype(np.float32)
