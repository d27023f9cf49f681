"""Vertex blocks: the fitted model reduced block by block instead of by one global basis.

After clustered PCA (Sloan et al. 2003), with the pose reduced per block as well. The
vertices are sorted by the joint that moves them most and cut into blocks of S slots (W in FORMAT.md)
(equal sizes, so a frame is one batched product); each block keeps

- its own R pose directions within the model's principal pose coordinates (a
  reduced-rank regression of the block's slopes, weighted by the training spread),
- its own vertex basis of K components (a weighted SVD of the block's model, the
  constant column weighted by √N as the global reduction does).

A vertex then costs K products per frame instead of the global basis's v′, and the
bases fit the local structure. Stored as FORMAT.md §3.5 (``blocks/``), or, for a model
fitted in joint frames (``joint_frames``), as §3.6 (``joint_blocks/``): there each
frame's vertices start a block of their own, so that a block has one frame.

Both truncations are measured in the metric of :func:`fit.vertex_spectrum` (E against
the full fit's predictions on the training frames), and they add: the pose truncation
leaves out directions orthogonal to the ones the vertex basis then reduces.
"""

from dataclasses import dataclass

import numpy as np

from ..format.schema import BLOCK_GROUPS
from ..format.codec import index_dtype, model_bytes
from .fit import Candidate, ReducedModel, range_shapes
from .joint_frames import frame_entries, strongest_entries
from .metrics import coefficient_weights

PROJECTED_POSE_GRID = (32, 48, 64)  # a′ of the fit the blocks reduce: the blocks pick their R within it
BLOCK_SIZES = (256, 512)
JOINT_BLOCK_SIZES = (128, 256, 512)  # one frame each (docs/NOTEBOOK.md, "Vertex blocks": why not 64)
BLOCK_POSE_GRID = (4, 6, 8, 10, 12, 14, 16, 18, 20, 24)
BLOCK_VERTEX_GRID = (4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 28, 32)
BLOCKS, JOINT_BLOCKS = BLOCK_GROUPS  # the asset's group: character frame (§3.5), joints' frames (§3.6)


def _block_encodings():
    """The quantizations the search tries for a block model, by field."""
    fields = ("basis", "coefficients", "projection", "pose_basis")
    half = dict.fromkeys(fields, "F16")
    return (dict.fromkeys(fields, "F32"), half, {**half, "basis": "I8"}, {**half, "basis": "I8", "coefficients": "I8"},
            dict.fromkeys(fields, "I8"))


BLOCK_ENCODINGS = _block_encodings()


