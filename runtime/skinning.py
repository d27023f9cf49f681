"""Linear blend skinning by the glTF 2.0 rules.

Joint matrix = global transform of the joint × its inverse bind matrix; the skinned
mesh node's own transform is ignored. Rigid meshes are skinned too: each is bound with
weight 1 to a palette entry of its own node and an identity inverse bind, so every
vertex of a character goes through the same code.

The per-vertex work is structure-of-arrays float32 over an internal vertex order sorted
by each vertex's heaviest joint. The blended 3×4 matrices (twelve rows of length V) and
their cofactors (nine more rows: det · inverse transpose, sign-corrected, for normals)
are one broadcast fill per palette entry; only vertices with more than one influence
add a sparse gather and their own cofactor. A per-vertex gather of every influence, the
obvious way, costs about four times as much. Positions and normals are then row-wise
multiply-adds, and one gather per output column restores the character's vertex order.
A crowd skins every instance in the same calls (each row gains a leading instance
axis), so numpy's per-call cost is paid once per frame, not once per instance.
Scratch lives in a :class:`SkinningWork` the caller keeps.
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class SkinnedMesh:
    """Bind-space geometry and its binding to the skeleton.

    ``positions``/``normals`` ``(V, 3)`` float32 in bind space; ``joints`` ``(V, K)``
    palette indices and ``weights`` ``(V, K)`` float32 summing to 1; the palette is
    ``palette_nodes (P,)`` skeleton indices with ``inverse_binds (P, 4, 4)``;
    ``triangles (F, 3)`` int32 vertex indices. ``flat_triangles (L,)`` int32 (optional,
    empty when None) lists triangles whose corners belong to no other triangle: they
    get the posed triangle's normal instead of skinned ``normals`` (a glTF primitive
    without NORMAL whose vertices are each in one triangle, see ``vertex_normals``).
    """

    positions: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    palette_nodes: np.ndarray
    inverse_binds: np.ndarray
    flat_triangles: np.ndarray = None

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float32)
        self.normals = np.ascontiguousarray(self.normals, dtype=np.float32)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.int32)
        self.joints = np.ascontiguousarray(self.joints, dtype=np.int32)
        self.weights = np.ascontiguousarray(self.weights, dtype=np.float32)
        self.palette_nodes = np.ascontiguousarray(self.palette_nodes, dtype=np.int64)
        self.inverse_binds = np.ascontiguousarray(self.inverse_binds, dtype=np.float64)
        flat = () if self.flat_triangles is None else self.flat_triangles
        self.flat_triangles = np.ascontiguousarray(flat, dtype=np.int32).reshape(-1)
        self._plan = _SkinningPlan(self.positions, self.normals, self.joints, self.weights)

    @property
    def vertex_count(self):
        return len(self.positions)

    @property
    def palette_size(self):
        return len(self.palette_nodes)

    def palette_matrices(self, global_matrices, out=None):
        """Joint matrices ``(…, P, 4, 4)`` float64: global transform × inverse bind."""
        return np.matmul(global_matrices[..., self.palette_nodes, :, :], self.inverse_binds, out=out)

    def skin(self, palette, out_positions, out_normals, work=None):
        """Write skinned positions and unit normals ``(I, V, 3)`` of ``I`` instances for
        their joint matrices ``palette (I, P, 4, 4)``; ``work`` is a
        :class:`SkinningWork` for I instances, reused across frames."""
        plan = self._plan
        work = SkinningWork(self, len(palette)) if work is None else work
        rows, blend = work.palette_rows, work.blend
        rows[:12] = palette[:, :, :3, :].reshape(len(palette), -1, 12).transpose(2, 0, 1)
        _cofactor_rows(rows[:12], rows[12:])
        for joint, start, end in plan.segments:
            blend[:, :, start:end] = rows[:, :, joint, None]
        if plan.first_weights is not None:
            blend[:12] *= plan.first_weights
        for vertices, joints, weights in plan.extra:
            blend[:12, :, vertices] += rows[:12, :, joints] * weights
        if plan.blended is not None:
            # Vertices with several influences need the cofactor of their own blend.
            np.take(blend[:12], plan.blended, axis=2, out=work.blended)
            _cofactor_rows(work.blended, work.blended_cofactor)
            blend[12:, :, plan.blended] = work.blended_cofactor
        _affine_rows(blend, plan.positions, work.result, work.row)
        _unsort_rows(work.result, plan.unsort, out_positions)
        _transform_normals(blend[12:], plan.normals, work.result, work)
        _unsort_rows(work.result, plan.unsort, out_normals)
        return out_positions, out_normals


class _SkinningPlan:
    """The mesh's vertices in heaviest-joint order, as structure-of-arrays.

    ``segments`` are (joint, start, end) runs of vertices whose heaviest influence is
    that joint; ``extra`` lists, per further influence, the vertices that have one.
    """

    def __init__(self, positions, normals, joints, weights):
        by_weight = np.argsort(-weights, axis=1, kind="stable")
        joints = np.take_along_axis(joints, by_weight, axis=1)
        weights = np.take_along_axis(weights, by_weight, axis=1)
        order = np.argsort(joints[:, 0], kind="stable")
        joints, weights = joints[order], weights[order]
        self.unsort = np.argsort(order).astype(np.intp)
        self.positions = np.ascontiguousarray(positions[order].T)
        self.normals = np.ascontiguousarray(normals[order].T)
        first, starts = np.unique(joints[:, 0], return_index=True)
        ends = np.append(starts[1:], len(joints))
        self.segments = [(int(j), int(s), int(e)) for j, s, e in zip(first, starts, ends)]
        self.first_weights = None if np.all(weights[:, 0] == 1) else weights[:, 0].copy()
        self.extra = []
        self.blended = None
        for k in range(1, joints.shape[1]):
            vertices = np.flatnonzero(weights[:, k] > 0)
            if len(vertices):
                self.extra.append((vertices, joints[vertices, k].copy(), weights[vertices, k].copy()))
        if self.extra:  # influences are sorted by weight: a second one means a blend
            self.blended = self.extra[0][0]


class SkinningWork:
    """Scratch buffers for :meth:`SkinnedMesh.skin`, sized for one mesh and ``count`` instances."""

    def __init__(self, mesh, count=1):
        v = (count, mesh.vertex_count)
        # Rows 0-11: the 3×4 joint matrix; rows 12-20: its sign-corrected cofactor.
        self.palette_rows = np.empty((21, count, mesh.palette_size), dtype=np.float32)
        self.blend = np.empty((21, *v), dtype=np.float32)
        self.result = np.empty((3, *v), dtype=np.float32)
        self.row = np.empty(v, dtype=np.float32)
        self.norm = np.empty(v, dtype=np.float32)
        blended = 0 if mesh._plan.blended is None else len(mesh._plan.blended)
        self.blended = np.empty((12, count, blended), dtype=np.float32)
        self.blended_cofactor = np.empty((9, count, blended), dtype=np.float32)


def _affine_rows(m, p, out, tmp):
    """out[r] = m[4r:4r+3] · p + m[4r+3], for r = 0, 1, 2 (rows of (I, V) against p's of V)."""
    for r in range(3):
        np.multiply(m[4 * r], p[0], out=out[r])
        out[r] += m[4 * r + 3]
        for c in (1, 2):
            np.multiply(m[4 * r + c], p[c], out=tmp)
            out[r] += tmp


def _unsort_rows(rows, unsort, out):
    """out[:, :, r] = rows[r] ``(I, V)`` in the character's vertex order."""
    for r in range(3):
        np.take(rows[r], unsort, axis=1, out=out[:, :, r])


def _cofactor_rows(m, out):
    """Cofactor matrices of the 3×3 blocks of 3×4 matrices stored as 12 rows, signed by
    the determinant: rows 3c..3c+2 of ``out`` are column c of det · inverse-transpose
    made positive, i.e. a matrix that maps normals the right way round.

    For columns c0, c1, c2 the cofactor matrix has columns c1×c2, c2×c0, c0×c1.
    """
    columns = [m[c::4][:3] for c in range(3)]  # rows c, c+4, c+8: column c
    for c in range(3):
        a, b = columns[(c + 1) % 3], columns[(c + 2) % 3]
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            out[3 * c + i] = a[j] * b[k] - a[k] * b[j]
    det = columns[0][0] * out[0] + columns[0][1] * out[1] + columns[0][2] * out[2]
    out *= np.where(det < 0, -1.0, 1.0).astype(out.dtype)


def _transform_normals(cofactor, n, out, work):
    """out = normalize(C · n) for per-vertex cofactor rows ``C (9, I, V)``."""
    tmp, norm = work.row, work.norm
    for i in range(3):
        np.multiply(cofactor[i], n[0], out=out[i])
        for c in (1, 2):
            np.multiply(cofactor[3 * c + i], n[c], out=tmp)
            out[i] += tmp
    np.multiply(out[0], out[0], out=norm)
    for i in (1, 2):
        np.multiply(out[i], out[i], out=tmp)
        norm += tmp
    np.sqrt(norm, out=norm)
    norm[norm == 0] = 1.0
    out /= norm
