"""Transfer as a regularized linear function of the pose, and its reductions.

After Nowrouzezahrai et al. 2007: every vertex's transfer vector is fitted, in closed
form, as a linear function of the pose features; the features may first be reduced by
PCA (a → a′) and the fitted model by one shared vertex basis (v → v′).

- :class:`FitSums` holds what the fit needs, accumulated frame by frame, so training
  data never has to be in memory at once; sums from several machines add.
- :class:`LinearTransferFit` is the estimator: centred ridge regression on the (PCA'd)
  features, λ chosen by cross-validation over whole clips (or contiguous time blocks).
  Cross-validation runs on a CountSketch of each frame's weighted transfer (2048
  numbers a frame), which keeps every residual norm to a few percent at no memory cost.
- :func:`reduce_vertices` and :func:`search_reduction` give the stored model.

Errors are EVALUATION.md's E: band weights w_l = 1/(l + 1)², relative to Σ w T².
"""

from dataclasses import dataclass, field

import numpy as np

from ..format.quantize import decode, encode
from ..runtime.transfer_model import TransferModel
from .metrics import band_weights

SKETCH_SIZE = 2048
RIDGE_GRID = np.logspace(-6, 1, 29)  # λ in units of the mean pose-feature variance
MIN_FOLDS = 3
BLOCK_FOLDS = 4
_BATCH = 32


class FitSums:
    """Sufficient statistics of the training frames for the fit and its cross-validation.

    ``add(features, transfer, group)`` takes one frame; ``merge`` adds another
    machine's sums. The pose features of every frame are known before any baking (they
    come from the clips), so their mean is given up front and Σ (f − μ) yᵀ is summed
    directly, in float32: features × vertices × n² numbers, plus a few thousand per frame.
    """

    def __init__(self, feature_mean, vertex_count, order, sketch_size=SKETCH_SIZE, seed=0):
        self.feature_mean = np.asarray(feature_mean, dtype=np.float64)
        self.feature_count, self.vertex_count, self.order = len(self.feature_mean), vertex_count, order
        size = vertex_count * order * order
        self.count = 0
        self.sum_y = np.zeros(size)
        self.sum_fy = np.zeros((self.feature_count, size), dtype=np.float32)  # Σ (f − μ) yᵀ
        self.sum_yy = 0.0  # Σ w y²
        self.features, self.groups, self.sketches = [], [], []
        rng = np.random.default_rng(seed)
        self._weights = np.tile(band_weights(order), vertex_count)
        self._bucket = rng.integers(0, sketch_size, size)
        self._sign = rng.choice([-1.0, 1.0], size) * np.sqrt(self._weights)
        self._sketch_size = sketch_size
        self._pending_f, self._pending_y = [], []

    def add(self, features, transfer, group):
        y = np.asarray(transfer, dtype=np.float32).reshape(-1)
        if y.shape != self.sum_y.shape or np.shape(features) != (self.feature_count,):
            raise ValueError(f"a frame must have {self.feature_count} features and "
                             f"{self.vertex_count} × {self.order ** 2} transfer values")
        self.count += 1
        self.sum_y += y
        self.sum_yy += float(np.dot(self._weights, y.astype(np.float64) ** 2))
        self.features.append(np.asarray(features, dtype=np.float64))
        self.groups.append(group)
        self.sketches.append(np.bincount(self._bucket, weights=self._sign * y, minlength=self._sketch_size))
        self._pending_f.append(self.features[-1] - self.feature_mean)
        self._pending_y.append(y)
        if len(self._pending_f) == _BATCH:
            self._flush()

    def _flush(self):
        if self._pending_f:
            self.sum_fy += np.array(self._pending_f, dtype=np.float32).T @ np.array(self._pending_y)
            self._pending_f, self._pending_y = [], []

    def merge(self, other):
        """Add ``other``'s frames (same sizes, feature mean and seed) to these sums."""
        if not np.array_equal(other.feature_mean, self.feature_mean):
            raise ValueError("sums to merge must share their feature mean")
        self._flush()
        other._flush()
        self.count += other.count
        self.sum_y += other.sum_y
        self.sum_fy += other.sum_fy
        self.sum_yy += other.sum_yy
        self.features += other.features
        self.groups += other.groups
        self.sketches += other.sketches
        return self

    def finished(self):
        self._flush()
        return self

    @property
    def feature_matrix(self):
        return np.array(self.features).reshape(-1, self.feature_count)

    @property
    def sketch_matrix(self):
        return np.array(self.sketches).reshape(-1, self._sketch_size)

    def project(self, matrix, mean):
        """``matrix`` · Σ (f − mean)(y − ȳ)ᵀ for the data's own feature ``mean``, without
        copying the sums: Σ (f − mean) yᵀ = Σ (f − μ) yᵀ − (mean − μ) Σ yᵀ."""
        shift = matrix @ (mean - self.feature_mean)
        out = matrix.astype(np.float32) @ self.sum_fy
        out -= np.outer(shift, self.sum_y).astype(np.float32)
        return out


