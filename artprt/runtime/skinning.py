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
Flat triangles (corners shared with no other triangle) get the posed triangle's normal
instead, from a gather of their skinned corners: the bake and the runtime both skin
here, so both see the same normals. Scratch lives in a :class:`SkinningWork` the caller
keeps.
"""

from dataclasses import dataclass

import numpy as np

from .frozen import Frozen


@dataclass
class SkinnedMesh(Frozen):
    """Bind-space geometry and its binding to the skeleton.

    ``positions``/``normals`` ``(V, 3)`` float32 in bind space; ``joints`` ``(V, I)``
    palette indices and ``weights`` ``(V, I)`` float32 summing to 1 (I influences); the palette is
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
        self._plan = _SkinningPlan(self.positions, self.normals, self.joints, self.weights,
                                   self.triangles[self.flat_triangles])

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
        palette_det = _cofactor_rows(rows[:12], rows[12:])
        for joint, start, end in plan.segments:
            blend[:, :, start:end] = rows[:, :, joint, None]
        if plan.first_weights is not None:
            blend[:12] *= plan.first_weights
        for vertices, joints, weights in plan.extra:
            blend[:12, :, vertices] += rows[:12, :, joints] * weights
        if plan.blended is not None:
            # Vertices with several influences need the cofactor of their own blend.
            np.take(blend[:12], plan.blended, axis=2, out=work.blended, mode="clip")
            _cofactor_rows(work.blended, work.blended_cofactor)
            blend[12:, :, plan.blended] = work.blended_cofactor
        _affine_rows(blend, plan.positions, work.result, work.row)
        if plan.flat is not None:
            _flat_face_rows(work.result, plan.flat, palette_det, work.flat)
        _unsort_rows(work.result, plan.unsort, out_positions)
        _transform_normals(blend[12:], plan.normals, work.result, work)
        if plan.flat is not None:
            _write_flat_normal_rows(work.rows, plan.flat, work.flat)
        _unsort_rows(work.rows, plan.normal_unsort, out_normals)
        return out_positions, out_normals


class _SkinningPlan(Frozen):
    """The mesh's vertices in heaviest-joint order, as structure-of-arrays.

    ``segments`` are (joint, start, end) runs of vertices whose heaviest influence is
    that joint; ``extra`` lists, per further influence, the vertices that have one;
    ``flat`` is the :class:`_FlatPlan` of the flat triangles (corners ``(L, 3)``), or None,
    and ``normal_unsort`` is ``unsort`` with the flat corners sent to their own rows.
    """

    def __init__(self, positions, normals, joints, weights, flat_corners):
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
        self.flat = _FlatPlan(flat_corners, self.unsort, joints[:, 0]) if len(flat_corners) else None
        self.normal_unsort = self.unsort if self.flat is None else self.flat.normal_unsort


class _FlatPlan(Frozen):
    """Flat triangles in the internal vertex order: ``corners (3L,)``, every triangle's
    first corner, then every second, then every third; ``joints (L,)``, the heaviest
    joint of each first corner, whose mirroring (negative determinant) turns the winding.

    Their normals go to rows of their own after the V skinned ones, in the same corner
    order, and ``normal_unsort`` gathers them from there: restoring the vertex order
    then overwrites the skinned normals at no cost of its own.
    """

    def __init__(self, corners, unsort, heaviest_joint):
        self.count = len(corners)
        internal = unsort[corners]
        self.corners = np.ascontiguousarray(internal.T.ravel(), dtype=np.intp)
        self.joints = heaviest_joint[internal[:, 0]].astype(np.intp)
        self.normal_unsort = unsort.copy()
        self.normal_unsort[corners.T.ravel()] = len(unsort) + np.arange(3 * self.count)


