"""The lean side of artprt: load a character, pose and light its instances, shade them.

    character = Character.load("hero.prt")          # immutable, shared
    crowd = character.new_instances(32)             # per-instance state, reused every frame
    character.sample(crowd, "walk", times, wrap="loop")  # or write crowd.poses yourself
    character.evaluate_weights(crowd, lighting)     # GPU path: palettes and block weights
    character.evaluate(crowd, lighting)             # CPU path: + positions, normals, radiance

``Lighting`` is SH radiance (presets, images, JSON: ``load_lighting``); ``Renderer``
draws instances with moderngl, imported only when it is used. Nothing here imports
scipy, trimesh, pygltflib or Embree; the exporter poses and skins with exactly this code.
Every stage runs on one BLAS thread (``set_blas_threads``); docs/RUNTIME.md is the guide.
"""

from .character import Character, blend_poses, open_exported
from .clips import Clip
from .instances import Instances
from .light_files import LightSourceError, load_lighting
from .lighting import Lighting, LightingError
from .skeleton import Pose
from .threads import set_blas_threads

__all__ = ["Character", "Clip", "Instances", "LightSourceError", "Lighting", "LightingError", "Pose", "Renderer",
           "blend_poses", "load_lighting", "open_exported", "set_blas_threads"]


def __getattr__(name):
    """``Renderer`` on first use, so that importing the runtime never imports moderngl."""
    if name == "Renderer":
        from .render import Renderer

        return Renderer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
