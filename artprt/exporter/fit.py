"""Transfer as a regularized linear function of the pose, and its reductions.

After Nowrouzezahrai et al. 2007: every vertex's transfer vector is fitted, in closed
form, as a linear function of the pose features; the features may first be reduced by
PCA (a → a′) and the fitted model by one shared vertex basis (v → v′).

- :class:`FitSums` holds what the fit needs, accumulated frame by frame, so training
  data never has to be in memory at once; sums from several machines add.
- :class:`LinearTransferFit` is the estimator: centred ridge regression on the
  features' principal coordinates, λ chosen by cross-validation that holds out time
  blocks of every clip (or whole clips).
  Cross-validation runs on a CountSketch of each frame's weighted transfer (2048
  numbers a frame), which keeps every residual norm to a few percent at no memory cost.
- :func:`reduce_vertices` and :func:`search_reduction` give the stored model.

Errors are EVALUATION.md's E: band weights w_l = 1/(l + 1)², relative to Σ w T².
"""

from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ..format.codec import model_arrays, model_bytes, model_tensors, tensor_name
from ..runtime.transfer_model import TransferModel, model_from_tensors
from .frames import evenly_spread
from .metrics import band_weights, coefficient_weights
from .stages import stage_clock

SKETCH_SIZE = 2048
TRAINING_ERROR_FRAMES = 512  # training frames the export's training E is measured on, at most
BOX_MARGIN = 1e-5  # of a training box's width and size, beyond float32's rounding in any batch order
RANK_TOLERANCE = 1e-10  # feature axes with less variance than this × the largest do not vary
RIDGE_GRID = np.logspace(-6, 1, 29)  # λ in units of the mean pose-feature variance
MIN_FOLDS = 3
FOLD_SCHEMES = ("blocks", "clips")  # held-out sets: time blocks of each clip, or whole clips
BLOCK_FOLDS = 4
_BATCH = 32


class SampleSums:
    """What some training frames (``indices``, rows of the features) add to the fit's
    sums: Σ y aᵀ on the principal coordinates ``coords`` of those frames, Σ y, Σ w y²
    and each frame's CountSketch. Made by :meth:`FitSums.part` and folded wherever the
    frames were baked (it pickles without its hashing, which its seed remakes), then
    merged into the whole in a fixed order, so every machine count gives the same sums.
    """

    def __init__(self, indices, coords, vertex_count, order, sketch_size=SKETCH_SIZE, seed=0):
        self.indices = np.asarray(indices, dtype=np.int64)
        self.coords = np.asarray(coords, dtype=np.float32)
        self.vertex_count, self.order, self.sketch_size, self.seed = vertex_count, order, sketch_size, seed
        self.size = vertex_count * order * order
        self.moments = None  # (V, n², 1 + components) float32, made by the first frame
        self.sum_y = np.zeros(self.size)
        self.sum_yy = 0.0  # Σ w y² (of each frame's reference: see add)
        self.sketches = np.zeros((len(self.indices), sketch_size))
        self.energies = np.zeros(len(self.indices))  # each frame's reference, sketched: Σ sketch²
        self.whole_sketches = None  # each frame's reference's sketch, once one differs from its transfer
        self.added = np.zeros(len(self.indices), dtype=bool)
        self._row = {int(index): row for row, index in enumerate(self.indices)}
        self._pending = []

    def add(self, index, transfer, reference=None):
        """Frame ``index`` has this transfer ``(V, n²)``. ``reference``: the whole transfer
        when ``transfer`` is only the part a model learns (what a prior misses), so that
        errors stay relative to the whole (E as EVALUATION.md defines it)."""
        y = np.asarray(transfer, dtype=np.float32).reshape(-1)
        if y.shape != self.sum_y.shape:
            raise ValueError(f"a frame's transfer must be {self.vertex_count} × {self.order ** 2} values")
        row = self._row.get(int(index))
        if row is None:
            raise ValueError(f"frame {index} is not one of these sums' frames")
        if self.added[row]:
            raise ValueError(f"frame {index} was added already")
        weights, _, _ = self.hashing()
        whole = y if reference is None else np.asarray(reference, dtype=np.float32).reshape(-1)
        self.added[row] = True
        self.sum_y += y
        self.sum_yy += float(np.dot(weights, whole.astype(np.float64) ** 2))
        self.sketches[row] = self.sketch(y)
        whole_sketch = self.sketches[row] if reference is None else self.sketch(whole)
        self.energies[row] = float(np.sum(whole_sketch ** 2))
        if reference is not None:
            if self.whole_sketches is None:
                self.whole_sketches = np.zeros_like(self.sketches)
            self.whole_sketches[row] = whole_sketch
        if not self._pending:
            self._batch = np.empty((_BATCH, self.size), dtype=np.float32)  # frames waiting for one product
        self._batch[len(self._pending)] = y
        self._pending.append(row)
        if len(self._pending) == _BATCH:
            self.flush()

    def sketch(self, transfer):
        """The CountSketch ``(sketch_size,)`` of one frame's weighted transfer."""
        _, bucket, sign = self.hashing()
        return np.bincount(bucket, weights=sign * np.asarray(transfer).reshape(-1), minlength=self.sketch_size)

    def hashing(self):
        """Band weights, buckets and signs of the sketch, remade from the seed when needed."""
        return _hashing(self.vertex_count, self.order, self.sketch_size, self.seed)

    def flush(self, block=2048):
        """Fold the frames waiting in the batch into Σ y aᵀ."""
        if not self._pending:
            return self
        if self.moments is None:
            self.moments = np.zeros((self.vertex_count, self.order ** 2, self.coords.shape[1] + 1), dtype=np.float32)
        coords = self.coords[self._pending]
        frames = self._batch[:len(self._pending)]
        c = self.order * self.order
        for lo in range(0, self.vertex_count, block):  # vertex blocks: no full-size temporary
            hi = min(lo + block, self.vertex_count)
            self.moments[lo:hi, :, 1:] += (frames[:, lo * c:hi * c].T @ coords).reshape(hi - lo, c, -1)
        self._pending, self._batch = [], None
        return self

    def __getstate__(self):
        self.flush()
        return {k: v for k, v in self.__dict__.items() if k != "_batch"}


