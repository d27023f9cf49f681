"""The methods of EVALUATION.md's table, each a way to get a frame's transfer.

Every method answers ``transfer(sample)`` with ``(V, n²)`` float32 in the character
frame, where ``sample`` carries what a runtime would know about the frame: the pose
features (for the baselines' fits and for the asset's own kind) and the skinned normals.
The fitted baselines learn from the training clips the asset was fitted to.
"""

from dataclasses import dataclass
from functools import cached_property
from math import pi, sqrt

import numpy as np

from ..runtime.sh import clamped_cosine
from .fit import FitSums, LinearTransferFit, full_model, reduce_vertices

BASELINES = ("unshadowed", "static_ao", "dynamic_ao", "mean", "linear", "pca_8_22", "pca_15_500")
PAPER_REDUCTIONS = {"pca_8_22": (8, 22), "pca_15_500": (15, 500)}
LABELS = {"unshadowed": "unshadowed", "static_ao": "static AO", "dynamic_ao": "dynamic AO (K&A 2006)",
          "mean": "mean transfer", "linear": "linear (paper, full)", "pca_8_22": "paper PCA (8, 22)",
          "pca_15_500": "paper PCA (15, 500)", "artprt": "artprt (the asset)"}
_LOBE_DC = sqrt(pi) / 2  # the clamped-cosine lobe's l = 0 coefficient, for any unit normal


@dataclass
class Sample:
    """What a method may know about one frame."""

    features: np.ndarray  # the baselines' pose features (F,)
    pose: object  # the runtime Pose, for the asset
    normals: np.ndarray  # skinned unit normals (V, 3), character frame
    order: int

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


class StaticAO:
    """AO baked once in the rest pose (the glTF's own node transforms: glTF defines a bind
    pose per skin only, and none for rigid parts), times the lobe of the skinned normal."""

    components = None

    def __init__(self, rest_transfer):
        self.occlusion = ambient_occlusion(rest_transfer)[:, None]
        self.model_bytes = self.occlusion.size * 4

    def transfer(self, sample):
        return self.occlusion * sample.lobe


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


def fitted_baselines(names, fit, features, groups, transfer, rest_transfer):
    """The methods ``names`` (of BASELINES) from the training data: ``fit`` (:class:`fit.Fits`
    of sums over every feature axis), the features ``(N, F)`` and clip of each frame,
    and its transfer."""
    methods, sums = {}, fit.sums

    for name in names:
        if name == "unshadowed":
            methods[name] = Unshadowed()
        elif name == "static_ao":
            methods[name] = StaticAO(rest_transfer)
        elif name == "dynamic_ao":
            methods[name] = DynamicAO(features, groups, transfer, fit.folds)
        elif name == "mean":
            methods[name] = Constant((sums.sum_y / sums.count).reshape(transfer.shape[1:]).astype(np.float32))
        elif name == "linear":
            full = full_model(fit(None), clamped=False)
            methods[name] = Model(full.fit.model(), model_bytes=full.bytes, components=(full.pose_components, None))
        elif name in PAPER_REDUCTIONS:
            a, v = PAPER_REDUCTIONS[name]
            reduced = reduce_vertices(fit(a), v, clamped=False)
            methods[name] = Model(reduced.runtime_model(), model_bytes=reduced.bytes,
                                  components=(reduced.pose_components, reduced.vertex_components))
        else:
            raise ValueError(f"unknown baseline {name!r} (known: {', '.join(BASELINES)})")
    return methods
