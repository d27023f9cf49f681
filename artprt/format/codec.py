"""The codec: a character's parts as the named tensors of FORMAT.md, and back.

Every tensor name is the schema's (looked up there, so a name the schema does not know
fails here, not in a reader of another language). Writing takes the parts by their
attributes (a skinned mesh, a skeleton, clips' channel groups, a model's float
arrays), so this package needs none of their classes; reading gives the keyword
arrays the runtime's constructors take. Index tensors are stored in the smallest
unsigned type the schema allows that holds them; skin weights as 16-bit unorms.
"""

import numpy as np

from .container import DTYPE_NAMES
from .quantize import decoded, encode, skin_weights, weights_to_unorm16
from .schema import BLOCK_GROUPS, BY_NAME, PATH_WIDTH, RANGE_FIELDS, match

STORED_DTYPES = {name: dtype for dtype, name in DTYPE_NAMES.items()}
ITEM_BYTES = {"F32": 4, "F16": 2, "I8": 1}
MESH_FIELDS = ("positions", "normals", "triangles", "flat_triangles")
SKIN_FIELDS = ("joints", "weights", "palette_nodes", "inverse_binds")
PATHS = tuple(PATH_WIDTH)  # translation, rotation, scale: skeleton/rest_<path> and a clip's paths
CLIP_FIELDS = ("nodes", "interpolation", "key_offsets", "times", "values", "in_tangents", "out_tangents")
BLOCK_MODEL_FIELDS = ("coefficients", "feature_mean", "pose_basis", "projection", "basis", "rows", "frames",
                      *RANGE_FIELDS)
MODEL_FIELDS = ("coefficients", "feature_mean", "pose_basis", "vertex_basis", *RANGE_FIELDS)
PRIOR_FIELDS = ("capsule_joints", "capsule_ends", "capsule_radii", "occlusion")


def field_of(name):
    """The schema field of a tensor name (clip names by their pattern); KeyError if none."""
    found = match(name)
    if found is None:
        raise KeyError(f"{name} is not a tensor of the schema")
    return found[0]


def index_dtype(count, smallest=np.uint16):
    """The smallest unsigned dtype (from ``smallest`` up) whose values reach ``count - 1``."""
    for dtype in (np.uint8, np.uint16, np.uint32):
        if np.dtype(dtype).itemsize >= np.dtype(smallest).itemsize and count <= np.iinfo(dtype).max + 1:
            return dtype
    raise ValueError(f"{count} items do not fit 32-bit indices")


def stored(name, values, count=None):
    """``values`` as tensor ``name`` stores them: indices (into ``count`` items) in the
    smallest unsigned dtype the schema allows, everything else in its first dtype."""
    allowed = [STORED_DTYPES[d] for d in field_of(name).dtypes]
    if count is not None:
        dtype = index_dtype(count, smallest=min(allowed, key=lambda d: np.dtype(d).itemsize))
        if dtype not in allowed:
            raise ValueError(f"{name}: {count} items need {np.dtype(dtype)}, which the schema does not allow")
        return np.asarray(values).astype(dtype)
    return np.asarray(values).astype(allowed[0])


# -- writing ----------------------------------------------------------------------------


def mesh_tensors(mesh, node_count, texcoords=None, material_index=None, base_color_factors=None):
    """The ``mesh/`` and ``skin/`` tensors of a skinned mesh bound to a skeleton of
    ``node_count`` nodes, with the optional per-vertex texture coordinates and
    materials (``base_color_factors`` ``(M, 4)``)."""
    tensors = {"mesh/positions": stored("mesh/positions", mesh.positions),
               "mesh/normals": stored("mesh/normals", mesh.normals),
               "mesh/triangles": stored("mesh/triangles", mesh.triangles, len(mesh.positions))}
    if len(mesh.flat_triangles):
        tensors["mesh/flat_triangles"] = stored("mesh/flat_triangles", mesh.flat_triangles, len(mesh.triangles))
    if texcoords is not None:
        tensors["mesh/texcoords"] = stored("mesh/texcoords", texcoords)
    if base_color_factors is not None and len(base_color_factors):
        tensors["mesh/material_index"] = stored("mesh/material_index", material_index)
        tensors["mesh/base_color_factor"] = stored("mesh/base_color_factor",
                                                   np.reshape(base_color_factors, (-1, 4)))
    tensors.update({
        "skin/joints": stored("skin/joints", mesh.joints, len(mesh.palette_nodes)),
        "skin/weights": weights_to_unorm16(mesh.weights),
        "skin/palette_nodes": stored("skin/palette_nodes", mesh.palette_nodes, node_count),
        "skin/inverse_binds": stored("skin/inverse_binds", mesh.inverse_binds),
    })
    return tensors


