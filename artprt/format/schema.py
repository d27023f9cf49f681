"""The tensors of a .prt file: names, dtypes, symbolic shapes and the rules between them.

FORMAT.md is the prose of this table; the two change together. Checks are generators of
``(field, problem)`` so the reader can stop at the first and ``validate`` can list all.
Shape symbols are bound by the first tensor (in table order) that has them, then every
later tensor must agree; clip symbols (G channels, S keys, D value width) are scoped to
one clip and path.
"""

import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .container import DTYPE_NAMES

GROUPS = ("mesh", "skin", "skeleton", "model", "blocks", "joint_blocks", "prior", "clips")
MODEL_GROUPS = ("model", "blocks", "joint_blocks")  # an asset holds at most one transfer model
BLOCK_GROUPS = ("blocks", "joint_blocks")  # the same tensors; joint_blocks adds each block's frame
REQUIRED_GROUPS = ("mesh", "skin", "skeleton")
MODEL_DTYPES = ("F32", "F16", "I8")
QUANT_SUFFIXES = (".scale", ".offset")
PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
RANGE_FIELDS = ("feature_range", "coordinate_range")  # of every model group: the training poses' boxes
UNIT_QUATERNION = 1e-3  # how far from 1 a rotation's squared length may be: the runtime's pose tolerance
CLIP_NAME = re.compile(r"clips/(0|[1-9][0-9]{0,8})/(translation|rotation|scale)/([a-z_]+)")


@dataclass(frozen=True)
class Field:
    """One tensor of the schema; ``required`` means required whenever its group is."""

    name: str
    dtypes: tuple
    shape: tuple
    required: bool
    meaning: str
    block_scales: bool = False  # int8 companions per block and column (first and last axis), not per column

    @property
    def quantizable(self):
        return self.dtypes == MODEL_DTYPES


def _block_fields(group):
    """The tensors of a block model (FORMAT.md §3.5), under ``group`` (§3.6 adds frames)."""
    return [
        Field(f"{group}/feature_mean", MODEL_DTYPES, ("F",), True, "mean pose feature vector"),
        Field(f"{group}/pose_basis", MODEL_DTYPES, ("F", "A"), True, "pose components as columns"),
        Field(f"{group}/projection", MODEL_DTYPES, ("B", "A", "R"), True, "each block's own pose directions "
              "within the pose components", block_scales=True),
        Field(f"{group}/coefficients", MODEL_DTYPES, ("B", "K", "C", "R+1"), True, "transfer per block, vertex "
              "component, SH coefficient and [1, block pose direction]", block_scales=True),
        Field(f"{group}/basis", MODEL_DTYPES, ("B", "W", "K"), True, "each block's vertex components, a row per "
              "block slot", block_scales=True),
        Field(f"{group}/rows", ("U16", "U32"), ("V",), True, "the slot b·W + s of each vertex"),
        *_range_fields(group),
    ]


def _range_fields(group):
    """The boxes a runtime clamps a pose's features, then its principal coordinates, to
    (FORMAT.md §3.4)."""
    return [Field(f"{group}/{name}", ("F32",), (2, symbol), False, f"lowest and highest training value of each "
                  f"pose {name.split('_')[0]} (absent: no clamping)") for name, symbol in zip(RANGE_FIELDS, "FA")]


