"""Baked transfer turned from the character frame into each vertex's joint frame
(``runtime.joint_frames``), for a model of joint-frame blocks (FORMAT.md §3.6).

Each vertex lives in the frame of its largest skin weight's palette entry (joints of
few vertices lend theirs to an ancestor: :func:`frame_entries`); what that gains is
in docs/NOTEBOOK.md, "Joint frames". The error metric weighs each band's energy,
which a rotation keeps, so E is the same in either frame when truth and estimate turn
alike.
"""

import numpy as np

from ..runtime.joint_frames import character_to_joint
from ..runtime.sh import sh_rotation
from .frames import pose_of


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
    joints are stiff parts of their parent's surface (docs/NOTEBOOK.md, "Joint frames").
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


def to_joint_frames(character, frames, transfer, out):
    """``transfer`` ``(N, V, n²)`` of ``frames``, baked in the character frame, turned
    into each vertex's joint frame, into ``out`` (which may be ``transfer``)."""
    turn = JointFrameTurn(character)
    for index, frame in enumerate(frames):
        out[index] = turn(frame, transfer[index])
    return out


def in_joint_frames(character, frames, transfers):
    """Each frame's transfer ``(V, n²)`` of ``transfers`` (any iterable, in the order of
    ``frames``) turned into each vertex's joint frame, one frame at a time."""
    turn = JointFrameTurn(character)
    for frame, transfer in zip(frames, transfers):
        yield turn(frame, transfer)


class JointFrameTurn:
    """``turn(frame, transfer)``: one frame's transfer ``(V, n²)`` turned from the
    character frame into each vertex's joint frame (float64).

    A frame's vertices share few rotations (one per frame entry), so each entry's SH
    rotation matrix turns its vertices in one product."""

    def __init__(self, character):
        self.character = character
        entries = frame_entries(character.rig)
        self.entries = np.unique(entries)
        self.members = [np.flatnonzero(entries == entry) for entry in self.entries]
        self.pose = character.skeleton.rest_pose()

    def __call__(self, frame, transfer):
        character = self.character
        to_joint = character_to_joint(character.skeleton, character.mesh, pose_of(character, frame, self.pose))
        turns = sh_rotation(to_joint[self.entries], int(np.sqrt(transfer.shape[-1])))
        turned = np.empty(transfer.shape, dtype=np.float64)
        for vertices, turn in zip(self.members, turns):
            turned[vertices] = transfer[vertices] @ turn.T
        return turned