@lru_cache(maxsize=4)
def _hashing(vertex_count, order, sketch_size, seed):
    size = vertex_count * order * order
    rng = np.random.default_rng(seed)
    weights = np.tile(band_weights(order), vertex_count)
    bucket = rng.integers(0, sketch_size, size)
    sign = rng.choice([-1.0, 1.0], size) * np.sqrt(weights)
    return weights, bucket, sign


class FitSums:
    """Sufficient statistics of the training frames for the fit and its cross-validation.

    The pose features of every training frame are known before anything is baked (they
    come from the clips), so their mean and principal axes are fixed up front and each
    frame's transfer adds into Σ y aᵀ, a = axesᵀ (f − μ), keeping only the ``components``
    leading axes that any later fit may use (every axis along which the features vary,
    for the full linear model). ``moments`` ``(V, n², 1 + components)`` float32 has the
    layout of the model's coefficients, column 0 free for the intercept, so the full
    model can be made in place (``LinearTransferFit.fit(sums, consume=True)``); besides
    it, a CountSketch of 2048 numbers per frame serves cross-validation. Frames may come
    in any order (``add``), or as :class:`SampleSums` of runs of frames folded elsewhere
    (``part``, then ``merge`` in a fixed order).
    """

    def __init__(self, features, groups, vertex_count, order, components=None, sketch_size=SKETCH_SIZE, seed=0):
        self.features = np.asarray(features, dtype=np.float64)
        self.groups = list(groups)
        if len(self.groups) != len(self.features) or len(self.features) < 2:
            raise ValueError("the fit needs at least two training frames, each with a group")
        self.feature_count, self.vertex_count, self.order = self.features.shape[1], vertex_count, order
        self.feature_mean = self.features.mean(axis=0)
        variances, axes = _principal_axes(self.features - self.feature_mean)
        rank = int(np.sum(variances > RANK_TOLERANCE * max(float(variances.max(initial=0.0)), 1e-300)))
        self.complete = components is None or components >= rank  # every varying axis kept
        kept = rank if components is None else min(components, rank)
        self.variances, self.axes = variances[:kept], axes[:, :kept]
        self.scale = max(float(variances.sum()) / max(len(variances), 1), 1e-12)
        self.coords = ((self.features - self.feature_mean) @ self.axes).astype(np.float32)
        self.sketch_size, self.seed = sketch_size, seed
        self.whole = self.part(np.arange(len(self.features)))
        self.consumed = False

    def part(self, indices):
        """Empty :class:`SampleSums` for these frames, to fold and ``merge`` back."""
        return SampleSums(indices, self.coords[np.asarray(indices, dtype=np.int64)], self.vertex_count, self.order,
                         self.sketch_size, self.seed)

    components = property(lambda self: self.axes.shape[1])
    count = property(lambda self: int(self.whole.added.sum()))
    added = property(lambda self: self.whole.added)
    sketches = property(lambda self: self.whole.sketches)
    sum_y = property(lambda self: self.whole.sum_y)
    sum_yy = property(lambda self: self.whole.sum_yy)
    energies = property(lambda self: self.whole.energies)
    whole_sketches = property(lambda self: self.whole.whole_sketches)

    @property
    def moments(self):
        whole = self.whole.flush()
        if whole.moments is None:
            whole.moments = np.zeros((self.vertex_count, self.order ** 2, self.components + 1), dtype=np.float32)
        return whole.moments

    def add(self, index, transfer, reference=None):
        """Frame ``index`` (a row of the features) has this transfer ``(V, n²)`` (and
        ``reference``: :meth:`SampleSums.add`)."""
        self.whole.add(index, transfer, reference)

    def sketch(self, transfer):
        return self.whole.sketch(transfer)

    def merge(self, other):
        """Add ``other``'s frames (a :class:`SampleSums` of these sums, or sums of other
        rows of the same features) to these sums."""
        adopt = not isinstance(other, FitSums)  # a part's moments may be taken as they are, not the sums'
        if not adopt:
            if not np.array_equal(other.features, self.features) or other.components != self.components:
                raise ValueError("sums to merge must come from the same features and components")
            other = other.whole
        whole, part = self.whole.flush(), other.flush()
        if part.coords.shape[1] != self.components or part.vertex_count != self.vertex_count:
            raise ValueError("sums to merge must come from the same features and components")
        rows = part.indices[part.added]
        if np.any(whole.added[rows]):
            raise ValueError("sums to merge must hold different frames")
        if part.moments is not None:
            if whole.moments is None:  # 0 + x is x: the first part is taken as it is
                whole.moments = part.moments if adopt else part.moments.copy()
            else:
                whole.moments += part.moments
        whole.sum_y += part.sum_y
        whole.sum_yy += part.sum_yy
        whole.sketches[rows] = part.sketches[part.added]
        whole.energies[rows] = part.energies[part.added]
        if part.whole_sketches is not None:
            if whole.whole_sketches is None:
                whole.whole_sketches = np.zeros_like(whole.sketches)
            whole.whole_sketches[rows] = part.whole_sketches[part.added]
        whole.added[rows] = True
        return self

    def finished(self):
        """The sums, once every frame is in."""
        if self.consumed:
            raise ValueError("these sums were consumed by a full-model fit")
        self.whole.flush()
        if not self.added.all():
            raise ValueError(f"{int((~self.added).sum())} training frames were never added")
        return self