FIELDS = [
    Field("mesh/positions", ("F32",), ("V", 3), True, "bind-space vertex positions, metres"),
    Field("mesh/normals", ("F32",), ("V", 3), True, "bind-space unit vertex normals"),
    Field("mesh/triangles", ("U16", "U32"), ("T", 3), True, "vertex indices, counter-clockwise front faces"),
    Field("mesh/texcoords", ("F32",), ("V", 2), False, "TEXCOORD_0, glTF convention (origin top left)"),
    Field("mesh/material_index", ("I16",), ("V",), False, "material of each vertex, -1 for the default"),
    Field("mesh/base_color_factor", ("F32",), ("M", 4), False, "linear RGBA base colour of each material"),
    Field("mesh/flat_triangles", ("U16", "U32"), ("L",), False, "triangles whose corners are in no other "
          "triangle: the posed triangle's normal replaces their skinned normals"),
    Field("skin/joints", ("U8", "U16"), ("V", "I"), True, "palette index of each influence"),
    Field("skin/weights", ("F32", "U16"), ("V", "I"), True, "influence weights, rows sum to 1 (U16: k / 65535)"),
    Field("skin/palette_nodes", ("U16", "U32"), ("P",), True, "skeleton node of each palette entry"),
    Field("skin/inverse_binds", ("F32",), ("P", 4, 4), True, "inverse bind matrix of each palette entry, row-major"),
    Field("skeleton/parents", ("I32",), ("N",), True, "parent node index, -1 for a root; parents[i] < i"),
    Field("skeleton/rest_translation", ("F32",), ("N", 3), True, "rest local translation, metres"),
    Field("skeleton/rest_rotation", ("F32",), ("N", 4), True, "rest local rotation, unit quaternion x, y, z, w"),
    Field("skeleton/rest_scale", ("F32",), ("N", 3), True, "rest local scale"),
    Field("skeleton/joints", ("U16", "U32"), ("J",), True, "skin joints (node indices), increasing"),
    Field("skeleton/node_ids", ("U32",), ("N",), False, "each node's index in the source glTF"),
    Field("model/feature_mean", MODEL_DTYPES, ("F",), False, "mean pose feature vector (absent: zeros)"),
    Field("model/pose_basis", MODEL_DTYPES, ("F", "A"), False, "pose components (absent: identity, A = F)"),
    Field("model/coefficients", MODEL_DTYPES, ("K", "C", "A+1"), True, "transfer per vertex component, "
          "SH coefficient and [1, pose component]"),
    Field("model/vertex_basis", MODEL_DTYPES, ("V", "K"), False, "vertex components (absent: identity, K = V)"),
    *_range_fields("model"),
    *(field for group in BLOCK_GROUPS for field in _block_fields(group)),
    Field("joint_blocks/frames", ("U16", "U32"), ("B",), True, "palette entry in whose frame each block's "
          "transfer lives"),
    Field("prior/capsule_joints", ("U16", "U32"), ("Q",), True, "palette entry that carries each capsule"),
    Field("prior/capsule_ends", ("F32",), ("Q", 2, 3), True, "each capsule's segment ends, bind space"),
    Field("prior/capsule_radii", ("F32",), ("Q",), True, "each capsule's radius, > 0"),
    Field("prior/occlusion", ("F32", "F16"), ("V",), True, "each vertex's static ambient occlusion, in [0, 1]"),
    Field("clips/{clip}/{path}/nodes", ("U16", "U32"), ("G",), True, "animated node of each channel"),
    Field("clips/{clip}/{path}/interpolation", ("U8",), ("G",), True, "0 STEP, 1 LINEAR, 2 CUBICSPLINE"),
    Field("clips/{clip}/{path}/key_offsets", ("U32",), ("G+1",), True, "channel c's keys are "
          "key_offsets[c] .. key_offsets[c+1]-1"),
    Field("clips/{clip}/{path}/times", ("F32",), ("S",), True, "key times, seconds, increasing per channel"),
    Field("clips/{clip}/{path}/values", ("F32",), ("S", "D"), True, "key values (D = 4 for rotation, else 3)"),
    Field("clips/{clip}/{path}/in_tangents", ("F32",), ("S", "D"), False, "CUBICSPLINE in-tangents (zeros elsewhere)"),
    Field("clips/{clip}/{path}/out_tangents", ("F32",), ("S", "D"), False, "CUBICSPLINE out-tangents"),
]
BY_NAME = {f.name: f for f in FIELDS}
RANK = {f.name: i for i, f in enumerate(FIELDS)}
IDENTITY = {"model/pose_basis": ("A", "F"), "model/vertex_basis": ("K", "V")}