def skeleton_tensors(skeleton):
    """The ``skeleton/`` tensors."""
    nodes = len(skeleton.parents)
    tensors = {"skeleton/parents": stored("skeleton/parents", skeleton.parents)}
    for path in PATHS:
        tensors[f"skeleton/rest_{path}"] = stored(f"skeleton/rest_{path}", getattr(skeleton.rest, path))
    tensors["skeleton/joints"] = stored("skeleton/joints", skeleton.joints, nodes)
    tensors["skeleton/node_ids"] = stored("skeleton/node_ids", skeleton.node_ids)
    return tensors


def character_tensors(skeleton, mesh, clips=(), **mesh_extras):
    """Skeleton, mesh and skin, and every clip of ``clips`` (numbered in order)."""
    nodes = len(skeleton.parents)
    tensors = {**mesh_tensors(mesh, nodes, **mesh_extras), **skeleton_tensors(skeleton)}
    for index, clip in enumerate(clips):
        tensors.update(clip_tensors(index, clip, nodes))
    return tensors


def clip_tensors(index, clip, node_count):
    """One set of flat key arrays per channel group (path) of a clip, as
    ``runtime.clips.ChannelGroup`` holds them."""
    tensors = {}
    for group in clip.groups:
        prefix = f"clips/{index}/{group.path}"
        tensors[f"{prefix}/nodes"] = stored(f"{prefix}/nodes", group.nodes, node_count)
        tensors[f"{prefix}/interpolation"] = stored(f"{prefix}/interpolation", group.interpolation)
        tensors[f"{prefix}/key_offsets"] = stored(f"{prefix}/key_offsets", np.append(group.first, group.last[-1] + 1))
        for name in ("times", "values") + (("in_tangents", "out_tangents") if group.any_cubic else ()):
            tensors[f"{prefix}/{name}"] = stored(f"{prefix}/{name}", getattr(group, name))
    return tensors


def tensor_name(group, field):
    """The name of model group ``group``'s tensor ``field`` (``joint_blocks``, ``basis``);
    KeyError where the schema has no such tensor. The one place a model's names are made."""
    name = f"{group}/{field}"
    if name not in BY_NAME:
        raise KeyError(f"{name} is not a tensor of the schema")
    return name


def model_tensors(group, arrays, encodings):
    """A transfer model's tensors as stored, from its arrays by field (``basis``, ...):
    float arrays under their ``encodings`` (field → F32, F16 or I8; F32 when absent,
    int8 with the scales the schema asks for), index arrays as they are."""
    _check_fields(group, encodings)
    tensors = {}
    for field, values in arrays.items():
        name = tensor_name(group, field)
        if values.dtype.kind in "iu":
            tensors[name] = values
        else:
            tensors.update(encode(name, values, encodings.get(field, "F32"), per_block_scales(group, field)))
    return tensors


def _check_fields(group, encodings):
    """An encoding named by anything but a field of ``group`` is a caller's slip, not a default."""
    for field in encodings:
        tensor_name(group, field)


def per_block_scales(group, field):
    """Whether the int8 tensor ``field`` of ``group`` has a scale per block and column
    (else per column)."""
    return BY_NAME[tensor_name(group, field)].block_scales


def tensor_bytes(shape, encoding, per_block=False):
    """Stored bytes of one tensor of ``shape`` under ``encoding``: its values, and an int8
    tensor's per-column (or per block and column) scale and offset."""
    companions = (shape[0] * shape[-1] if per_block else shape[-1]) if encoding == "I8" else 0
    return int(np.prod(shape)) * ITEM_BYTES[encoding] + 8 * companions


def model_bytes(group, shapes, encodings):
    """Stored bytes of model tensors of ``group`` with these shapes (field → shape) under
    ``encodings`` (field → encoding; F32 when absent), before they are made."""
    _check_fields(group, encodings)
    return sum(tensor_bytes(shape, encodings.get(field, "F32"), per_block_scales(group, field))
               for field, shape in shapes.items())