@dataclass
class LinearTransferFit:
    """Centred ridge regression of transfer on pose features (closed form).

    ``ridge``: "auto" (cross-validated) or λ in units of the mean feature variance;
    ``pose_components``: keep this many principal components of the features (None:
    every one, the seed paper's full linear model). The model's pose coordinates are
    always the features' principal coordinates, so ``pose_basis_`` holds their axes.
    """

    ridge: object = "auto"
    pose_components: int = None
    folds: str = "blocks"
    ridge_grid: np.ndarray = field(default_factory=lambda: RIDGE_GRID.copy())

    def fit(self, sums, consume=False):
        """Fit from ``sums``; ``consume`` lets the full model overwrite the sums' memory
        instead of taking as much again (the sums are then spent)."""
        sums = sums.finished()
        keep = sums.components if self.pose_components is None else min(self.pose_components, sums.components)
        if self.pose_components is None and not sums.complete:
            raise ValueError("the full linear model needs sums over every feature axis (components=None)")
        self.feature_mean_ = sums.feature_mean
        self.scale_ = sums.scale
        self.pose_variances_ = sums.variances[:keep]
        self.pose_basis_ = sums.axes[:, :keep]
        grid = self.ridge_grid if self.ridge == "auto" else np.array([float(self.ridge)])
        self.cv_ = cross_validate(sums.features, sums.sketches, held_out_sets(sums.groups, self.folds), keep, grid,
                                  sums.energies)
        best = int(np.argmin(self.cv_["errors"]))
        self.ridge_ = float(grid[best])
        self.cv_error_ = float(np.sqrt(self.cv_["errors"][best]))
        inverse = (1.0 / np.maximum(self.pose_variances_ + self.ridge_ * self.scale_, 1e-300)).astype(np.float32)
        in_place = consume and keep == sums.components
        self.coefficients_ = sums.moments if in_place else sums.moments[:, :, :keep + 1].copy()
        self.coefficients_[:, :, 1:] *= inverse  # slopes on the principal coordinates
        self.coefficients_[:, :, 0] = (sums.sum_y / sums.count).reshape(self.coefficients_.shape[:2])
        sums.consumed = in_place
        self.shape_ = (sums.vertex_count, sums.order ** 2)
        self.training_energy_ = sums.sum_yy
        self.samples_ = sums.count
        self.training_features_ = sums.features  # (N, F), shared with the sums: the coordinate box
        return self

    @property
    def components_(self):
        return self.coefficients_.shape[2] - 1

    @property
    def intercept_(self):
        return self.coefficients_[:, :, 0].reshape(-1)

    @property
    def weights_(self):
        """Slopes ``(A, D)`` on the principal coordinates."""
        return self.coefficients_[:, :, 1:].reshape(-1, self.components_).T

    def feature_slopes(self):
        """Slopes ``(F, D)`` on the features themselves."""
        return self.pose_basis_ @ self.weights_

    def model(self):
        """The full fitted model, as the runtime evaluates it."""
        return TransferModel(self.coefficients_, self.feature_mean_, self.pose_basis_)

    def predict(self, features):
        """Transfer ``(N, V, C)`` of pose features ``(N, F)``."""
        return self.model().evaluate_batch(features)