def group_of(name):
    """The group a tensor counts towards (``mesh``, ... or ``other``)."""
    head = name.split("/", 1)[0]
    return head if head in GROUPS and "/" in name else "other"


@lru_cache(maxsize=4096)
def match(name):
    """``(field, scope)`` of a tensor name, or None for a name the schema does not know;
    the scope of a clip tensor is its ``clips/<i>/<path>`` prefix, else ``""``."""
    if name in BY_NAME:
        return BY_NAME[name], ""
    found = CLIP_NAME.fullmatch(name)
    if found:
        field = BY_NAME.get(f"clips/{{clip}}/{{path}}/{found.group(3)}")
        if field:
            return field, name.rsplit("/", 1)[0]
    return None


def companion_of(name):
    """The tensor a ``.scale`` or ``.offset`` companion belongs to, when the schema
    knows it (else None)."""
    base, _, suffix = name.rpartition(".")
    return base if base and f".{suffix}" in QUANT_SUFFIXES and match(base) is not None else None


def known(name):
    """Whether the schema knows ``name``: one of its tensors or their companions."""
    return match(name) is not None or companion_of(name) is not None


def clip_scopes(names):
    """The ``clips/<i>/<path>`` prefixes present, in clip then path order."""
    scopes = {found[1] for found in map(match, names) if found and found[1]}
    return sorted(scopes, key=lambda s: (int(s.split("/")[1]), s))


class Dims:
    """Shape symbols bound so far, remembering which tensor bound each."""

    def __init__(self, preset=()):
        self.values, self.source = {}, {}
        for key, value, source in preset:
            self.values[key], self.source[key] = value, source

    def get(self, symbol, scope=""):
        return self.values.get((scope if symbol in "GSD" else "", symbol))

    def check(self, name, field, scope, shape, rename):
        """Bind or compare each dimension of ``shape``; a problem string or None."""
        if len(shape) != len(field.shape):
            return f"has {len(shape)} dimensions, expected {len(field.shape)} ({_spelled(field.shape)})"
        for size, symbol in zip(shape, field.shape):
            if isinstance(symbol, int):
                if size != symbol:
                    return f"shape {list(shape)} does not match ({_spelled(field.shape)})"
                continue
            base, extra = (symbol[:-2], 1) if symbol.endswith("+1") else (symbol, 0)
            base = rename.get(base, base)
            key = (scope if base in "GSD" else "", base)
            if key not in self.values:
                if size - extra < 0:
                    return f"shape {list(shape)}: {symbol} must be at least {extra}"
                self.values[key], self.source[key] = size - extra, name
            elif self.values[key] + extra != size:
                return (f"shape {list(shape)} does not match ({_spelled(field.shape)}): "
                        f"{base} = {self.values[key]} from {self.source[key]}")
        return None


def _spelled(shape):
    return ", ".join(str(s) for s in shape)


def check_tensors(tensors, sh_order=None):
    """Problems with the set of tensors, their dtypes and shapes; yields
    ``(field, problem)`` and finally returns the bound :class:`Dims` (via StopIteration)."""
    names = set(tensors)
    rename = {symbol: alias for name, (symbol, alias) in IDENTITY.items() if name not in names}
    preset = [(("", "C"), sh_order * sh_order, "metadata sh.order")] if sh_order else []
    dims = Dims(preset)
    yield from _missing(names)
    for name in sorted(names, key=_table_order):
        found = match(name)
        if found is None:
            continue
        field, scope = found
        a = tensors[name]
        dtype = DTYPE_NAMES.get(a.dtype) or str(a.dtype)
        if dtype not in field.dtypes:
            yield name, f"dtype {dtype} is not allowed (use {' or '.join(field.dtypes)})"
            continue
        if scope and (scope, "D") not in dims.values:
            dims.values[(scope, "D")] = PATH_WIDTH[scope.rsplit("/", 1)[1]]
            dims.source[(scope, "D")] = f"the {scope.rsplit('/', 1)[1]} path"
        problem = dims.check(name, field, scope, a.shape, rename if group_of(name) == "model" else {})
        if problem:
            yield name, problem
        if field.quantizable:
            yield from _companions(name, field, a, tensors)
    return dims


