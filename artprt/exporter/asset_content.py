"""What a .prt holds for an imported character: its tensors and metadata document.

The format package knows nothing of glTF; this is where an imported character's parts
go to the codec (``format/codec.py``) and its source file becomes metadata.
"""

from pathlib import Path

import numpy as np

from ..format import SH_CONVENTION, codec, write_asset
from ..format.container import file_sha256

CHARACTER_FRAME = ("the root joint's global rotation and translation, scale removed; the root is the "
                   "skin joint nearest the scene root, ties to the lowest source node index")


def write_character_asset(character, path, model=None, metadata=None, clips=True):
    """Write ``character`` (and an optional ``model``: stored tensors, as
    ``fit.ReducedModel.stored()`` gives them) as a .prt file; ``metadata`` adds or
    overrides keys; ``clips=False`` leaves the animation out."""
    tensors = character_tensors(character, clips)
    tensors.update(model or {})
    write_asset(path, tensors, {**character_metadata(character, clips=clips), **(metadata or {})})


def character_tensors(character, clips=True):
    """Mesh, skin, skeleton and (unless ``clips`` is False) clip tensors of a character."""
    factors = [m["base_color_factor"] for m in character.materials]
    return codec.character_tensors(character.skeleton, character.mesh, character.clips.values() if clips else (),
                                   texcoords=character.texcoords, material_index=character.material_index,
                                   base_color_factors=factors)


def character_metadata(character, sh_order=None, clips=True):
    """The metadata document of a character (``sh`` only once there is a model, the
    clip list only with the clips)."""
    skeleton = character.skeleton
    doc = {
        "source": {"file": Path(character.source).name, "sha256": file_sha256(character.source)},
        "skeleton": {"names": list(skeleton.names)},
        "character_frame": {"definition": CHARACTER_FRAME, "root_node": skeleton.root_joint},
        "animation": [{"name": c.name, "duration": round(c.duration, 6)} for c in character.clips.values()],
        "materials": [{"name": m["name"], "base_color_texture": m["base_color_texture"]}
                      for m in character.materials],
    }
    if sh_order:
        doc["sh"] = {"order": sh_order, "convention": SH_CONVENTION}
    if not clips:
        del doc["animation"]
    return doc


def check_exported_from(runtime, character, source, asset, error=ValueError):
    """Raise ``error`` unless the glTF ``source``'s imported ``character`` has the
    skeleton and mesh of the asset's ``runtime`` character: what tells a wrong pair of
    files apart when the asset records no SHA-256 of its source."""
    problem = skeleton_and_mesh_difference(runtime, character)
    if problem:
        raise error(f"{source}: is not the file {Path(asset).name} was exported from ({problem})")


def skeleton_and_mesh_difference(runtime, character):
    """The first difference between two characters' skeletons and meshes, or None."""
    for what, ours, theirs in (("skeleton nodes", runtime.skeleton.node_count, character.skeleton.node_count),
                               ("skin joints", len(runtime.skeleton.joints), len(character.skeleton.joints)),
                               ("vertices", runtime.mesh.vertex_count, character.mesh.vertex_count),
                               ("triangles", len(runtime.mesh.triangles), len(character.mesh.triangles))):
        if ours != theirs:
            return f"the asset has {ours} {what}, the glTF {theirs}"
    for index, (ours, theirs) in enumerate(zip(runtime.skeleton.names, character.skeleton.names)):
        if ours != theirs:
            return f"skeleton node {index} is {ours!r} in the asset, {theirs!r} in the glTF"
    if not np.array_equal(runtime.skeleton.joints, character.skeleton.joints):
        return "the skin joints are other nodes"
    if not np.array_equal(runtime.mesh.triangles, character.mesh.triangles):
        return "the triangles join other vertices"
    return None