def sketched_error(model, sums, batch=32, most=TRAINING_ERROR_FRAMES):
    """E of a runtime ``model`` on the training frames of ``sums``, measured on their
    sketches as the cross-validation is (the frames themselves are not kept), on at most
    ``most`` of them evenly spread: the pass costs V work per frame, and more frames
    than a few hundred no longer move the figure (docs/NOTEBOOK.md, "Fit cost")."""
    rows = evenly_spread(len(sums.features), most)
    squared = energy = 0.0
    for lo in range(0, len(rows), batch):
        chosen = rows[lo:lo + batch]
        for row, estimate in zip(chosen, model.evaluate_batch(sums.features[chosen])):
            truth = sums.sketches[row]
            squared += float(np.sum((sums.sketch(estimate) - truth) ** 2))
            energy += float(sums.energies[row])
    return float(np.sqrt(squared / max(energy, 1e-300)))


def _principal_axes(centred):
    """Sums of squares along the principal axes (descending: the eigenvalues of XᵀX,
    called variances here) and the axes (columns), of centred rows."""
    variances, axes = np.linalg.eigh(centred.T @ centred)
    order = np.argsort(variances)[::-1]
    return np.clip(variances[order], 0.0, None), axes[:, order]


def held_out_clip_errors(sums, folds="blocks"):
    """The held-out-clip E (one whole clip left out at a time; two clips are enough, as
    this estimates extrapolation to an unseen clip, not λ) of the full linear model on
    every pose axis of ``sums``, at the λ its ``folds`` choose: ``{"learned": E}`` of
    the transfer the sums hold and, where that is what a prior misses (the sums keep the
    whole transfer's sketches), ``{"whole": E}`` of the same model fitted to the whole
    transfer without the prior. Empty with fewer than two clips."""
    groups = np.asarray(sums.groups, dtype=object)
    names = [name for name in dict.fromkeys(groups.tolist()) if name is not None]
    if len(names) < 2:
        return {}
    clips = [groups == name for name in names]
    targets = {"learned": sums.sketches, **({"whole": sums.whole_sketches} if sums.whole_sketches is not None else {})}
    errors = {}
    for key, sketches in targets.items():
        tuning = cross_validate(sums.features, sketches, held_out_sets(sums.groups, folds), sums.components,
                                RIDGE_GRID, sums.energies)
        ridge = RIDGE_GRID[int(np.argmin(tuning["errors"]))]
        clip = cross_validate(sums.features, sketches, clips, sums.components, np.array([ridge]), sums.energies)
        errors[key] = float(np.sqrt(clip["errors"][0]))
    return errors


def held_out_sets(groups, scheme="blocks", blocks=BLOCK_FOLDS):
    """Boolean masks of the frames each fold holds out.

    ``"blocks"`` (the default): every clip is cut into ``blocks`` contiguous time
    blocks and fold b holds out block b of every clip, so a fold never sees its own
    frames' neighbours. ``"clips"``: one fold per clip (contiguous blocks when there
    are fewer than three clips). Whole clips can be so unlike each other that they pick
    a λ far too smooth (docs/NOTEBOOK.md, "Cross-validation folds").

    Frames of group None (the augmenter's poses, ``frames.fold_group``) are trained on
    in every fold and held out in none: λ is chosen for poses of the clips, which is what
    the clips a user plays are, with the augmented poses as data (docs/NOTEBOOK.md,
    "Extrapolation"). Without any clip frame, they are held out like a clip's.
    """
    if scheme not in FOLD_SCHEMES:
        raise ValueError(f"cross-validation folds must be one of {', '.join(FOLD_SCHEMES)}, got {scheme!r}")
    groups = np.asarray(groups, dtype=object)
    names = [name for name in dict.fromkeys(groups.tolist()) if name is not None] or [None]
    if scheme == "clips" and len(names) >= MIN_FOLDS:
        return [groups == name for name in names]
    block = np.full(len(groups), -1, dtype=np.int64)
    for name in names:
        members = np.flatnonzero(groups == name)
        block[members] = np.arange(len(members)) * blocks // max(len(members), 1)
    return [block == b for b in range(blocks) if np.any(block == b)]


