"""The capsule prior of an export (``runtime/prior.py``): the model is fitted to what it misses.

- **Capsules**: fitted to the skin alone (``capsules.fit_capsules``).
- **Occlusion**: each vertex's ambient occlusion in the rest pose, baked at the
  training rays (one frame): what shadows it from within its own bones.
- **Radius scale**: of RADIUS_SCALES, the one whose prior alone has the least E on
  TUNING_SAMPLES training frames evenly spread over the clips (their bake is the
  training's own, so with a cache it is traced once).

Measured against the same model without it, and against every capsule baseline, in
docs/NOTEBOOK.md ("A prior from the skeleton").
"""

import numpy as np

from ..runtime.prior import CapsulePrior
from .bake import bake, posed_samples
from .baselines import ambient_occlusion
from .capsules import fit_capsules
from .frames import PoseSample, evenly_spread, fold_group, pose_of
from .metrics import transfer_error

RADIUS_SCALES = (0.7, 1.0, 1.3, 1.6, 2.0)  # of the fitted radii
TUNING_SAMPLES = 16


def export_prior(character, frames, settings, *, jobs=1, cache=None, progress=True):
    """The :class:`CapsulePrior` of ``character`` (exporter Character) for training ``frames``."""
    rest = PoseSample("rest pose", 0.0, pose=character.skeleton.rest_pose())
    clip_frames = [f for f in frames if fold_group(f) is not None] or frames
    tuning = [clip_frames[i] for i in evenly_spread(len(clip_frames), TUNING_SAMPLES)]
    baked = bake(character, [rest] + tuning, settings, jobs=jobs, cache=cache, progress=progress).transfer
    occlusion = np.clip(ambient_occlusion(baked[0]), 0.0, 1.0)
    capsules = fit_capsules(character.mesh)
    order = settings.order

    def prior(scale):
        return CapsulePrior(capsules.joints, capsules.ends, capsules.radii * scale, occlusion, character.mesh)

    def error(scale):
        transfers = PriorTransfers(character, prior(scale), order)
        return transfer_error(np.stack([transfers(frame) for frame in tuning]), baked[1:])

    return prior(min(RADIUS_SCALES, key=error))


class PriorTransfers:
    """``transfers(frame)``: the prior's transfer ``(V, n²)`` of one frame in the
    character frame, as the bake poses it (``bake.posed_samples``); it pickles, so a
    cluster's workers subtract it where they bake."""

    def __init__(self, character, prior, order):
        self.character, self.prior, self.order = character, prior, order

    def __call__(self, frame):
        character = self.character
        rig, pose = character.rig.clone(), character.skeleton.rest_pose()
        pose_of(character, frame, pose)
        joint_matrices = np.linalg.inv(rig.character_frame(pose)) @ rig.palette(pose)
        positions, normals = next(posed_samples(character, [frame]))
        return self.prior.transfer(positions, normals, joint_matrices, self.order)
