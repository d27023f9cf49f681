"""Baked transfer turned from the character frame into each vertex's joint frame
(``runtime.joint_frames``), for a model of joint-frame blocks (FORMAT.md §3.6).

Each vertex lives in the frame of its largest skin weight's palette entry (joints of
few vertices lend theirs to an ancestor: :func:`frame_entries`). Measured on
RobotExpressive (the full linear fit; 154 held-out frames and 40 dynamic poses, seed
0): held-out E 0.092 in the character frame, 0.082 in joint frames; dynamic poses
0.230 and 0.189. The error metric weighs each band's energy, which a rotation keeps,
so E is the same in either frame when truth and estimate turn alike.
"""

import numpy as np

from ..runtime.joint_frames import character_to_joint
from ..runtime.sh import rotate_sh
from .frames import frame_pose


SMALL_JOINT = 64  # vertices; a joint that moves fewer lends them to its nearest ancestor's frame


def strongest_entries(mesh):
    """The palette entry of each vertex's largest skin weight ``(V,)``."""
    return mesh.joints[np.arange(mesh.vertex_count), np.argmax(mesh.weights, axis=1)]


def frame_entries(rig, smallest=SMALL_JOINT):
    """The palette entry in whose frame each vertex's transfer lives ``(V,)``: that of
    its largest skin weight, except that a joint with fewer than ``smallest`` such
    vertices lends them to its nearest ancestor entry that has more (or the topmost
    one): a hand's finger bones to the hand.

    Every frame costs a light rotation and each joint at least one block, while small
    joints are stiff parts of their parent's surface. Measured on RobotExpressive (39
    frames to 17, 81 blocks of 128 to 65): held-out E 0.095 against 0.096, dynamic E
    0.148 either way, 798 KB against 863 KB (``artprt export`` and ``evaluate --dynamic
    40`` on the standard split).
    """
    entries = strongest_entries(rig.mesh)
    nodes, parents = rig.mesh.palette_nodes, rig.skeleton.parents
    entry_of_node = {int(node): entry for entry, node in reversed(list(enumerate(nodes)))}
    counts = np.bincount(entries, minlength=len(nodes))

    def parent_entry(entry):
        node = int(parents[nodes[entry]])
        while node >= 0 and node not in entry_of_node:
            node = int(parents[node])
        return entry_of_node.get(node)

    owner = np.arange(len(nodes))
    for entry in range(len(nodes)):
        while counts[owner[entry]] < smallest and parent_entry(owner[entry]) is not None:
            owner[entry] = parent_entry(owner[entry])
    return owner[entries]


def to_joint_frames(character, frames, transfer):
    """Turn ``transfer`` ``(N, V, n²)`` of ``frames``, baked in the character frame, into
    each vertex's joint frame, in place."""
    for index, turned in enumerate(in_joint_frames(character, frames, transfer)):
        transfer[index] = turned
    return transfer


def in_joint_frames(character, frames, transfers):
    """Each frame's transfer ``(V, n²)`` of ``transfers`` (any iterable, in the order of
    ``frames``) turned into each vertex's joint frame, one frame at a time."""
    entries = frame_entries(character.rig)
    pose = character.skeleton.rest_pose()
    for frame, transfer in zip(frames, transfers):
        to_joint = character_to_joint(character.skeleton, character.mesh, frame_pose(character, frame, pose))
        yield rotate_sh(transfer, to_joint[entries], int(np.sqrt(transfer.shape[-1])))