def cross_validate(features, sketches, held_out, components, grid, energies=None):
    """Held-out relative squared error (E²) for every λ of ``grid`` at once, and the
    mean transfer's E, relative to the held-out frames' ``energies`` (their sketches'
    own when None).

    Per fold the features' principal axes make the ridge diagonal, so the residual
    ‖E₀ − L D Z‖² = ‖E₀‖² − 2 dᵀu + dᵀ(G ∘ ZZᵀ)d is O(A²) per λ after one set of products.
    """
    errors = np.zeros(len(grid))
    mean_only = total = 0.0
    for held in held_out:
        train = ~held
        if train.sum() < 2:
            continue
        mu = features[train].mean(axis=0)
        variances, axes = _principal_axes(features[train] - mu)
        scale = max(float(variances.sum()) / max(len(variances), 1), 1e-12)
        axes, variances = axes[:, :components], variances[:components]
        coords_train = np.where(train[:, None], (features - mu) @ axes, 0.0)  # held rows weigh nothing
        mean_sketch = train.astype(np.float64) @ sketches / train.sum()
        z = coords_train.T @ sketches  # (A, r); the coordinates are centred over the training rows
        coords_held = (features[held] - mu) @ axes
        residual = sketches[held] - mean_sketch
        gram = coords_held.T @ coords_held
        u = np.sum((coords_held.T @ residual) * z, axis=1)
        zz = z @ z.T
        base = float(np.sum(residual**2))
        for i, ridge in enumerate(grid):
            d = 1.0 / np.maximum(variances + ridge * scale, 1e-300)
            errors[i] += base - 2.0 * d @ u + d @ (gram * zz) @ d
        mean_only += base
        total += float(np.sum(sketches[held] ** 2)) if energies is None else float(np.sum(energies[held]))
    total = max(total, 1e-300)
    return {"grid": np.asarray(grid), "errors": np.clip(errors / total, 0.0, None),
            "mean_transfer_error": float(np.sqrt(mean_only / total))}


@dataclass
class ReducedModel:
    """A model ready to store: the asset's ``group`` of it (``model``, ``blocks`` or
    ``joint_blocks``), its arrays and encodings by field (``basis``, ...), bytes and
    estimated error; ``blocks`` describes a model of vertex blocks (None: one vertex basis)."""

    group: str
    arrays: dict
    encodings: dict
    pose_components: int
    vertex_components: int
    estimated_error: float
    truncation_error: float
    fit: object = None  # the LinearTransferFit it came from
    blocks: dict = None
    clamped: bool = True  # stores the boxes of its training poses' features and coordinates (FORMAT.md §3.4)
    _stored: dict = field(default=None, repr=False, compare=False)

    def stored(self):
        """The tensors as the asset stores them (encoded once; index tensors as they are),
        with the training poses' boxes when ``clamped``."""
        if self._stored is None:
            tensors = model_tensors(self.group, self.arrays, self.encodings)
            if self.clamped:
                boxes = training_ranges(model_arrays(tensors)[1], self.fit.training_features_)
                tensors.update(model_tensors(self.group, boxes, {}))
            self._stored = tensors
        return self._stored

    @property
    def bytes(self):
        floats = {name: a.shape for name, a in self.arrays.items() if a.dtype.kind not in "iu"}
        if self.clamped:
            floats.update(range_shapes(len(self.arrays["feature_mean"]), self.pose_components))
        return model_bytes(self.group, floats, self.encodings) + sum(
            a.nbytes for a in self.arrays.values() if a.dtype.kind in "iu")

    def describe(self):
        """What was chosen, as the export reports it."""
        return {"pose_components": self.pose_components, "vertex_components": self.vertex_components,
                **({"blocks": dict(self.blocks)} if self.blocks else {}),
                "encodings": self.tensor_encodings(), "model_bytes": self.bytes,
                "estimated_error": self.estimated_error}

    def tensor_encodings(self):
        """The encodings by tensor name, as the asset's metadata and the report give them."""
        return {tensor_name(self.group, f): e for f, e in self.encodings.items()}

    def runtime_model(self):
        return model_from_tensors(self.stored())