def block_rows(mesh, block_size):
    """The basis row (b·S + s) of each vertex: vertices sorted by the palette node of
    their largest skin weight, and within one along the main axis of that node's
    vertices (bind pose), then cut into runs of ``block_size``: spatial order keeps a
    block's vertices alike (docs/NOTEBOOK.md, "Vertex blocks")."""
    order = _joint_order(mesh, mesh.palette_nodes[strongest_entries(mesh)])
    rows = np.empty(mesh.vertex_count, index_dtype(-(-mesh.vertex_count // block_size) * block_size))
    rows[order] = np.arange(mesh.vertex_count)
    return rows


def joint_block_rows(rig, block_size):
    """:func:`block_rows` of a joint-frame model: the vertices of each frame (palette
    entry, :func:`joint_frames.frame_entries`) start a block of their own, so a block
    has one frame; and that frame, the entry of each block ``(B,)``."""
    mesh = rig.mesh
    entries = frame_entries(rig)
    order = _joint_order(mesh, entries)
    sorted_entries = entries[order]
    first = np.flatnonzero(np.r_[True, sorted_entries[1:] != sorted_entries[:-1]])  # each frame's first vertex
    counts = np.diff(np.r_[first, len(order)])
    blocks = -(-counts // block_size)
    start_block = np.r_[0, np.cumsum(blocks)[:-1]]
    rank = np.arange(len(order)) - np.repeat(first, counts)  # position within its frame
    rows = np.empty(mesh.vertex_count, index_dtype(int(blocks.sum()) * block_size))
    rows[order] = np.repeat(start_block * block_size, counts) + rank
    return rows, np.repeat(sorted_entries[first], blocks).astype(index_dtype(mesh.palette_size))


def _joint_order(mesh, joint_of):
    """Vertices sorted by ``joint_of``, then along the main axis of that joint's vertices."""
    along = np.zeros(mesh.vertex_count)
    for joint in np.unique(joint_of):
        members = joint_of == joint
        centred = mesh.positions[members] - mesh.positions[members].mean(axis=0)
        along[members] = centred @ np.linalg.svd(centred, full_matrices=False)[2][0]
    return np.lexsort((along, joint_of))


@dataclass
class BlockSpectra:
    """Each block's pose directions for one fit and partition: what every (R, K) needs.

    A block's weighted slopes X ``(V_b·C, A)`` are tall and thin, so their directions
    come from the A × A Gram matrix; the scores X·v (not the left vectors, which a small
    singular value makes unstable) are kept for R ≤ ``most_directions``.
    """

    fit: object
    rows: np.ndarray
    block_size: int
    most_directions: int = max(BLOCK_POSE_GRID)  # the largest R asked for later
    palette_entries: np.ndarray = None  # the palette entry of each block's joint frame (stored as joint_blocks/frames)

    @property
    def group(self):
        return BLOCKS if self.palette_entries is None else JOINT_BLOCKS

    def __post_init__(self):
        c = self.fit.shape_[1]
        self.root_weights = np.sqrt(coefficient_weights(c))
        self.spread = np.sqrt(self.fit.pose_variances_)  # principal coordinates: uncorrelated
        order = np.argsort(self.rows)
        blocks = self.rows[order] // self.block_size
        self.members = [order[blocks == b] for b in range(int(blocks[-1]) + 1)]  # by slot
        self.pose_bases = [self._pose_basis(vertices) for vertices in self.members]
        self._vertex_svds = {}  # R -> each block's SVD of its model at R pose directions

    @property
    def block_count(self):
        return len(self.members)

    def _pose_basis(self, vertices):
        """The block's scores ``(V_b·C, R)``, squared singular values (descending) and
        right singular vectors (rows) of its weighted slopes."""
        slopes = self.fit.coefficients_[vertices, :, 1:] * self.root_weights[None, :, None]  # weighted for E
        weighted = slopes.reshape(-1, len(self.spread)).astype(np.float64) * self.spread
        squared, vectors = np.linalg.eigh(weighted.T @ weighted)
        squared, vectors = np.clip(squared[::-1], 0.0, None), vectors[:, ::-1]
        return weighted @ vectors[:, :self.most_directions], squared, vectors.T

    def block_model(self, block, pose_directions):
        """A block's weighted model ``(V_b, C·(R+1))`` on R unit-spread pose directions,
        the directions ``(A, R)`` and the pose truncation (weighted squared error)."""
        scores, squared, vt = self.pose_bases[block]
        vertices, c = self.members[block], self.fit.shape_[1]
        r = min(pose_directions, len(squared), self.most_directions)
        safe_spread = np.where(self.spread > 0, self.spread, np.inf)
        projection = np.zeros((len(self.spread), pose_directions))
        projection[:, :r] = vt[:r].T / safe_spread[:, None]
        reduced = np.zeros((len(vertices), c, pose_directions))
        reduced[:, :, :r] = scores[:, :r].reshape(len(vertices), c, r)
        constant = self.fit.coefficients_[vertices, :, 0] * self.root_weights * np.sqrt(self.fit.samples_)
        model = np.concatenate([constant[:, :, None], reduced], axis=2).reshape(len(vertices), -1)
        return model, projection, float(np.sum(squared[r:]))

    def pose_tail(self, block, pose_directions):
        """What dropping all but R pose directions costs the block (weighted squared error)."""
        return float(np.sum(self.pose_bases[block][1][min(pose_directions, self.most_directions):]))

    def vertex_svd(self, block, pose_directions, components=max(BLOCK_VERTEX_GRID)):
        """The SVD of a block's model at R pose directions, its leading ``components``
        kept (at least the grid's largest K; with that model's projection and pose
        truncation), made once for every K and quantization that asks."""
        components = max(components, max(BLOCK_VERTEX_GRID))
        if pose_directions not in self._vertex_svds:
            self._vertex_svds = {pose_directions: [None] * self.block_count}  # one R at a time: memory
        svds = self._vertex_svds[pose_directions]
        if svds[block] is None or svds[block][0][2].shape[0] < min(components, len(svds[block][0][1])):
            model, projection, pose_tail = self.block_model(block, pose_directions)
            left, sigma, right = np.linalg.svd(model, full_matrices=False)
            svds[block] = (left[:, :components], sigma, right[:components]), projection, pose_tail
        return svds[block]

    def _vertex_tails(self, model, most):
        """A model's truncation (weighted squared error) at K = 0 … ``most``, from the
        eigenvalues of its Gram matrix on the smaller side."""
        gram = model.T @ model if model.shape[1] <= len(model) else model @ model.T
        sigma2 = np.clip(np.linalg.eigvalsh(gram)[::-1], 0.0, None)
        return np.concatenate([np.cumsum(sigma2[::-1])[::-1], np.zeros(most + 1)])[:most + 1]

    def tails(self, pose_grid, most=max(BLOCK_VERTEX_GRID)):
        """Truncation (weighted squared error, summed over blocks) at K = 0 … ``most``,
        for each R of ``pose_grid`` (R → array): exact, one eigen decomposition per block
        and R."""
        totals = {}
        for r in sorted(set(pose_grid)):
            totals[r] = np.zeros(most + 1)
            for block in range(self.block_count):
                model, _, pose_tail = self.block_model(block, r)
                totals[r] += self._vertex_tails(model, most) + pose_tail
        return totals

    def tail_bounds(self, pose_grid, most=max(BLOCK_VERTEX_GRID)):
        """Lower bounds of :meth:`tails` (R → array over K) from one decomposition per
        block, at the largest R: a block's model at fewer directions is a subset of its
        columns there, so it keeps no more of its energy in K components (Ky Fan), and
        it loses at least its pose truncation."""
        largest = max(pose_grid)
        totals = {r: np.zeros(most + 1) for r in pose_grid}
        for block in range(self.block_count):
            model, _, pose_tail = self.block_model(block, largest)
            at_largest = self._vertex_tails(model, most) + pose_tail
            for r in pose_grid:
                totals[r] += np.maximum(at_largest, self.pose_tail(block, r))
        return {r: total * (1 - 1e-9) for r, total in totals.items()}  # a hair below: rounding never prunes


class BlockReduction:
    """The search layout of vertex blocks (for ``fit.search_reduction``): a′ × block size
    × R × K × quantization. ``partitions`` maps a block size to the rows and the frame of
    each block: :func:`joint_block_rows`, or :func:`block_rows` and None (the character
    frame).

    Its candidates carry lower bounds of their errors (:meth:`BlockSpectra.tail_bounds`);
    :meth:`refine` makes them exact, one decomposition per block for each (a′, size, R)
    that the search cannot rule out by its bound.
    """

    def __init__(self, partitions, pose_grid=PROJECTED_POSE_GRID, block_pose_grid=BLOCK_POSE_GRID,
                 block_vertex_grid=BLOCK_VERTEX_GRID):
        self.partitions, self.pose_grid = partitions, pose_grid
        self.encodings = BLOCK_ENCODINGS
        self.block_pose_grid, self.block_vertex_grid = block_pose_grid, block_vertex_grid
        self._spectra = (None, {})  # of the latest fit, per block size
        self._tails = {}  # (a′, size, R) -> exact tails over K, for the search under way

    def spectra(self, fit, block_size):
        if self._spectra[0] is not fit:
            self._spectra = (fit, {})
        cache = self._spectra[1]
        if block_size not in cache:
            rows, entries = self.partitions[block_size]
            cache[block_size] = BlockSpectra(fit, rows, block_size, max(self.block_pose_grid), entries)
        return cache[block_size]

    def candidates(self, fits):
        """The :class:`fit.Candidate` of every model of the grid, its error a lower bound."""
        sums, self._tails = fits.sums, {}
        c, f = sums.order ** 2, sums.feature_count
        most = max(self.block_vertex_grid)
        for a in sorted({min(a, sums.components) for a in self.pose_grid}):  # every axis, when fewer vary
            fit = fits(a)
            for size in self.partitions:
                spectra = self.spectra(fit, size)
                b, group = spectra.block_count, spectra.group
                pose_grid = [r for r in self.block_pose_grid if r <= a]
                if not pose_grid:
                    continue
                indices = spectra.rows.nbytes + (0 if spectra.palette_entries is None else spectra.palette_entries.nbytes)
                for r, bounds in spectra.tail_bounds(pose_grid, most).items():
                    for k in self.block_vertex_grid:
                        error = _error(fit, bounds[k])
                        shapes = {"feature_mean": (f,), "pose_basis": (f, a), "projection": (b, a, r),
                                  "coefficients": (b, k, c, r + 1), "basis": (b, size, k), **range_shapes(f, a)}
                        for choice in self.encodings:
                            yield Candidate(error, model_bytes(group, shapes, choice) + indices, (a, size, r, k),
                                            choice)

    def refine(self, fits, candidates):
        """The ``candidates`` (in their order) with their exact errors: a′ by a′, so that
        each fit is made once."""
        exact = {}
        for a in sorted({c.key[0] for c in candidates}, key=lambda a: (a not in fits.held, a)):  # the held fit first
            fit = fits(a)
            for candidate in (c for c in candidates if c.key[0] == a):
                _, size, r, k = candidate.key
                if (a, size, r) not in self._tails:
                    self._tails[a, size, r] = self.spectra(fit, size).tails([r], max(self.block_vertex_grid))[r]
                exact[candidate.key] = _error(fit, self._tails[a, size, r][k])
        return [c._replace(error=exact[c.key]) for c in candidates]

    def build(self, fits, key, choice):
        """The model of a candidate, its quantization error measured."""
        a, size, r, k = key
        spectra = self.spectra(fits(a), size)
        model = block_model(spectra, r, k, choice)
        model.estimated_error = float(np.hypot(model.estimated_error, block_quantization_error(model, spectra)))
        return model


def _error(fit, tail):
    """A candidate's estimated error from the fit's CV error and a truncation tail."""
    return float(np.hypot(fit.cv_error_, np.sqrt(tail / fit.training_energy_)))


def block_model(spectra, pose_directions, vertex_components, encodings):
    """The stored model of R pose directions and K vertex components per block, its
    estimate the fit's CV error and the truncation (quantization not yet measured)."""
    arrays, truncation = reduce_blocks(spectra, pose_directions, vertex_components)
    layout = {"block_size": spectra.block_size, "block_count": spectra.block_count,
              "block_pose_components": pose_directions, **({"joint_frames": True} if spectra.palette_entries is not None else {})}
    fit = spectra.fit
    return ReducedModel(spectra.group, arrays, dict(encodings), fit.components_, vertex_components,
                        float(np.hypot(fit.cv_error_, truncation)), truncation, fit, layout)


def reduce_blocks(spectra, pose_directions, vertex_components):
    """The arrays of the block model (FORMAT.md §3.5, float64) and its truncation error
    (relative, against the fit's training energy)."""
    fit, c, s = spectra.fit, spectra.fit.shape_[1], spectra.block_size
    b, r, k = spectra.block_count, pose_directions, vertex_components
    projection = np.zeros((b, len(spectra.spread), r))
    coefficients = np.zeros((b, k, c, r + 1))
    basis = np.zeros((b, s, k))
    squared = 0.0
    for block in range(b):
        (left, sigma, right), projection[block], pose_tail = spectra.vertex_svd(block, r, k)
        kept = min(k, len(sigma))
        columns = left[:, :kept] * sigma[:kept]
        norms = np.linalg.norm(columns, axis=0)
        norms[norms == 0] = 1.0
        basis[block, spectra.rows[spectra.members[block]] % s, :kept] = columns / norms
        coefficients[block, :kept] = (right[:kept] * norms[:, None]).reshape(kept, c, r + 1)
        squared += pose_tail + float(np.sum(sigma[kept:] ** 2))
    coefficients[:, :, :, 0] /= np.sqrt(fit.samples_)
    coefficients /= spectra.root_weights[None, None, :, None]
    arrays = {"feature_mean": fit.feature_mean_, "pose_basis": fit.pose_basis_, "projection": projection,
              "coefficients": coefficients, "basis": basis, "rows": spectra.rows}
    if spectra.palette_entries is not None:
        arrays["frames"] = spectra.palette_entries
    return arrays, float(np.sqrt(squared / fit.training_energy_))


def block_quantization_error(model, spectra):
    """Relative training error that storing the basis, coefficients and projections
    under their encodings adds, in the same weighted metric: each vertex's slopes on the
    principal coordinates, decoded against exact (the pose basis's own rounding, common
    to every vertex, is left out)."""
    basis, coefficients, projection = "basis", "coefficients", "projection"
    if all(model.encodings.get(n, "F32") == "F32" for n in (basis, coefficients, projection)):
        return 0.0
    decoded, arrays = model.runtime_model(), model.arrays
    root_n = np.sqrt(spectra.fit.samples_)
    squared = 0.0
    for block in range(spectra.block_count):
        exact = _weighted_slopes(arrays[basis][block], arrays[coefficients][block], arrays[projection][block],
                                 spectra, root_n)
        stored = _weighted_slopes(decoded.basis[block], decoded.coefficients[block], decoded.projection[block],
                                  spectra, root_n)
        squared += float(np.sum((stored - exact) ** 2))
    return float(np.sqrt(squared / spectra.fit.training_energy_))


def _weighted_slopes(basis, coefficients, projection, spectra, root_n):
    """A block's model ``(S, C, A+1)`` on the constant and the principal coordinates,
    weighted as the truncation is (√w_l; √N for the constant, the spread for a slope)."""
    model = np.einsum("sk,kcj->scj", basis, coefficients)
    full = np.concatenate([model[:, :, :1] * root_n, (model[:, :, 1:] @ projection.T) * spectra.spread], axis=2)
    return full * spectra.root_weights[None, :, None]
