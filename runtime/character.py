"""A character loaded from a .prt asset: skeleton, skinned mesh, clips and transfer model,
with no glTF in sight."""

import numpy as np

from ..format import read_asset
from ..format.quantize import skin_weights
from .clips import CUBICSPLINE, PATHS, Channel, Clip
from .features import PoseFeatures
from .rig import Rig
from .skeleton import Pose, Skeleton
from .skinning import SkinnedMesh
from .transfer_model import TransferModel


class Character:
    """``Character.load(path)``; ``clips[name].sample(t)`` gives a pose and
    ``transfer(pose)`` its per-vertex SH transfer in the character frame."""

    def __init__(self, rig, clips, features, model, metadata):
        self.rig, self.clips, self.features, self.model, self.metadata = rig, clips, features, model, metadata
        self._features = None if features is None else np.empty(features.count)

    @classmethod
    def load(cls, path):
        asset = read_asset(path)
        doc = asset.metadata
        skeleton = _skeleton(asset, doc["skeleton"]["names"])
        rig = Rig(skeleton, _mesh(asset))
        clips = {clip.name: clip for clip in clips_from_asset(asset, skeleton.rest)}
        model = features = None
        if "model/coefficients" in asset:
            model = TransferModel.from_asset(asset)
            features = PoseFeatures(skeleton, doc["pose_features"]["kind"])
        return cls(rig, clips, features, model, doc)

    @property
    def skeleton(self):
        return self.rig.skeleton

    @property
    def mesh(self):
        return self.rig.mesh

    @property
    def sh_order(self):
        return self.metadata["sh"]["order"]

    def rest_pose(self):
        return self.skeleton.rest_pose()

    def pose_features(self, pose):
        return self.features.compute(pose, out=self._features)

    def transfer(self, pose, out=None):
        """Transfer ``(V, n²)`` float32 of ``pose``, in the character frame and vertex order."""
        if self.model is None:
            raise ValueError(f"{self.metadata.get('source', {}).get('file', 'this asset')} has no transfer model")
        return self.model.evaluate(self.pose_features(pose), out=out)


def _skeleton(asset, names):
    rest = Pose(asset["skeleton/rest_translation"].astype(np.float64),
                asset["skeleton/rest_rotation"].astype(np.float64),
                asset["skeleton/rest_scale"].astype(np.float64))
    node_ids = asset["skeleton/node_ids"] if "skeleton/node_ids" in asset else np.arange(len(names))
    return Skeleton(list(names), asset["skeleton/parents"].astype(np.int64), rest,
                    asset["skeleton/joints"].astype(np.int64), np.asarray(node_ids, dtype=np.int64))


def _mesh(asset):
    return SkinnedMesh(asset["mesh/positions"], asset["mesh/normals"], asset["mesh/triangles"],
                       asset["skin/joints"], skin_weights(asset["skin/weights"]), asset["skin/palette_nodes"],
                       asset["skin/inverse_binds"])


def clips_from_asset(asset, rest):
    """The runtime clips of an asset's ``clips/`` tensors (those it stores)."""
    return [_clip(asset, i, entry["name"], rest) for i, entry in enumerate(asset.metadata.get("animation", []))
            if any(name.startswith(f"clips/{i}/") for name in asset.tensors)]


def _clip(asset, index, name, rest):
    channels = []
    for path in PATHS:
        prefix = f"clips/{index}/{path}"
        if f"{prefix}/nodes" not in asset:
            continue
        offsets = asset[f"{prefix}/key_offsets"]
        tangents = f"{prefix}/in_tangents" in asset
        for c, (node, kind) in enumerate(zip(asset[f"{prefix}/nodes"], asset[f"{prefix}/interpolation"])):
            keys = slice(int(offsets[c]), int(offsets[c + 1]))
            cubic = tangents and kind == CUBICSPLINE
            channels.append(Channel(int(node), path, int(kind), asset[f"{prefix}/times"][keys],
                                    asset[f"{prefix}/values"][keys],
                                    asset[f"{prefix}/in_tangents"][keys] if cubic else None,
                                    asset[f"{prefix}/out_tangents"][keys] if cubic else None))
    return Clip(name, channels, rest)