# -- reading ----------------------------------------------------------------------------


def prior_tensors(joints, ends, radii, occlusion, palette_size):
    """The ``prior/`` tensors of a capsule prior: capsule joints (palette entries),
    segment ends ``(Q, 2, 3)`` and radii in bind space, each vertex's static occlusion
    (float16: it only scales a term the learned model corrects)."""
    return {"prior/capsule_joints": stored("prior/capsule_joints", joints, palette_size),
            "prior/capsule_ends": np.asarray(ends, dtype=np.float32).reshape(-1, 2, 3),
            "prior/capsule_radii": np.asarray(radii, dtype=np.float32),
            "prior/occlusion": np.asarray(occlusion, dtype=np.float16)}


def prior_arrays(tensors):
    """The capsule prior's arrays by field (float32, int64 joints), or None when the
    asset has none."""
    if "prior/occlusion" not in tensors:
        return None
    arrays = {field: tensors[f"prior/{field}"] for field in PRIOR_FIELDS}
    arrays["capsule_joints"] = arrays["capsule_joints"].astype(np.int64)
    arrays["occlusion"] = arrays["occlusion"].astype(np.float32)
    return arrays


def mesh_arrays(tensors):
    """The keyword arrays of ``runtime.SkinnedMesh``."""
    arrays = {name: tensors[f"mesh/{name}"] for name in MESH_FIELDS if f"mesh/{name}" in tensors}
    arrays.update({name: tensors[f"skin/{name}"] for name in SKIN_FIELDS})
    arrays["weights"] = skin_weights(arrays["weights"])
    return arrays


def skeleton_arrays(tensors):
    """``parents``, ``joints`` and ``node_ids`` (int64; node ids 0 … N−1 when not stored),
    and the rest pose's ``translation``, ``rotation`` and ``scale`` (float64)."""
    parents = tensors["skeleton/parents"].astype(np.int64)
    node_ids = tensors["skeleton/node_ids"] if "skeleton/node_ids" in tensors else np.arange(len(parents))
    rest = {path: tensors[f"skeleton/rest_{path}"].astype(np.float64) for path in PATHS}
    return {"parents": parents, "joints": tensors["skeleton/joints"].astype(np.int64),
            "node_ids": np.asarray(node_ids, dtype=np.int64), "rest": rest}


def clip_arrays(tensors, index):
    """``{path: {name: array}}`` of clip ``index``'s stored paths (names of CLIP_FIELDS;
    the tangents only where stored)."""
    paths = {}
    for path in PATHS:
        prefix = f"clips/{index}/{path}"
        if f"{prefix}/nodes" in tensors:
            paths[path] = {name: tensors[f"{prefix}/{name}"] for name in CLIP_FIELDS if f"{prefix}/{name}" in tensors}
    return paths


def model_arrays(tensors):
    """``(group, arrays)`` of the transfer model stored (``model``, ``blocks`` or
    ``joint_blocks``; float tensors decoded to float32, the keyword arrays of the
    runtime's model classes), or None when there is none."""
    for group, names in (("model", MODEL_FIELDS), *((g, BLOCK_MODEL_FIELDS) for g in BLOCK_GROUPS)):
        if f"{group}/coefficients" not in tensors:
            continue
        arrays = {}
        for name in names:
            full = f"{group}/{name}"
            if full in tensors:
                arrays[name] = decoded(tensors, full) if field_of(full).quantizable else tensors[full]
        return group, arrays
    return None


def renderer_arrays(tensors):
    """``texcoords`` ``(V, 2)`` and ``material_index`` ``(V,)`` (None when not stored),
    and ``albedo`` ``(V, 3)``: the linear base colour factor of each vertex's material,
    1 where it has none."""
    optional = {name: tensors[f"mesh/{name}"] if f"mesh/{name}" in tensors else None
                for name in ("texcoords", "material_index")}
    albedo = np.ones((len(tensors["mesh/positions"]), 3), np.float32)
    if "mesh/base_color_factor" in tensors and optional["material_index"] is not None:
        factors = np.vstack([tensors["mesh/base_color_factor"][:, :3], np.ones((1, 3), np.float32)])
        albedo = factors[optional["material_index"]]  # index −1 picks the last row: the default white
    return {**optional, "albedo": albedo}