class SkinningWork:
    """Scratch buffers for :meth:`SkinnedMesh.skin`, sized for one mesh and ``count`` instances."""

    def __init__(self, mesh, count=1):
        v = (count, mesh.vertex_count)
        # Rows 0-11: the 3×4 joint matrix; rows 12-20: its sign-corrected cofactor.
        self.palette_rows = np.empty((21, count, mesh.palette_size), dtype=np.float32)
        self.blend = np.empty((21, *v), dtype=np.float32)
        flat = mesh._plan.flat
        # Rows of positions, then normals, per axis; flat corners' normals after the V vertices.
        self.rows = np.empty((3, count, mesh.vertex_count + (0 if flat is None else 3 * flat.count)), np.float32)
        self.result = self.rows[:, :, :mesh.vertex_count]
        self.row = np.empty(v, dtype=np.float32)
        self.norm = np.empty(v, dtype=np.float32)
        blended = 0 if mesh._plan.blended is None else len(mesh._plan.blended)
        self.blended = np.empty((12, count, blended), dtype=np.float32)
        self.blended_cofactor = np.empty((9, count, blended), dtype=np.float32)
        self.flat = None if flat is None else _FlatWork(count, flat.count)


class _FlatWork:
    """Scratch of the flat triangles' normals for ``count`` instances and ``faces`` triangles."""

    def __init__(self, count, faces):
        self.corners = np.empty((3, count, 3 * faces), dtype=np.float32)  # axis, instance, corner
        self.normals = np.empty((3, count, faces), dtype=np.float32)
        self.tmp = np.empty((count, faces), dtype=np.float32)
        self.norm = np.empty((count, faces), dtype=np.float32)
        self.has_area = np.empty((count, faces), dtype=bool)
        self.mirrored = np.empty((count, faces), dtype=bool)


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
    return det


def _flat_face_rows(rows, flat, palette_det, work):
    """Unit normals ``work.normals (3, I, L)`` of the posed flat triangles from the
    position rows ``(3, I, V)``: the cross product of their edges, turned round where the
    first corner's heaviest joint is mirrored (so they stay outward, as skinned normals
    do); ``work.has_area`` marks the triangles whose cross product is not zero."""
    corners, normals, tmp, norm = work.corners, work.normals, work.tmp, work.norm
    np.take(rows, flat.corners, axis=2, out=corners, mode="clip")
    first, a, b = (corners[:, :, k * flat.count:(k + 1) * flat.count] for k in range(3))
    a -= first
    b -= first
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        np.multiply(a[j], b[k], out=normals[i])
        np.multiply(a[k], b[j], out=tmp)
        normals[i] -= tmp
    _row_lengths(normals, norm, tmp)
    np.greater(norm, 0, out=work.has_area)
    np.divide(normals, norm, out=normals, where=work.has_area)
    if palette_det.min() < 0:
        np.take(palette_det, flat.joints, axis=1, out=work.tmp, mode="clip")
        np.less(work.tmp, 0, out=work.mirrored)
        np.negative(normals, out=normals, where=work.mirrored)


def _write_flat_normal_rows(rows, flat, work):
    """Each flat triangle's posed normal into its three corners' own rows, after the
    skinned normals in ``rows (3, I, V + 3L)``; a triangle without area gets its
    corners' skinned normals there (rare: a small gather of those alone)."""
    vertices = rows.shape[2] - 3 * flat.count
    skinned = rows[:, :, :vertices]
    by_corner = rows[:, :, vertices:].reshape(3, rows.shape[1], 3, flat.count)
    np.copyto(by_corner, work.normals[:, :, None, :])
    if not work.has_area.all():
        instance, triangle = np.nonzero(~work.has_area)
        for k in range(3):
            by_corner[:, instance, k, triangle] = skinned[:, instance, flat.corners[k * flat.count + triangle]]


def _transform_normals(cofactor, n, out, work):
    """out = normalize(C · n) for per-vertex cofactor rows ``C (9, I, V)``."""
    tmp, norm = work.row, work.norm
    for i in range(3):
        np.multiply(cofactor[i], n[0], out=out[i])
        for c in (1, 2):
            np.multiply(cofactor[3 * c + i], n[c], out=tmp)
            out[i] += tmp
    _row_lengths(out, norm, tmp)
    norm[norm == 0] = 1.0
    out /= norm


def _row_lengths(rows, out, tmp):
    """out = the lengths of the vectors whose x, y, z are ``rows[0]``, ``rows[1]``, ``rows[2]``."""
    np.multiply(rows[0], rows[0], out=out)
    for i in (1, 2):
        np.multiply(rows[i], rows[i], out=tmp)
        out += tmp
    np.sqrt(out, out=out)
    return out
