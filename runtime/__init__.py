"""The lean side of artprt: posing, skinning, transfer and shading, numpy only.

Nothing here imports scipy, trimesh, pygltflib or Embree; moderngl is imported only by
the GL path. The exporter poses and skins with exactly this code.
"""

from .character import Character, blend_poses
from .clips import Channel, Clip
from .features import FEATURE_KINDS, PoseFeatures
from .instances import Instances
from .lighting import Lighting
from .rig import Rig
from .skeleton import Pose, Skeleton
from .skinning import SkinnedMesh, SkinningWork
from .transfer_model import BlockTransferModel, TransferModel

__all__ = ["BlockTransferModel", "Channel", "Character", "Clip", "FEATURE_KINDS", "Instances", "Lighting", "Pose",
           "PoseFeatures", "Rig", "Skeleton", "SkinnedMesh", "SkinningWork", "TransferModel", "blend_poses"]