def training_ranges(stored, features):
    """The boxes (lows, highs) float32 of the training poses' features ``(2, F)`` and
    principal coordinates ``(2, A)``, by field; the coordinates computed as the runtime
    computes a pose's (float32, from ``stored``: the model's arrays as the asset decodes
    them, ``codec.model_arrays``), both widened by a hair
    (:func:`_widened_box`) so that no training pose is clamped. The runtime answers a pose
    outside them as a pose within them instead of extrapolating linearly
    (docs/NOTEBOOK.md, "Extrapolation")."""
    features = np.asarray(features, dtype=np.float32)
    coordinates = features - stored["feature_mean"]
    if "pose_basis" in stored:
        coordinates = coordinates @ stored["pose_basis"]
    return {"feature_range": _widened_box(features), "coordinate_range": _widened_box(coordinates)}


def range_shapes(features, coordinates):
    """The shapes of the boxes :func:`training_ranges` stores, for counting bytes."""
    return {"feature_range": (2, features), "coordinate_range": (2, coordinates)}


def _widened_box(rows, margin=BOX_MARGIN):
    """Lows and highs of ``rows``, widened by ``margin`` of each one's width and size, so
    that the float32 rounding of another batch order never clamps a training pose."""
    low, high = rows.min(axis=0), rows.max(axis=0)
    widen = margin * ((high - low) + np.maximum(np.abs(low), np.abs(high)))
    return np.stack([low - widen, high + widen]).astype(np.float32)


def full_model(fit, encoding="F32", clamped=True):
    """The seed paper's full linear model: coefficients (V, C, A+1) on every principal
    coordinate along which the features vary, no vertex basis; with the training poses'
    boxes when ``clamped`` (the paper's has none)."""
    arrays = {"feature_mean": fit.feature_mean_, "pose_basis": fit.pose_basis_, "coefficients": fit.coefficients_}
    return ReducedModel("model", arrays, {"coefficients": encoding}, fit.components_, fit.shape_[0],
                        fit.cv_error_, 0.0, fit, clamped=clamped)


def vertex_spectrum(fit):
    """Weighted SVD of the fitted model over vertices: (weighted model matrix, σ, right
    singular vectors as rows, column weights).

    Columns are weighted by √w_l and by the spread of each pose coordinate over the
    training frames (√N for the constant, √(sum of squares) for a principal coordinate;
    they are centred and uncorrelated there), so dropping a singular value σ changes
    the model's own predictions on the training frames by σ² of weighted squared error:
    the cut is optimal for E against the full fit's predictions.
    """
    v, c = fit.shape_
    spread = np.sqrt(np.concatenate([[fit.samples_], fit.pose_variances_]))
    column = np.sqrt(coefficient_weights(c))[:, None] * spread[None, :]
    matrix = (fit.coefficients_ * column.astype(np.float32)).reshape(v, -1)
    gram = (matrix.T @ matrix).astype(np.float64)
    values, vectors = np.linalg.eigh(gram)
    order = np.argsort(values)[::-1]
    sigma = np.sqrt(np.clip(values[order], 0.0, None))
    right = vectors[:, order].T
    return matrix, sigma, right, column


def reduce_vertices(fit, vertex_components, encodings=None, spectrum=None, clamped=True):
    """The paper's PCA over vertices: ``vertex_basis (V, K)`` and ``coefficients
    (K, C, A+1)``, one shared basis for all vertices; with the training poses' boxes
    when ``clamped`` (the paper's has none)."""
    matrix, sigma, right, column = spectrum or vertex_spectrum(fit)
    k = min(vertex_components, len(sigma))
    v, c = fit.shape_
    directions = right[:k]  # (K, C(A+1)), orthonormal rows
    basis = matrix @ directions.T  # (V, K) = U_K σ_K
    norms = np.linalg.norm(basis, axis=0)
    norms[norms == 0] = 1.0
    basis /= norms
    coefficients = (directions * norms[:, None]).reshape(k, c, -1) / np.where(column > 0, column, 1.0)[None]
    tail = float(np.sum(sigma[k:] ** 2))
    truncation = np.sqrt(tail / fit.training_energy_)
    arrays = {"feature_mean": fit.feature_mean_, "pose_basis": fit.pose_basis_, "coefficients": coefficients,
              "vertex_basis": basis}
    estimated = float(np.hypot(fit.cv_error_, truncation))
    return ReducedModel("model", arrays, dict(encodings or {}), fit.components_, k, estimated, float(truncation), fit,
                        clamped=clamped)


POSE_GRID = (4, 6, 8, 12, 16, 24, 32)
VERTEX_GRID = (4, 8, 12, 16, 22, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024)
ENCODING_CHOICES = (
    {"vertex_basis": "F32", "coefficients": "F32"},
    {"vertex_basis": "F16", "coefficients": "F16"},
    {"vertex_basis": "I8", "coefficients": "F16"},
    {"vertex_basis": "I8", "coefficients": "I8"},
)
SHORTLIST = 8  # candidates whose quantization is measured once one meets the ask