def _table_order(name):
    found = match(name)
    return (RANK[found[0].name], found[1]) if found else (len(FIELDS), name)


def _missing(names):
    present = {group_of(n) for n in names}
    for group in GROUPS:
        if group in REQUIRED_GROUPS or group in present:
            scopes = clip_scopes(names) if group == "clips" else [""]
            for field in FIELDS:
                if field.required and field.name.startswith(group + "/"):
                    for scope in scopes:
                        name = f"{scope}/{field.name.rsplit('/', 1)[1]}" if scope else field.name
                        if name not in names:
                            yield name, "is required but missing"
    for name in sorted(names):
        base, _, suffix = name.rpartition(".")
        if base and f".{suffix}" in QUANT_SUFFIXES and base not in names and match(base):
            yield name, f"is a quantization companion of {base}, which is missing"


def _companions(name, field, a, tensors):
    """An int8 tensor needs float32 ``.scale`` and ``.offset`` of its last dimension
    (of its first and last for per-block scales); other encodings must have neither."""
    shape = (a.shape[0], a.shape[-1]) if field.block_scales and a.ndim else a.shape[-1:]
    for suffix in QUANT_SUFFIXES:
        companion = tensors.get(name + suffix)
        if a.dtype != np.int8:
            if companion is not None:
                yield name + suffix, f"present but {name} is not int8"
        elif companion is None:
            yield name + suffix, f"is required because {name} is int8"
        elif companion.dtype != np.float32 or companion.shape != shape:
            yield name + suffix, (f"must be F32 of shape {list(shape)}, got "
                                  f"{DTYPE_NAMES.get(companion.dtype) or companion.dtype} {list(companion.shape)}")


# -- data scans -------------------------------------------------------------------------


def check_indices(tensors, dims):
    """Every index in range and every offset ordered: cheap scans the reader always does,
    because a runtime in another language would index memory with them."""
    n, v, p = dims.get("N"), dims.get("V"), dims.get("P")
    m = dims.get("M") or 0
    yield from _below("mesh/triangles", tensors, 0, v, "vertices")
    yield from _below("mesh/flat_triangles", tensors, 0, dims.get("T"), "triangles")
    yield from _below("skin/joints", tensors, 0, p, "palette entries")
    yield from _below("skin/palette_nodes", tensors, 0, n, "skeleton nodes")
    yield from _below("skeleton/joints", tensors, 0, n, "skeleton nodes")
    yield from _below("mesh/material_index", tensors, -1, m, "materials")
    b, w = dims.get("B"), dims.get("W")
    for group in BLOCK_GROUPS:
        yield from _blocks_not_empty(group, tensors, dims)
        yield from _below(f"{group}/rows", tensors, 0, None if b is None or w is None else b * w, "block slots")
    yield from _below("joint_blocks/frames", tensors, 0, p, "palette entries")
    yield from _below("prior/capsule_joints", tensors, 0, p, "palette entries")
    if "prior/occlusion" in tensors and not any(f"{g}/coefficients" in tensors for g in MODEL_GROUPS):
        yield "prior/occlusion", "a capsule prior is the part of a transfer model, and there is none"
    yield from _parents(tensors.get("skeleton/parents"))
    for scope in clip_scopes(tensors):
        yield from _below(f"{scope}/nodes", tensors, 0, n, "skeleton nodes")
        yield from _below(f"{scope}/interpolation", tensors, 0, 3, "interpolation codes")
        yield from _key_offsets(scope, tensors, dims)