@dataclass
class LinearTransferFit:
    """Centred ridge regression of transfer on pose features (closed form).

    ``ridge``: "auto" (cross-validated) or λ in units of the mean feature variance;
    ``pose_components``: keep this many principal components of the features (None:
    all, and no pose basis is stored).
    """

    ridge: object = "auto"
    pose_components: int = None
    folds: str = "blocks"
    ridge_grid: np.ndarray = field(default_factory=lambda: RIDGE_GRID.copy())

    def fit(self, sums):
        sums = sums.finished()
        if sums.count < 2:
            raise ValueError("the fit needs at least two training frames")
        x = sums.feature_matrix
        self.feature_mean_ = x.mean(axis=0)
        variances, basis = _principal_axes(x - self.feature_mean_)
        self.scale_ = max(float(variances.sum()) / max(len(variances), 1), 1e-12)
        keep = len(variances) if self.pose_components is None else min(self.pose_components, len(variances))
        self.pose_variances_ = variances[:keep]
        self.pose_basis_ = None if self.pose_components is None else basis[:, :keep]
        grid = self.ridge_grid if self.ridge == "auto" else np.array([float(self.ridge)])
        self.cv_ = cross_validate(x, sums.sketch_matrix, held_out_sets(sums.groups, self.folds), keep, grid)
        best = int(np.argmin(self.cv_["errors"]))
        self.ridge_ = float(grid[best])
        self.cv_error_ = float(np.sqrt(self.cv_["errors"][best]))
        axes = basis[:, :keep]
        inverse = 1.0 / (self.pose_variances_ + self.ridge_ * self.scale_)
        shrink = inverse[:, None] * axes.T  # (A, F): principal coordinates from centred features
        if self.pose_basis_ is None:
            shrink = axes @ shrink  # (F, F): slopes on the features themselves
        self.weights_ = sums.project(shrink, self.feature_mean_)  # (A, D)
        self.intercept_ = sums.sum_y / sums.count
        self.shape_ = (sums.vertex_count, sums.order ** 2)
        self.training_energy_ = sums.sum_yy
        self.frames_ = sums.count
        return self

    @property
    def components_(self):
        return self.weights_.shape[0]

    def coefficients(self):
        """``(V, C, A+1)`` float64: [intercept, one slope per pose coordinate]."""
        v, c = self.shape_
        return np.concatenate([self.intercept_.reshape(v, c, 1),
                               self.weights_.T.reshape(v, c, self.components_)], axis=2)

    def model(self):
        """The full fitted model, as the runtime evaluates it."""
        return TransferModel(self.coefficients(), self.feature_mean_, self.pose_basis_)

    def predict(self, features):
        """Transfer ``(N, V, C)`` of pose features ``(N, F)``."""
        model = self.model()
        return np.array([model.evaluate(f) for f in np.atleast_2d(features)])


def _principal_axes(centred):
    """Variances (descending) and axes (columns) of centred rows."""
    variances, axes = np.linalg.eigh(centred.T @ centred)
    order = np.argsort(variances)[::-1]
    return np.clip(variances[order], 0.0, None), axes[:, order]


def held_out_sets(groups, scheme="blocks", blocks=BLOCK_FOLDS):
    """Boolean masks of the frames each fold holds out.

    ``"blocks"`` (the default): every clip is cut into ``blocks`` contiguous time
    blocks and fold b holds out block b of every clip, so a fold never sees its own
    frames' neighbours. ``"clips"``: one fold per clip (contiguous blocks when there
    are fewer than three clips). On RobotExpressive whole clips are so unlike each other
    that they pick λ ≈ 3 (held-out E 0.129) where time blocks pick λ = 0.1 (E 0.092).
    """
    groups = np.asarray(groups)
    names = list(dict.fromkeys(groups.tolist()))
    if scheme == "clips" and len(names) >= MIN_FOLDS:
        return [groups == name for name in names]
    if scheme not in ("blocks", "clips"):
        raise ValueError(f"cross-validation folds must be 'blocks' or 'clips', got {scheme!r}")
    block = np.zeros(len(groups), dtype=np.int64)
    for name in names:
        members = np.flatnonzero(groups == name)
        block[members] = np.arange(len(members)) * blocks // max(len(members), 1)
    return [block == b for b in range(blocks) if np.any(block == b)]


