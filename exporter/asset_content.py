"""What a .prt holds for an imported character: its tensors and metadata document.

The format package knows nothing of glTF; this is where a :class:`Character` becomes
the flat arrays of FORMAT.md. Index tensors get the smallest unsigned type that holds
them; skin weights are stored as 16-bit unorms (error < 1/65535, rows sum exactly).
"""

import hashlib
import os
from pathlib import Path

import numpy as np

from ..format import SH_CONVENTION, write_asset
from ..format.container import open_regular
from ..format.quantize import weights_to_unorm16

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
    tensors = {**mesh_tensors(character), **skin_tensors(character.mesh, character.skeleton.node_count),
               **skeleton_tensors(character.skeleton)}
    for index, clip in enumerate(character.clips if clips else []):
        tensors.update(clip_tensors(index, clip, character.skeleton.node_count))
    return tensors


def mesh_tensors(character):
    mesh = character.mesh
    tensors = {
        "mesh/positions": mesh.positions.astype(np.float32),
        "mesh/normals": mesh.normals.astype(np.float32),
        "mesh/triangles": mesh.triangles.astype(index_dtype(mesh.vertex_count)),
    }
    if len(mesh.flat_triangles):
        tensors["mesh/flat_triangles"] = mesh.flat_triangles.astype(index_dtype(len(mesh.triangles)))
    if character.texcoords is not None:
        tensors["mesh/texcoords"] = character.texcoords.astype(np.float32)
    if character.materials:
        tensors["mesh/material_index"] = character.material_index.astype(np.int16)
        tensors["mesh/base_color_factor"] = np.array(
            [m["base_color_factor"] for m in character.materials], dtype=np.float32).reshape(-1, 4)
    return tensors


def skin_tensors(mesh, node_count):
    return {
        "skin/joints": mesh.joints.astype(index_dtype(mesh.palette_size, smallest=np.uint8)),
        "skin/weights": weights_to_unorm16(mesh.weights),
        "skin/palette_nodes": mesh.palette_nodes.astype(index_dtype(node_count)),
        "skin/inverse_binds": mesh.inverse_binds.astype(np.float32),
    }


def skeleton_tensors(skeleton):
    rest = skeleton.rest
    return {
        "skeleton/parents": skeleton.parents.astype(np.int32),
        "skeleton/rest_translation": rest.translation.astype(np.float32),
        "skeleton/rest_rotation": rest.rotation.astype(np.float32),
        "skeleton/rest_scale": rest.scale.astype(np.float32),
        "skeleton/joints": skeleton.joints.astype(index_dtype(skeleton.node_count)),
        "skeleton/node_ids": skeleton.node_ids.astype(np.uint32),
    }


def clip_tensors(index, clip, node_count):
    """One set of flat key arrays per channel group (path) of a clip, as
    :class:`runtime.clips.ChannelGroup` holds them."""
    tensors = {}
    for group in clip.groups:
        prefix = f"clips/{index}/{group.path}"
        tensors[f"{prefix}/nodes"] = group.nodes.astype(index_dtype(node_count))
        tensors[f"{prefix}/interpolation"] = group.interpolation.astype(np.uint8)
        tensors[f"{prefix}/key_offsets"] = np.append(group.first, group.last[-1] + 1).astype(np.uint32)
        tensors[f"{prefix}/times"] = group.times.astype(np.float32)
        tensors[f"{prefix}/values"] = group.values.astype(np.float32)
        if group.any_cubic:
            tensors[f"{prefix}/in_tangents"] = group.in_tangents.astype(np.float32)
            tensors[f"{prefix}/out_tangents"] = group.out_tangents.astype(np.float32)
    return tensors


def character_metadata(character, sh_order=None, clips=True):
    """The metadata document of a character (``sh`` only once there is a model, the
    clip list only with the clips)."""
    skeleton = character.skeleton
    doc = {
        "source": {"file": Path(character.source).name, "sha256": file_sha256(character.source)},
        "skeleton": {"names": list(skeleton.names)},
        "character_frame": {"definition": CHARACTER_FRAME, "root_node": skeleton.root_joint},
        "animation": [{"name": c.name, "duration": round(c.duration, 6)} for c in character.clips],
        "materials": [{"name": m["name"], "base_color_texture": m["base_color_texture"]}
                      for m in character.materials],
    }
    if sh_order:
        doc["sh"] = {"order": sh_order, "convention": SH_CONVENTION}
    if not clips:
        del doc["animation"]
    return doc


def index_dtype(count, smallest=np.uint16):
    """The smallest unsigned dtype (from ``smallest`` up) whose values reach ``count - 1``."""
    for dtype in (np.uint8, np.uint16, np.uint32):
        if np.dtype(dtype).itemsize >= np.dtype(smallest).itemsize and count <= np.iinfo(dtype).max + 1:
            return dtype
    raise ValueError(f"{count} items do not fit 32-bit indices")


def file_sha256(path):
    """The SHA-256 of a regular file (a FIFO is refused, not waited on)."""
    digest = hashlib.sha256()
    with os.fdopen(open_regular(path), "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def open_exported(source, asset, error=ValueError):
    """The runtime character of ``asset``, which must hold a model and have been exported
    from the glTF ``source`` (checked by its SHA-256); ``error`` is raised, with one
    line naming the file, when it is not."""
    from ..runtime import Character

    try:
        character = Character.load(asset)
    except (OSError, ValueError) as exc:
        message = str(exc)
        raise error(message if message.startswith(str(asset)) else f"{asset}: {message}") from None
    if character.model is None:
        raise error(f"{asset}: has no transfer model (export it with artprt export)")
    try:
        digest = file_sha256(source)
    except OSError as exc:
        raise error(f"{source}: cannot read file ({exc.strerror or exc})") from None
    recorded = character.metadata.get("source", {}).get("sha256")
    if recorded and recorded != digest:
        raise error(f"{source}: is not the file {Path(asset).name} was exported from "
                    f"({character.metadata['source'].get('file')}, sha256 differs)")
    return character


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