def _blocks_not_empty(group, tensors, dims):
    """Every dimension of a block model at least 1: then each is bounded by the bytes
    of a tensor that has it, and so are a runtime's buffers."""
    if f"{group}/coefficients" not in tensors:
        return
    for symbol, name, what in (("B", "basis", "blocks"), ("W", "basis", "slots per block"),
                               ("K", "basis", "vertex components"), ("A", "projection", "pose components"),
                               ("R", "projection", "block pose directions"), ("F", "feature_mean", "pose features")):
        if dims.get(symbol) == 0:
            yield f"{group}/{name}", f"a block model needs at least one of its {what} ({symbol} = 0)"


def _below(name, tensors, low, high, what):
    a = tensors.get(name)
    if a is None or a.size == 0 or high is None:
        return
    lo, hi = int(a.min()), int(a.max())
    if lo < low or hi >= high:
        bad = lo if lo < low else hi
        yield name, f"index {bad} is out of range for {high} {what}"


def _parents(parents):
    if parents is None or parents.size == 0:
        return
    bad = np.flatnonzero((parents < -1) | (parents >= np.arange(len(parents))))
    if len(bad):
        i = int(bad[0])
        yield "skeleton/parents", f"node {i} has parent {int(parents[i])}; parents must be -1 or below the node"


def _key_offsets(scope, tensors, dims):
    offsets = tensors.get(f"{scope}/key_offsets")
    keys = dims.get("S", scope)
    if offsets is None or keys is None or offsets.size == 0:
        return
    if offsets[0] != 0 or offsets[-1] != keys:
        yield f"{scope}/key_offsets", f"must run from 0 to {keys} keys, got {int(offsets[0])} .. {int(offsets[-1])}"
    elif np.any(np.diff(offsets.astype(np.int64)) <= 0):
        yield f"{scope}/key_offsets", "must increase strictly (every channel has a key)"


def check_values(tensors, dims):
    """Scans of ``validate`` and of a verified read: finite floats, unit rotations, sane
    weights and times, tangents where a channel is cubic."""
    for name in sorted(tensors):
        a = tensors[name]
        if known(name) and a.dtype.kind == "f" and not _finite(a):
            yield name, "holds NaN or infinite values"
        elif companion_of(name) and name.endswith(".scale") and f"{name[:-6]}.offset" in tensors:
            yield from _decoded_range(name[:-6], a, tensors[f"{name[:-6]}.offset"])
    yield from _unit_quaternions("skeleton/rest_rotation", tensors)
    for scope in clip_scopes(tensors):
        if scope.endswith("/rotation"):
            yield from _unit_quaternions(f"{scope}/values", tensors)
    weights = tensors.get("skin/weights")
    if weights is not None and weights.size:
        total = weights.sum(axis=1, dtype=np.float64) / (65535.0 if weights.dtype == np.uint16 else 1.0)
        worst = int(np.argmax(np.abs(total - 1)))
        if abs(total[worst] - 1) > 1e-3 or (weights.dtype.kind == "f" and weights.min() < 0):
            yield "skin/weights", f"vertex {worst}'s weights sum to {total[worst]:.6g}, not 1 (or are negative)"
    yield from _flat_corners_unshared(tensors)
    for name in (f"{group}/{box}" for group in MODEL_GROUPS for box in RANGE_FIELDS):
        yield from _ordered_range(name, tensors)
    for group in BLOCK_GROUPS:
        rows = tensors.get(f"{group}/rows")
        if rows is not None and len(np.unique(rows)) != len(rows):
            yield f"{group}/rows", "two vertices share a block slot"
    yield from _values_breaking("prior/capsule_radii", tensors, lambda r: r <= 0.0, "radii must be above 0")
    yield from _values_breaking("prior/occlusion", tensors, lambda o: (o < 0.0) | (o > 1.0),
                                "occlusion must be within [0, 1]")
    for scope in clip_scopes(tensors):
        yield from _clip_values(scope, tensors)


def _values_breaking(name, tensors, broken, rule):
    """The first value of a float tensor for which ``broken`` holds, against ``rule``."""
    a = tensors.get(name)
    if a is None or a.size == 0 or not _finite(a):
        return
    wrong = np.flatnonzero(broken(a.astype(np.float64).reshape(-1)))
    if len(wrong):
        yield name, f"{rule}: entry {int(wrong[0])} is {float(a.reshape(-1)[wrong[0]]):.6g}"