def cross_validate(features, sketches, held_out, components, grid):
    """Held-out squared error, relative, for every λ of ``grid`` at once.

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
        coords_train = (features[train] - mu) @ axes
        mean_sketch = sketches[train].mean(axis=0)
        z = coords_train.T @ (sketches[train] - mean_sketch)  # (A, r)
        coords_held = (features[held] - mu) @ axes
        residual = sketches[held] - mean_sketch
        gram = coords_held.T @ coords_held
        u = np.sum((coords_held.T @ residual) * z, axis=1)
        zz = z @ z.T
        base = float(np.sum(residual**2))
        for i, ridge in enumerate(grid):
            d = 1.0 / (variances + ridge * scale)
            errors[i] += base - 2.0 * d @ u + d @ (gram * zz) @ d
        mean_only += base
        total += float(np.sum(sketches[held] ** 2))
    total = max(total, 1e-300)
    return {"grid": np.asarray(grid), "errors": np.clip(errors / total, 0.0, None),
            "mean_transfer_error": float(np.sqrt(mean_only / total))}


@dataclass
class ReducedModel:
    """A model ready to store: its arrays, encodings, bytes and estimated error."""

    arrays: dict
    encodings: dict
    pose_components: int
    vertex_components: int
    estimated_error: float
    truncation_error: float
    fit: object = None  # the LinearTransferFit it came from

    def stored(self):
        stored = {}
        for name, values in self.arrays.items():
            stored.update(encode(name, values, self.encodings.get(name, "F32")))
        return stored

    @property
    def bytes(self):
        return sum(a.nbytes for a in self.stored().values())

    def describe(self):
        """What was chosen, as the export reports it."""
        return {"pose_components": self.pose_components, "vertex_components": self.vertex_components,
                "encodings": dict(self.encodings), "model_bytes": self.bytes,
                "estimated_error": self.estimated_error}

    def runtime_model(self):
        stored = self.stored()

        def tensor(name):
            if name not in stored:
                return None
            return decode(stored[name], stored.get(f"{name}.scale"), stored.get(f"{name}.offset"))

        return TransferModel(tensor("model/coefficients"), tensor("model/feature_mean"),
                             tensor("model/pose_basis"), tensor("model/vertex_basis"))


def full_model(fit, encoding="F32"):
    """The seed paper's full linear model: coefficients (V, C, F+1), no bases."""
    arrays = {"model/feature_mean": fit.feature_mean_, "model/coefficients": fit.coefficients()}
    if fit.pose_basis_ is not None:
        arrays["model/pose_basis"] = fit.pose_basis_
    return ReducedModel(arrays, {"model/coefficients": encoding}, fit.components_, fit.shape_[0],
                        fit.cv_error_, 0.0, fit)


def vertex_spectrum(fit):
    """Weighted SVD of the fitted model over vertices: (U, σ, Vᵀ, column weights).

    Columns are weighted by √w_l and by the spread of each pose coordinate over the
    training frames (√N for the constant, √variance for a component), so dropping a
    singular value σ costs σ² of training error: the cut is optimal for E.
    """
    if fit.pose_basis_ is None:
        raise ValueError("a vertex basis needs a pose basis (pose_components)")
    v, c = fit.shape_
    spread = np.sqrt(np.concatenate([[fit.frames_], fit.pose_variances_]))
    column = np.sqrt(band_weights(int(round(np.sqrt(c)))))[:, None] * spread[None, :]
    matrix = (fit.coefficients() * column).reshape(v, -1)
    gram = matrix.T @ matrix
    values, vectors = np.linalg.eigh(gram)
    order = np.argsort(values)[::-1]
    sigma = np.sqrt(np.clip(values[order], 0.0, None))
    right = vectors[:, order].T
    return matrix, sigma, right, column


def reduce_vertices(fit, vertex_components, encodings=None, spectrum=None):
    """The paper's PCA over vertices: ``vertex_basis (V, K)`` and ``coefficients
    (K, C, A+1)``, one shared basis for all vertices."""
    matrix, sigma, right, column = spectrum or vertex_spectrum(fit)
    k = min(vertex_components, len(sigma))
    v, c = fit.shape_
    directions = right[:k]  # (K, C(A+1)), orthonormal rows
    basis = matrix @ directions.T  # (V, K) = U_K σ_K
    norms = np.linalg.norm(basis, axis=0)
    norms[norms == 0] = 1.0
    basis /= norms
    coefficients = (directions * norms[:, None]).reshape(k, c, -1) / column[None]
    tail = float(np.sum(sigma[k:] ** 2))
    truncation = np.sqrt(tail / fit.training_energy_)
    arrays = {"model/feature_mean": fit.feature_mean_, "model/pose_basis": fit.pose_basis_,
              "model/coefficients": coefficients, "model/vertex_basis": basis}
    estimated = float(np.hypot(fit.cv_error_, truncation))
    return ReducedModel(arrays, dict(encodings or {}), fit.components_, k, estimated, float(truncation), fit)


