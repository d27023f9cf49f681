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
path); lights are in the same frame.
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

    def add_radiance(self, positions, normals, palette, lights, out):
        """Add each instance's prior under its light to ``out`` ``(V, I, 3)``: transfer ·
        light, before the albedo (``Character.shade``); ``positions``, ``normals``
        ``(I, V, 3)``, ``palette`` ``(I, P, 4, 4)`` and ``lights`` ``(I, n², 3)`` in one frame."""
        order = int(round(np.sqrt(lights.shape[1])))
        for instance in range(len(palette)):
            transfer = self.transfer(positions[instance], normals[instance], palette[instance], order)
            out[:, instance] += transfer @ lights[instance]
        return out


def skinned_to(mesh, joints):
    """``(V, C)`` bool: whether each vertex is skinned (weight > 0) to each capsule's joint."""
    skinned = mesh.weights > 0
    return np.stack([np.any((mesh.joints == joint) & skinned, axis=1) for joint in np.asarray(joints)], axis=1) \
        if len(joints) else np.zeros((mesh.vertex_count, 0), dtype=bool)