def _decoded_range(name, scale, offset):
    """An int8 tensor's finite companions must decode (``offset + scale * q``, |q| ≤ 127)
    to finite float32 values too."""
    if scale.shape != offset.shape or not scale.size or not (_finite(scale) and _finite(offset)):
        return  # reported as a bad companion or as not finite already
    reach = np.abs(offset.astype(np.float64)) + 127.0 * np.abs(scale.astype(np.float64))
    if reach.max() > np.finfo(np.float32).max:
        yield f"{name}.scale", f"decodes {name} to values beyond float32's range (up to {reach.max():.3g})"


def _flat_corners_unshared(tensors):
    """Each flat triangle's three corners must be corners of no other triangle (nor twice
    of it), or its face normal would overwrite another triangle's. A count over every
    corner, so ``validate`` and verified reads do it, not the plain read; indices out of
    range are reported by ``check_indices``."""
    flat, triangles = tensors.get("mesh/flat_triangles"), tensors.get("mesh/triangles")
    if flat is None or triangles is None or flat.size == 0 or flat.max() >= len(triangles):
        return
    corner_uses = np.bincount(triangles.ravel())[triangles[flat]]  # (L, 3), each at least 1
    if corner_uses.max() > 1:
        t = int(flat[np.argmax(corner_uses.max(axis=1) > 1)])
        yield "mesh/flat_triangles", f"triangle {t} shares a corner with another triangle, or repeats one"


def _ordered_range(name, tensors):
    """A clamping box's lows must not exceed its highs."""
    box = tensors.get(name)
    if box is None or box.ndim != 2 or len(box) != 2 or box.size == 0:
        return
    crossed = np.flatnonzero(box[0] > box[1])
    if len(crossed):
        j, what = int(crossed[0]), name.rsplit("/", 1)[1].split("_")[0]
        yield name, f"{what} {j}'s low {box[0, j]:.6g} is above its high {box[1, j]:.6g}"


def _finite(a):
    """Whether every value is finite, without a mask of the tensor's size: from the
    bounds (NaN propagates), or for float16, whose bounds numpy finds 100× slower, from
    the exponent bits (all ones: infinity or NaN)."""
    if a.size == 0:
        return True
    if a.dtype == np.float16:
        return int(np.bitwise_and(a.view(np.uint16), 0x7C00).max()) < 0x7C00
    return bool(np.isfinite(a.min()) and np.isfinite(a.max()))


def _unit_quaternions(name, tensors):
    """Rotations must be unit quaternions, within the runtime's tolerance for a pose
    (a clip's keys become poses; a NaN row is reported as not finite already)."""
    q = tensors.get(name)
    if q is None or q.size == 0 or q.ndim != 2:
        return
    lengths = np.square(q, dtype=np.float64).sum(axis=1)
    worst = int(np.argmax(np.abs(lengths - 1.0)))
    if abs(lengths[worst] - 1.0) > UNIT_QUATERNION:
        yield name, f"row {worst} is not a unit quaternion (squared length {lengths[worst]:.6g})"


def _clip_values(scope, tensors):
    interpolation, offsets = tensors.get(f"{scope}/interpolation"), tensors.get(f"{scope}/key_offsets")
    times = tensors.get(f"{scope}/times")
    if interpolation is None or offsets is None or times is None:
        return
    if np.any(interpolation == 2):
        for side in ("in_tangents", "out_tangents"):
            if f"{scope}/{side}" not in tensors:
                yield f"{scope}/{side}", "is required: a channel is CUBICSPLINE"
    starts = np.zeros(len(times), dtype=bool)
    starts[offsets[:-1][offsets[:-1] < len(times)]] = True
    steps = np.diff(times)
    if len(times) and (times.min() < 0 or np.any((steps < 0) & ~starts[1:])):
        yield f"{scope}/times", "key times must be non-negative and increase within each channel"
