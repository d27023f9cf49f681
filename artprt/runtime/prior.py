"""The capsule prior: what the posed skeleton alone implies about a vertex's shadowing.

An asset may carry it beside its transfer model (FORMAT.md §3.7, ``prior/``); the
model is then fitted to what the prior misses, and a frame's transfer is

    T(pose) = occlusion(v) · (lobe(n) − occluded(v, pose)) + model(features)

with ``occlusion`` the vertex's static AO (baked once in the rest pose: what shadows
it from within its own bones), ``lobe(n)`` the clamped-cosine lobe of its skinned
normal and ``occluded`` the SH of what the capsules of the other bones hide of it, in
closed form (``capsules.occluded_sh``). Where the training poses end the model is
clamped to their box, but the prior follows the skeleton: two limbs that meet in a
pose no clip held still shadow each other.

Every frame's prior is computed from the posed capsules and the skinned vertices, in
whatever frame those are in (the character frame for analysis, the scene on the CPU
path); lights are in the same frame. On the GPU path the CPU only poses the capsules
(:meth:`CapsulePrior.pose`, every instance in one call, into a crowd's
:class:`PosedCapsules`) and the vertex shader does the rest (``render.py``).
"""

import numpy as np

from .capsules import Capsules, occluded_sh
from .frozen import Frozen, freeze
from .sh import clamped_cosine


class CapsulePrior(Frozen):
    """Capsules carried by the skin's joints and each vertex's static occlusion.

    ``capsules``: a :class:`~artprt.runtime.capsules.Capsules` whose ``ignored`` mask
    follows from the skin (a vertex does not see the capsules of joints it is skinned
    to); ``occlusion`` ``(V,)`` float32 in [0, 1].
    """

    def __init__(self, joints, ends, radii, occlusion, mesh):
        self.capsules = Capsules(joints, ends, radii, skinned_to(mesh, joints))
        self.occlusion = np.asarray(occlusion, dtype=np.float32)
        ends = self.capsules.ends
        self.homogeneous_ends = np.concatenate([ends, np.ones(ends.shape[:2] + (1,))], axis=2)  # (Q, 2, 4), w = 1
        freeze(self)

    @classmethod
    def from_arrays(cls, arrays, mesh):
        """The prior of an asset's ``prior/`` arrays (``codec.prior_arrays``), or None."""
        if arrays is None:
            return None
        return cls(arrays["capsule_joints"], arrays["capsule_ends"], arrays["capsule_radii"], arrays["occlusion"],
                   mesh)

    @property
    def capsule_count(self):
        return self.capsules.count

    def transfer(self, positions, normals, joint_matrices, order):
        """The prior's transfer ``(V, order²)`` float64 for skinned ``positions`` and unit
        ``normals`` ``(V, 3)`` under ``joint_matrices`` ``(P, 4, 4)``, all in one frame."""
        ends, radii = self.capsules.posed(joint_matrices)
        hidden = occluded_sh(positions, normals, ends, radii, self.capsules.ignored, order)
        transfer = clamped_cosine(np.asarray(normals, dtype=np.float64), order) - hidden
        transfer *= self.occlusion[:, None]
        return transfer

    def new_posed(self, count):
        """The buffers :meth:`pose` fills for ``count`` instances (allocate once)."""
        return PosedCapsules(count, self.capsules.joints)

    def pose(self, palette, out):
        """Every instance's capsules under its joint matrices ``palette`` ``(I, P, 4, 4)``
        into ``out.packed`` (a :class:`PosedCapsules`), as ``Capsules.posed`` poses one:
        ends M·a and M·b, radius r·|det M₃ₓ₃|^(1/3), in the palette's frame (the scene).
        One matrix product per capsule for the whole crowd (numpy's per-matrix cost on
        I·Q 4×4 products would be most of the frame's)."""
        gathered, columns, ends, scale = out.gathered, out.columns, out.ends, out.scale
        np.take(palette, self.capsules.joints, axis=1, out=gathered, mode="clip")  # "raise" would buffer out
        np.copyto(columns, gathered.transpose(1, 3, 0, 2))  # (Q, 4, I, 4): [q, k, i, r] = M[r, k]
        q = self.capsule_count
        np.matmul(self.homogeneous_ends, columns.reshape(q, 4, -1), out=ends.reshape(q, 2, -1))  # M·a, M·b
        packed = out.packed.reshape(len(gathered), q, 2, 4)
        np.copyto(packed, ends.transpose(2, 0, 1, 3), casting="same_kind")
        _determinants(gathered, scale, out.work)
        np.abs(scale, out=scale)
        np.cbrt(scale, out=scale)
        np.multiply(scale, self.capsules.radii, out=packed[..., 0, 3], casting="same_kind")
        np.copyto(packed[..., 1, 3], out.joints)  # w's place: the palette entry
        return out.packed

    def add_radiance(self, positions, normals, palette, lights, out):
        """Add each instance's prior under its light to ``out`` ``(V, I, 3)``: transfer ·
        light, before the albedo (``Character.shade``); ``positions``, ``normals``
        ``(I, V, 3)``, ``palette`` ``(I, P, 4, 4)`` and ``lights`` ``(I, n², 3)`` in one frame."""
        order = int(round(np.sqrt(lights.shape[1])))
        for instance in range(len(palette)):
            transfer = self.transfer(positions[instance], normals[instance], palette[instance], order)
            out[:, instance] += transfer @ lights[instance]
        return out


class PosedCapsules:
    """A crowd's posed capsules, laid out for a vertex shader: ``packed`` ``(I, Q, 8)``
    float32, per capsule end a and radius, then end b and its palette entry (what the
    shader compares a vertex's skin joints with); the rest is :meth:`CapsulePrior.pose`'s
    scratch."""

    def __init__(self, count, joints):
        q = len(joints)
        self.packed = np.zeros((count, q, 8), np.float32)
        self.gathered = np.zeros((count, q, 4, 4))  # each capsule's joint matrix
        self.columns = np.zeros((q, 4, count, 4))  # the same, capsule-major: one product per capsule
        self.ends = np.zeros((q, 2, count, 4))
        self.scale = np.zeros((count, q))
        self.work = np.zeros((2, count, q))
        self.joints = np.asarray(joints, dtype=np.float32)


def _determinants(m, out, work):
    """``out`` = det of the 3×3 blocks of ``m`` ``(..., 4, 4)``, as r₀ · (r₁ × r₂) term by
    term into caller-owned buffers (``np.linalg.det`` copies, and costs twice as much)."""
    a, b = work
    for n, (i, j, k) in enumerate(((0, 1, 2), (1, 2, 0), (2, 0, 1))):
        np.multiply(m[..., 1, j], m[..., 2, k], out=a)
        np.multiply(m[..., 1, k], m[..., 2, j], out=b)
        np.subtract(a, b, out=a)
        np.multiply(a, m[..., 0, i], out=out if n == 0 else a)
        if n:
            np.add(out, a, out=out)
    return out


def skinned_to(mesh, joints):
    """``(V, C)`` bool: whether each vertex is skinned (weight > 0) to each capsule's joint."""
    skinned = mesh.weights > 0
    return np.stack([np.any((mesh.joints == joint) & skinned, axis=1) for joint in np.asarray(joints)], axis=1) \
        if len(joints) else np.zeros((mesh.vertex_count, 0), dtype=bool)
