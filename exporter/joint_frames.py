"""Baked transfer turned from the character frame into each vertex's joint frame
(``runtime.joint_frames``), for a model of joint-frame blocks (FORMAT.md §3.6).

Each vertex lives in the frame of its largest skin weight's palette entry. Measured on
RobotExpressive (the full linear fit; 154 held-out frames and 40 dynamic poses, seed
0): held-out E 0.092 in the character frame, 0.082 in joint frames; dynamic poses
0.230 and 0.189. The error metric weighs each band's energy, which a rotation keeps,
so E is the same in either frame when truth and estimate turn alike.
"""

import numpy as np

from ..runtime.joint_frames import character_to_joint
from ..runtime.sh import rotate_sh
from .frames import frame_pose


def strongest_entries(mesh):
    """The palette entry of each vertex's largest skin weight ``(V,)``."""
    return mesh.joints[np.arange(mesh.vertex_count), np.argmax(mesh.weights, axis=1)]


def to_joint_frames(character, frames, transfer):
    """Turn ``transfer`` ``(N, V, n²)`` of ``frames``, baked in the character frame, into
    each vertex's joint frame, in place."""
    for index, turned in enumerate(in_joint_frames(character, frames, transfer)):
        transfer[index] = turned
    return transfer


def in_joint_frames(character, frames, transfers):
    """Each frame's transfer ``(V, n²)`` of ``transfers`` (any iterable, in the order of
    ``frames``) turned into each vertex's joint frame, one frame at a time."""
    entries = strongest_entries(character.mesh)
    pose = character.skeleton.rest_pose()
    for frame, transfer in zip(frames, transfers):
        to_joint = character_to_joint(character.rig, frame_pose(character, frame, pose))
        yield rotate_sh(transfer, to_joint[entries], int(np.sqrt(transfer.shape[-1])))