class Fits:
    """The fit at each a′ (None: every axis), made when first asked for. With
    ``latest_only`` just the last one is kept, so a search's memory stays one fit's
    (a request for another a′ then refits). ``times`` (``stages.StageTimes``) takes the
    fits' seconds as ``"ridge fits"``."""

    def __init__(self, sums, ridge="auto", folds="blocks", latest_only=False, times=None):
        self.sums, self.ridge, self.folds, self.latest_only, self._fits = sums, ridge, folds, latest_only, {}
        self.stage = stage_clock(times)

    @property
    def held(self):
        """The a′ whose fits are kept now (no refit for them)."""
        return set(self._fits)

    def __call__(self, components):
        if components not in self._fits:
            if self.latest_only:
                self._fits.clear()
            with self.stage("ridge fits"):
                self._fits[components] = LinearTransferFit(ridge=self.ridge, pose_components=components,
                                                           folds=self.folds).fit(self.sums)
        return self._fits[components]


class Candidate(NamedTuple):
    """A model of a layout's grid before it is built: its estimated ``error`` (before
    quantization), its ``bytes``, the layout's ``key`` (a′ first: (a′, v′) for
    :class:`GlobalReduction`, (a′, block size, r, k) for ``blocks.BlockReduction``)
    and its ``encodings``."""

    error: float
    bytes: int
    key: tuple
    encodings: dict


class GlobalReduction:
    """The paper's layout: one vertex basis (``model/``), searched over a′, v′ and
    quantization."""

    def __init__(self, pose_grid=POSE_GRID, vertex_grid=VERTEX_GRID, encodings=ENCODING_CHOICES):
        self.pose_grid, self.vertex_grid, self.encodings = pose_grid, vertex_grid, encodings
        self._spectrum = (None, None)

    def candidates(self, fits):
        """The :class:`Candidate` of every model of the grid."""
        sums = fits.sums
        for a in (a for a in self.pose_grid if a <= sums.components):
            fit = fits(a)
            sigma = vertex_spectrum(fit)[1]
            tails = np.concatenate([np.cumsum((sigma**2)[::-1])[::-1], [0.0]])
            for k in (k for k in self.vertex_grid if k <= len(sigma)):
                error = float(np.hypot(fit.cv_error_, np.sqrt(tails[k] / fit.training_energy_)))
                shapes = {"feature_mean": (sums.feature_count,), "pose_basis": (sums.feature_count, a),
                          "vertex_basis": (sums.vertex_count, k), "coefficients": (k, sums.order ** 2, a + 1),
                          **range_shapes(sums.feature_count, a)}
                for choice in self.encodings:
                    yield Candidate(error, model_bytes("model", shapes, choice), (a, k), choice)

    def refine(self, fits, candidates):
        """The candidates with their exact errors: these are exact already."""
        return list(candidates)

    def build(self, fits, key, choice):
        """The model of a candidate, its quantization error measured."""
        a, k = key
        fit = fits(a)
        if self._spectrum[0] is not fit:
            self._spectrum = (fit, vertex_spectrum(fit))
        spectrum = self._spectrum[1]
        model = reduce_vertices(fit, k, choice, spectrum)
        model.estimated_error = float(np.hypot(model.estimated_error, quantization_error(model, fit, spectrum)))
        return model


def search_reduction(sums, budget_bytes=None, target_error=None, ridge="auto", folds="blocks", layout=None,
                     times=None):
    """The smallest estimated error within ``budget_bytes``, or the smallest model
    within ``target_error``, over the ``layout``'s grid (default
    :class:`GlobalReduction`; ``blocks.BlockReduction`` for vertex blocks).

    The estimate is √(CV error² + truncation error² + quantization error²): the first
    two come from every candidate's cross-validation and singular values, the last is
    measured, by decoding, on the few best candidates only. A layout may give lower
    bounds of the truncation first; only the candidates that their bounds cannot rule
    out are made exact (``layout.refine``), so the choice is the one an exact search
    makes. ``times`` (``stages.StageTimes``) takes the seconds of the ridge fits, of the
    candidates' spectra and of building and quantizing the shortlist.
    """
    if (budget_bytes is None) == (target_error is None):
        raise ValueError("give exactly one of budget_bytes and target_error")
    layout = GlobalReduction() if layout is None else layout
    stage = stage_clock(times)
    fits = Fits(sums, ridge, folds, latest_only=True, times=times)
    with stage("candidates"):
        candidates = list(layout.candidates(fits))
        if budget_bytes is not None:
            shortlist = _best_within(layout, fits, [c for c in candidates if c.bytes <= budget_bytes])
    if budget_bytes is not None:
        if not shortlist:
            raise ValueError(f"no reduction fits {budget_bytes:,.0f} bytes of model")
        with stage("build and quantize"):
            return _most_accurate_built(layout, fits, shortlist)
    within = _smallest_within(layout, fits, [c for c in candidates if c.error <= target_error], target_error, stage)
    with stage("build and quantize"):
        return _smallest_built(layout, fits, within, target_error)