POSE_GRID = (4, 6, 8, 12, 16, 24, 32)
VERTEX_GRID = (4, 8, 12, 16, 22, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024)
ENCODING_CHOICES = (
    {"model/vertex_basis": "F32", "model/coefficients": "F32"},
    {"model/vertex_basis": "F16", "model/coefficients": "F16"},
    {"model/vertex_basis": "I8", "model/coefficients": "F16"},
    {"model/vertex_basis": "I8", "model/coefficients": "I8"},
)
_ITEM_BYTES = {"F32": 4, "F16": 2, "I8": 1}


def reduced_bytes(features, pose, vertices, vertex_components, coefficients, encodings):
    """Model bytes of a reduced model (feature mean and pose basis float32)."""
    def size(name, shape):
        encoding = encodings.get(name, "F32")
        return int(np.prod(shape)) * _ITEM_BYTES[encoding] + (8 * shape[-1] if encoding == "I8" else 0)

    return (size("model/feature_mean", (features,)) + size("model/pose_basis", (features, pose))
            + size("model/vertex_basis", (vertices, vertex_components))
            + size("model/coefficients", (vertex_components, coefficients, pose + 1)))


def search_reduction(sums, budget_bytes=None, target_error=None, ridge="auto", folds="blocks",
                     pose_grid=POSE_GRID, vertex_grid=VERTEX_GRID, encodings=ENCODING_CHOICES):
    """The smallest estimated error within ``budget_bytes``, or the smallest model
    within ``target_error``, over a′, v′ and quantization.

    The estimate is √(CV error² + truncation error² + quantization error²): the first
    two come from every candidate's cross-validation and singular values, the last is
    measured, by decoding, on the few best candidates only.
    """
    if (budget_bytes is None) == (target_error is None):
        raise ValueError("give exactly one of budget_bytes and target_error")
    c = sums.order ** 2
    candidates = []
    for a in (a for a in pose_grid if a <= sums.feature_count):
        fit = LinearTransferFit(ridge=ridge, pose_components=a, folds=folds).fit(sums)
        sigma = vertex_spectrum(fit)[1]
        tails = np.concatenate([np.cumsum((sigma**2)[::-1])[::-1], [0.0]])
        for k in (k for k in vertex_grid if k <= len(sigma)):
            error = float(np.hypot(fit.cv_error_, np.sqrt(tails[k] / fit.training_energy_)))
            for choice in encodings:
                size = reduced_bytes(sums.feature_count, a, sums.vertex_count, k, c, choice)
                candidates.append((error, size, a, k, choice))
    if budget_bytes is not None:
        ranked = sorted((cand for cand in candidates if cand[1] <= budget_bytes), key=lambda x: x[:2])
    else:
        ranked = sorted((cand for cand in candidates if cand[0] <= target_error), key=lambda x: (x[1], x[0]))
    if not ranked:
        raise ValueError(f"no reduction fits {budget_bytes:,.0f} bytes of model" if budget_bytes is not None
                         else f"no reduction reaches E = {target_error}")
    best, fits = None, {}
    for _, _, a, k, choice in ranked[:8]:  # measure the quantization of the best few
        if a not in fits:
            fit = LinearTransferFit(ridge=ridge, pose_components=a, folds=folds).fit(sums)
            fits[a] = fit, vertex_spectrum(fit)
        fit, spectrum = fits[a]
        model = reduce_vertices(fit, k, choice, spectrum)
        model.estimated_error = float(np.hypot(model.estimated_error, quantization_error(model, fit, spectrum)))
        if target_error is not None and model.estimated_error > target_error:
            continue
        key = (model.estimated_error, model.bytes) if budget_bytes is not None else (model.bytes, model.estimated_error)
        if best is None or key < best[0]:
            best = key, model
    if best is None:
        raise ValueError(f"no reduction reaches E = {target_error} once quantized")
    return best[1]


def quantization_error(model, fit, spectrum):
    """Relative training error that storing ``model`` under its encodings adds."""
    if all(e == "F32" for e in model.encodings.values()):
        return 0.0
    k = model.vertex_components
    exact = model.arrays["model/vertex_basis"] @ model.arrays["model/coefficients"].reshape(k, -1)
    decoded = model.runtime_model()
    stored = decoded.vertex_basis.astype(np.float64) @ decoded.coefficients.astype(np.float64).reshape(k, -1)
    column = spectrum[3].reshape(-1)
    return float(np.sqrt(np.sum(((stored - exact) * column) ** 2) / fit.training_energy_))
