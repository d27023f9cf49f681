"""The lean side of artprt: posing, skinning and (later) shading, numpy only.

Nothing here imports scipy, trimesh, pygltflib or Embree; moderngl is imported only by
the GL path. The exporter poses and skins with exactly this code.
"""

from .clips import Channel, Clip
from .rig import Rig
from .skeleton import Pose, Skeleton
from .skinning import SkinnedMesh, SkinningWork

__all__ = ["Channel", "Clip", "Pose", "Rig", "Skeleton", "SkinnedMesh", "SkinningWork"]