def _best_within(layout, fits, candidates):
    """The SHORTLIST candidates of least exact error (then fewest bytes), in that order.

    The candidates' errors are lower bounds: the best SHORTLIST by bound are made exact,
    then every other whose bound does not exceed the SHORTLIST-th exact error; nothing
    left can be better."""
    by_bound = sorted(candidates, key=lambda c: (c.error, c.bytes))
    exact = layout.refine(fits, by_bound[:SHORTLIST])
    if len(exact) == SHORTLIST:
        threshold = sorted(c.error for c in exact)[-1]
        exact += layout.refine(fits, [c for c in by_bound[SHORTLIST:] if c.error <= threshold])
    return sorted(exact, key=lambda c: (c.error, c.bytes))[:SHORTLIST]


def _smallest_within(layout, fits, candidates, target_error, stage, batch=4 * SHORTLIST):
    """The candidates whose exact error is within ``target_error``, fewest bytes first
    (then least error), made exact a batch at a time as the caller walks down them (a
    batch ends with all of its last byte count, so ties are ordered as a whole)."""
    by_bytes = sorted(candidates, key=lambda c: (c.bytes, c.error))
    start = 0
    while start < len(by_bytes):
        end = min(start + batch, len(by_bytes))
        while end < len(by_bytes) and by_bytes[end].bytes == by_bytes[end - 1].bytes:
            end += 1
        with stage("candidates"):
            exact = layout.refine(fits, by_bytes[start:end])
        yield from sorted((c for c in exact if c.error <= target_error), key=lambda c: (c.bytes, c.error))
        start = end


def _most_accurate_built(layout, fits, shortlist):
    """The most accurate of the shortlist once built and quantized (the smaller within
    0.5 %). Built a′ by a′ and (for blocks) R by R, so fits and spectra are made once;
    compared in the shortlist's order."""
    built = {}
    for i in sorted(range(len(shortlist)), key=lambda i: shortlist[i].key):
        built[i] = layout.build(fits, shortlist[i].key, shortlist[i].encodings)
    best = None
    for i in sorted(range(len(shortlist)), key=lambda i: shortlist[i].key[0]):
        best = _more_accurate(best, built[i])
    return best


def _smallest_built(layout, fits, within, target_error):
    """The smallest model within ``target_error`` once quantized, down the candidates
    within it (fewest bytes first), until one has met it and SHORTLIST are built."""
    best, evaluated = None, 0
    for candidate in within:
        if best is not None and evaluated >= SHORTLIST:
            break
        model = layout.build(fits, candidate.key, candidate.encodings)
        evaluated += 1
        if model.estimated_error <= target_error:
            best = _smaller(best, model)
    if best is None:
        raise ValueError(f"no reduction reaches E = {target_error}" if evaluated == 0
                         else f"no reduction reaches E = {target_error} once quantized")
    return best


def _smaller(best, model):
    """The smaller model (the lower error between equal sizes): what a target error asks."""
    if best is None or (model.bytes, model.estimated_error) < (best.bytes, best.estimated_error):
        return model
    return best


def _more_accurate(best, model, tolerance=0.005):
    """The lower error, the smaller model when errors are within 0.5 %: what a budget asks."""
    if best is None:
        return model
    if model.estimated_error < best.estimated_error * (1 - tolerance):
        return model
    if model.estimated_error <= best.estimated_error * (1 + tolerance) and model.bytes < best.bytes:
        return model
    return best


def quantization_error(model, fit, spectrum, chunk=1024):
    """Relative training error that storing ``model`` under its encodings adds,
    summed a block of vertices at a time."""
    if all(e == "F32" for e in model.encodings.values()):
        return 0.0
    k = model.vertex_components
    decoded = model.runtime_model()
    exact_basis = model.arrays["vertex_basis"]
    exact = model.arrays["coefficients"].reshape(k, -1)
    stored = decoded.coefficients.reshape(k, -1)
    column = spectrum[3].reshape(-1).astype(np.float32)
    squared = 0.0
    for lo in range(0, len(exact_basis), chunk):
        rows = slice(lo, lo + chunk)
        difference = decoded.vertex_basis[rows] @ stored - exact_basis[rows] @ exact
        squared += float(np.sum((difference * column) ** 2, dtype=np.float64))
    return float(np.sqrt(squared / fit.training_energy_))
