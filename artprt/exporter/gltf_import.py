"""Turn a skinned glTF 2.0 file into one character: skeleton, skinned mesh and clips.

Vertex order is fixed: mesh nodes of the scene by increasing node index, then their
primitives in order, then each primitive's vertices in order. Nothing is welded or
reordered, so per-vertex data can be compared with any other tool, except that an
indexed primitive without NORMAL gets a vertex per triangle corner (flat normals). Skinned meshes keep
their skins' joints and inverse bind matrices; meshes that are not skinned (rigid parts
under joints, static props) are bound with weight 1 to their own node, and when no mesh
is skinned, those nodes are the joints (so a rigid mesh's character frame moves with it).
"""

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..runtime.clips import INTERPOLATIONS, Channel, Clip
from ..runtime.rig import Rig
from ..runtime.skeleton import Pose, Skeleton
from ..runtime.skinning import SkinnedMesh
from .gltf_compression import DRACO, MESHOPT, missing_decoder
from .gltf_document import CLAIM_PER_COMPONENT, FLOAT32_MAX, Document, GltfError, shown

TEXTURE_TRANSFORM = "KHR_texture_transform"
SUPPORTED_EXTENSIONS = ("KHR_mesh_quantization", DRACO, MESHOPT, TEXTURE_TRANSFORM)
# extensions that give a texture another image format: the character is read without them;
# only drawing its textures needs them (exporter/textures.py refuses a texture it cannot decode)
TEXTURE_IMAGE_EXTENSIONS = ("EXT_texture_webp", "KHR_texture_basisu", "EXT_texture_avif", "MSFT_texture_dds")
TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = 4, 5, 6
IDENTITY = np.eye(4)  # the inverse bind of a mesh moved rigidly with its node
REACH = 1e9  # metres from the origin a pose may put a vertex: the squares of cross products of edges stay float32
MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP"}
PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}


@dataclass
class MeshPart:
    """One primitive of one mesh node, and where it lies in the character's arrays."""

    node: int
    mesh: int
    primitive: int
    name: str
    first_vertex: int
    vertex_count: int
    first_triangle: int
    triangle_count: int
    material: int
    skinned: bool


@dataclass
class ImportedCharacter:
    """An imported character: ``rig`` (skeleton + skinned mesh), ``clips`` (name →
    :class:`Clip`, in file order, as the runtime's ``Character`` gives them) and the
    per-vertex extras a renderer needs (``texcoords`` or None, ``material_index``).
    ``texcoords`` are what each vertex's base colour texture samples with: the set its
    material names, with KHR_texture_transform applied (see :func:`base_color_sampling`)."""

    source: Path
    rig: Rig
    clips: dict
    parts: list
    materials: list
    texcoords: np.ndarray
    material_index: np.ndarray
    warnings: list = field(default_factory=list)

    @property
    def skeleton(self):
        return self.rig.skeleton

    @property
    def mesh(self):
        return self.rig.mesh

    def clip(self, name):
        """The clip called ``name``; the error lists the clips there are."""
        if name in self.clips:
            return self.clips[name]
        known = ", ".join(self.clips) or "none"  # GltfError cuts a long list short
        raise GltfError(self.source, "animations", f"no clip named {shown(name)} (clips: {known})")

    def joint_count(self):
        return len(self.skeleton.joints)

    def summary(self):
        """What is in the file, as the ``inspect`` command reports it."""
        return {
            "file": str(self.source),
            "vertices": self.mesh.vertex_count,
            "triangles": len(self.mesh.triangles),
            "joints": self.joint_count(),
            "nodes": self.skeleton.node_count,
            "root_joint": self.skeleton.names[self.skeleton.root_joint],
            "meshes": [
                {"node": p.node, "mesh": p.mesh, "primitive": p.primitive, "name": p.name,
                 "vertices": p.vertex_count, "triangles": p.triangle_count, "skinned": p.skinned}
                for p in self.parts
            ],
            "influences": int(self.mesh.joints.shape[1]),
            "clips": [{"name": c.name, "duration": round(c.duration, 6)} for c in self.clips.values()],
            "warnings": list(self.warnings),
        }


def load_character(file):
    """Read a ``.glb`` or ``.gltf`` file as one character (raises :class:`GltfError`)."""
    doc = Document.load(file)
    warnings = []
    _check_extensions(doc, warnings)
    skeleton = _read_skeleton(doc, warnings)
    geometry = _Geometry(doc, skeleton, warnings)
    for node_id in sorted(int(n) for n in skeleton.node_ids):
        geometry.add_node(node_id)
    mesh, parts, texcoords, material_index = geometry.build()
    skeleton = replace(skeleton, joints=np.array(sorted(geometry.joints or geometry.rigid_nodes), dtype=np.int64))
    clips = _read_clips(doc, skeleton, warnings)
    _check_reach(doc, skeleton, mesh, clips, geometry.palette_paths)
    materials = [_material(doc, i) for i in range(len(doc.list("materials")))]
    return ImportedCharacter(Path(file), Rig(skeleton, mesh), {clip.name: clip for clip in clips}, parts, materials,
                     texcoords, material_index, warnings)


def _check_extensions(doc, warnings):
    """Refuse a file that requires an extension this importer cannot read (as glTF 2.0
    asks of a loader); one that only uses it is read without it, with a warning."""
    for i, name in enumerate(_extension_names(doc, "extensionsRequired")):
        path = f"extensionsRequired[{i}]"
        if name in TEXTURE_IMAGE_EXTENSIONS:
            warnings.append(f"{path}: {name} is required for texture images only; the character is read without it, "
                            "and textures that need it are refused where they are drawn")
            continue
        if name not in SUPPORTED_EXTENSIONS:
            raise doc.error(path, f"{shown(name)} is required but not supported "
                                  f"(supported: {', '.join(SUPPORTED_EXTENSIONS)})")
        if name in (DRACO, MESHOPT) and missing_decoder(name):
            raise doc.error(path, f"{name} is required and its decoder is not installed: {missing_decoder(name)}")
    for i, name in enumerate(_extension_names(doc, "extensionsUsed")):
        if name not in SUPPORTED_EXTENSIONS and name not in doc.list("extensionsRequired"):
            warnings.append(f"extensionsUsed[{i}]: {shown(name)} is not supported; ignored")


def _extension_names(doc, key):
    names = doc.list(key)
    for i, name in enumerate(names):
        if not isinstance(name, str):
            raise doc.error(f"{key}[{i}]", f"must be a string, got {type(name).__name__}")
    return names


# -- the node hierarchy -----------------------------------------------------------------


def _read_skeleton(doc, warnings):
    """Every node of the default scene, ordered by depth, then node index."""
    nodes = doc.list("nodes")
    parent_of = {}
    for i, node in enumerate(nodes):
        node = doc.item("nodes", i, f"nodes[{i}]")
        for c, child in enumerate(doc.list("children", node, f"nodes[{i}]")):
            path = f"nodes[{i}].children[{c}]"
            doc.item("nodes", child, path)
            if child in parent_of or child == i:
                raise doc.error(path, f"node {child} has more than one parent")
            parent_of[child] = i
    roots = _scene_roots(doc, parent_of)
    order, frontier = [], sorted(roots)
    while frontier:  # as deep as the nodes go: one parent each, so each level is new nodes
        order.extend(frontier)
        frontier = sorted(c for n in frontier for c in nodes[n].get("children", []))
    position = {n: k for k, n in enumerate(order)}
    parents = [position[parent_of[n]] if n in parent_of else -1 for n in order]
    names = [doc.name(nodes[n], f"nodes[{n}]", f"node_{n}") for n in order]
    return Skeleton(names, parents, _rest_pose(doc, order, warnings), np.zeros(0, np.int64),
                    np.array(order, dtype=np.int64))


def _scene_roots(doc, parent_of):
    """The root nodes of the default scene (of every node, when there are no scenes)."""
    scenes = doc.list("scenes")
    if not scenes:
        if not doc.list("nodes"):
            raise doc.error("nodes", "the file has no nodes and no scenes: nothing to import")
        return [i for i in range(len(doc.list("nodes"))) if i not in parent_of]
    index = doc.json.get("scene", 0)
    scene = doc.item("scenes", index, "scene")
    roots = []
    for k, n in enumerate(doc.list("nodes", scene, f"scenes[{index}]")):
        path = f"scenes[{index}].nodes[{k}]"
        doc.item("nodes", n, path)
        if n in parent_of:
            raise doc.error(path, f"node {n} is a child of node {parent_of[n]}, not a scene root")
        roots.append(n)
    if not roots:
        raise doc.error(f"scenes[{index}].nodes", "the scene is empty: nothing to import")
    return roots


def _rest_pose(doc, order, warnings):
    """The local TRS of the nodes ``order`` lists, in whole arrays: a file may hold 10⁵
    nodes, where numpy per node would take seconds."""
    count = len(order)
    translation, scale = np.zeros((count, 3)), np.ones((count, 3))
    rotation = np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
    matrices, matrix_rows = [], []
    for k, index in enumerate(order):
        node, path = doc.json["nodes"][index], f"nodes[{index}]"
        if node.get("matrix") is not None:
            matrices.append(doc.numbers(node, "matrix", path, 16, None).reshape(4, 4).T)
            matrix_rows.append(k)
            continue
        for key, values in (("translation", translation), ("rotation", rotation), ("scale", scale)):
            if node.get(key) is not None:
                values[k] = doc.numbers(node, key, path, values.shape[1], None)
    with np.errstate(over="ignore"):
        norms = np.linalg.norm(rotation, axis=1)
    bad = np.flatnonzero(~((norms > 0) & (norms < np.inf)))
    if len(bad):
        raise doc.error(f"nodes[{order[bad[0]]}].rotation", f"has length {norms[bad[0]]}, which cannot be normalized")
    rotation /= norms[:, None]
    if matrices:
        rows = np.array(matrix_rows)
        translation[rows], rotation[rows], scale[rows] = _decompose(
            np.array(matrices), [f"nodes[{order[k]}]" for k in rows], warnings)
    return Pose(translation, rotation, scale)


def _decompose(m, paths, warnings):
    """TRS of node matrices ``(N, 4, 4)`` (glTF requires them to be decomposable). A zero
    scale on an axis is legal: the rotation is then the nearest one to the axes left."""
    a = m[:, :3, :3]
    scale = np.linalg.norm(a, axis=1)
    scale[np.linalg.det(a) < 0, 0] *= -1
    safe = np.where(scale == 0, 1.0, scale)
    rotation = _nearest_rotation(a / safe[:, None, :])
    error = np.abs(rotation * scale[:, None, :] - a).max(axis=(1, 2))
    sheared = np.flatnonzero(error > 1e-4 * np.maximum(1.0, np.abs(a).max(axis=(1, 2))))
    if len(sheared):
        others = f" and {len(sheared) - 1} other nodes' matrices have" if len(sheared) > 1 else " has"
        warnings.append(f"{paths[sheared[0]]}.matrix{others} shear; posed as the closest TRS")
    return m[:, :3, 3], Rotation.from_matrix(rotation).as_quat(), scale


def _nearest_rotation(m):
    """The rotations nearest to ``m`` ``(N, 3, 3)`` (polar factors), defined where ``m``
    is singular too."""
    u, _, vt = np.linalg.svd(m)
    u[np.linalg.det(u @ vt) < 0, :, -1] *= -1
    return u @ vt


# -- how far a pose can reach ------------------------------------------------------------


def _check_reach(doc, skeleton, mesh, clips, palette_paths):
    """Refuse a rig that some pose of its rest or its clips would skin past REACH, where
    float32 skinning and face normals (squares of edge cross products) stop being finite.
    An upper bound, not a pose: each node's largest translation and scale over the rest
    and every key (CUBICSPLINE tangents times the longest key step added), composed
    down the hierarchy, then each joint matrix applied to the farthest vertex."""
    translation, scale, source = _largest_local_trs(skeleton, clips)
    reach, stretch = translation.copy(), scale.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        for level in skeleton.levels:
            parents = skeleton.parents[level]
            reach[level] = reach[parents] + stretch[parents] * translation[level]
            stretch[level] = stretch[parents] * scale[level]
        bad = np.flatnonzero(~(np.maximum(reach, stretch) <= REACH))
        if len(bad):
            k = int(bad[0])  # parents come first, so this node's own values take it past
            where = f"nodes[{skeleton.node_ids[k]}]" if source[k] < 0 else f"animations[{source[k]}]"
            raise doc.error(where, f"moves node {skeleton.node_ids[k]} {_reach_words(max(reach[k], stretch[k]))}")
        farthest = float(np.linalg.norm(mesh.positions.astype(np.float64), axis=1).max())
        nodes, binds = mesh.palette_nodes, mesh.inverse_binds
        bound = np.linalg.norm(binds[:, :3, :3], axis=(1, 2)) * farthest + np.linalg.norm(binds[:, :3, 3], axis=1)
        vertices = stretch[nodes] * bound + reach[nodes]
    bad = np.flatnonzero(~(vertices <= REACH))
    if len(bad):
        k = int(bad[0])
        raise doc.error(palette_paths[k], f"skins the vertices of node {skeleton.node_ids[nodes[k]]} "
                                          f"{_reach_words(vertices[k])}")


def _largest_local_trs(skeleton, clips):
    """Per node, the largest length of its translation and the largest absolute scale
    over its rest and every clip's keys, and the clip (an index into animations; -1 for
    the rest) that gives the larger of the two."""
    rest = skeleton.rest
    translation = np.linalg.norm(rest.translation, axis=1)
    scale = np.abs(rest.scale).max(axis=1)
    source = np.full(len(translation), -1)
    for a, clip in enumerate(clips):
        for channel in clip.channels:
            if channel.path == "rotation":
                continue
            size = np.abs(channel.values).max(axis=1) if channel.path == "scale" else np.linalg.norm(channel.values, axis=1)
            largest = float(size.max())
            if channel.in_tangents is not None and len(channel.times) > 1:
                step = float(np.diff(channel.times).max())
                largest += step * float(np.abs(np.concatenate([channel.in_tangents, channel.out_tangents])).max())
            values = translation if channel.path == "translation" else scale
            if not largest <= values[channel.node]:
                values[channel.node], source[channel.node] = largest, a
    return translation, scale, source


def _reach_words(distance):
    return f"as far as {float(distance):.3g} m from the origin, past the {REACH:.0e} m float32 skinning holds"


# -- geometry ---------------------------------------------------------------------------


@dataclass
class _Primitive:
    """One primitive as read: its vertices' arrays (``joints`` and ``weights`` None when
    it moves rigidly with its node), its own triangles, its material and whether its
    triangles are flat."""

    positions: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    texcoords: np.ndarray
    material: int
    flat: bool


class _Geometry:
    """Collects the primitives of every mesh node into one vertex list and one palette."""

    def __init__(self, doc, skeleton, warnings):
        self.doc, self.warnings = doc, warnings
        self.position = {int(n): k for k, n in enumerate(skeleton.node_ids)}
        self.palette = {}  # (skeleton node, inverse bind bytes) -> palette index
        self.inverse_binds = []
        self.palette_paths = []  # the JSON path of each palette entry's binding
        self.joints = set()  # skeleton nodes that skins use
        self.rigid_nodes = set()  # skeleton nodes of meshes without a skin: the joints when no skin has any
        self.columns = {k: [] for k in ("positions", "normals", "joints", "weights",
                                        "triangles", "texcoords", "material", "flat_triangles")}
        self.parts, self.vertex_count, self.triangle_count, self.has_texcoords = [], 0, 0, False
        self.samplings = {}  # material index -> base_color_sampling, as primitives share materials
        self.skins = {}  # skin index -> what _skin read
        self.primitives = {}  # (mesh, primitive, skin, morph weights) -> (_Primitive or None, bytes claimed)

    def palette_entry(self, node, inverse_bind, path):
        """The palette index of ``node`` bound by ``inverse_bind``, which ``path`` gives."""
        key = (node, inverse_bind.tobytes())
        if key not in self.palette:
            self.palette[key] = len(self.inverse_binds)
            self.inverse_binds.append(inverse_bind)
            self.palette_paths.append(path)
        return self.palette[key]

    def add_node(self, node_id):
        doc, node = self.doc, self.doc.json["nodes"][node_id]
        if "mesh" not in node:
            return
        npath = f"nodes[{node_id}]"
        mesh = doc.item("meshes", node["mesh"], f"{npath}.mesh")
        skin = self._skin(node["skin"], f"{npath}.skin") if "skin" in node else None
        skin_index = node.get("skin")
        mpath = f"meshes[{node['mesh']}]"
        weights = _morph_weights(doc, node, npath, mesh, mpath)
        name = doc.name(mesh, mpath, None) or doc.name(node, npath, f"mesh_{node['mesh']}")
        for p, primitive in enumerate(doc.list("primitives", mesh, mpath)):
            self._add_primitive(node_id, node["mesh"], p, primitive, f"{mpath}.primitives[{p}]",
                                name, skin, skin_index, weights)

    def _skin(self, index, path):
        """``(palette nodes, inverse binds, the JSON path of the binds)`` of a skin, read once."""
        if isinstance(index, int) and index in self.skins:
            return self.skins[index]
        self.skins[index] = self._read_skin(index, path)
        return self.skins[index]

    def _read_skin(self, index, path):
        doc = self.doc
        skin = doc.item("skins", index, path)
        spath = f"skins[{index}]"
        joints = doc.list("joints", skin, spath)
        if not joints:
            raise doc.error(f"{spath}.joints", "is empty")
        palette_nodes = []
        for k, joint in enumerate(joints):
            doc.item("nodes", joint, f"{spath}.joints[{k}]")
            if joint not in self.position:
                raise doc.error(f"{spath}.joints[{k}]", f"node {joint} is not in the scene")
            palette_nodes.append(self.position[joint])
        self.joints.update(palette_nodes)
        if "inverseBindMatrices" in skin:
            ipath = f"{spath}.inverseBindMatrices"
            dtype, kind, count = doc.accessor_info(skin["inverseBindMatrices"], ipath)
            if kind != "MAT4" or dtype != np.float32 or count < len(joints):
                raise doc.error(ipath, f"must be {len(joints)} float MAT4, got {count} {kind} {dtype}")
            inverse_binds = doc.accessor(skin["inverseBindMatrices"], ipath).astype(np.float64)
        else:
            inverse_binds = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
        return palette_nodes, inverse_binds, f"{spath}.inverseBindMatrices" if "inverseBindMatrices" in skin else spath

    def _add_primitive(self, node_id, mesh_id, p, primitive, path, name, skin, skin_index, morph_weights):
        """Append one primitive of one mesh node. A primitive is read once per skin and
        morph weights, however many nodes instance it (a small file can instance one mesh
        10⁵ times), and each instance claims against the budget what the first read did."""
        key = (mesh_id, p, skin_index, None if morph_weights is None else morph_weights.tobytes())
        if key in self.primitives:
            read, claimed = self.primitives[key]
            self.doc.claim(claimed, path)
        else:
            before = self.doc.claimed
            read = self._read_primitive(primitive, path, skin, morph_weights)
            self.primitives[key] = read, self.doc.claimed - before
        if read is None:
            return
        count = len(read.positions)
        joints, weights = read.joints, read.weights
        if joints is None:  # moved rigidly with its node
            self.rigid_nodes.add(self.position[node_id])
            joints = np.full((count, 1), self.palette_entry(self.position[node_id], IDENTITY, f"nodes[{node_id}]"))
            weights = np.ones((count, 1))
        self._append(read.positions, read.normals, joints, weights, read.triangles, read.texcoords, read.material)
        if read.flat:
            self.columns["flat_triangles"].append(self.triangle_count + np.arange(len(read.triangles)))
        self.parts.append(MeshPart(node_id, mesh_id, p, name, self.vertex_count, count,
                                   self.triangle_count, len(read.triangles), read.material, read.joints is not None))
        self.vertex_count += count
        self.triangle_count += len(read.triangles)

    def _read_primitive(self, primitive, path, skin, morph_weights):
        """A :class:`_Primitive` of ``primitive`` as ``skin`` (or None) binds it, or None
        when it holds no triangles to read."""
        doc = self.doc
        if not isinstance(primitive, dict):
            raise doc.error(path, "must be an object")
        mode = doc.integer(primitive, "mode", path, default=TRIANGLES)
        if mode not in (TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN):
            self.warnings.append(f"{path}: mode {MODE_NAMES.get(mode, mode)} skipped (not triangles)")
            return None
        attributes = primitive.get("attributes")
        if not isinstance(attributes, dict) or "POSITION" not in attributes:
            raise doc.error(f"{path}.attributes.POSITION", "is required")
        doc.decode_draco(primitive, path)
        apath = f"{path}.attributes"
        positions = self._attribute(attributes, "POSITION", apath, None, ("VEC3",)).astype(np.float64)
        count = len(positions)
        normals = None
        if "NORMAL" in attributes:
            normals = self._attribute(attributes, "NORMAL", apath, count, ("VEC3",)).astype(np.float64)
        triangles = self._triangles(primitive, path, mode, count)
        stored = positions
        positions, normals = self._morph(primitive, path, morph_weights, positions, normals)
        if normals is not None and not np.all(np.abs(normals) <= FLOAT32_MAX):
            raise doc.error(f"{path}.targets", "the default morph weights move NORMAL past float32 range")
        if not np.all(np.abs(positions) <= REACH):
            where = f"{apath}.POSITION" if positions is stored else f"{path}.targets"
            raise doc.error(where, f"puts a vertex {_reach_words(np.abs(positions).max())}")
        flat = normals is None and len(triangles) > 0  # posed face normals, written by SkinnedMesh.skin
        skinned = skin is not None and "JOINTS_0" in attributes
        if skin is not None and not skinned:
            self.warnings.append(f"{path}: skinned node without JOINTS_0; moved rigidly with its node")
        joints, weights = self._influences(attributes, apath, count, skin) if skinned else (None, None)
        material = primitive.get("material", -1)
        if material != -1:
            doc.item("materials", material, f"{path}.material")
        texcoords = self._texcoords(attributes, apath, count, material)
        if flat and ("indices" in primitive or mode != TRIANGLES):
            width = 3 + (0 if joints is None else 2 * joints.shape[1]) + (0 if texcoords is None else 2)
            doc.claim(triangles.size * width * CLAIM_PER_COMPONENT, f"{path}.indices")  # a vertex per corner
            positions, joints, weights, texcoords, triangles = per_corner(triangles, positions, joints, weights,
                                                                          texcoords)
        return _Primitive(positions, normals, triangles, joints, weights, texcoords, material, flat)

    def _attribute(self, attributes, key, path, count, kinds):
        apath = f"{path}.{key}"
        _, kind, n = self.doc.accessor_info(attributes[key], apath)
        if kind not in kinds:
            raise self.doc.error(apath, f"must be {' or '.join(kinds)}, got {kind}")
        if count is not None and n != count:
            raise self.doc.error(apath, f"has {n} elements but POSITION has {count}")
        return self.doc.accessor(attributes[key], apath)

    def _texcoords(self, attributes, path, count, material):
        """The coordinates the primitive's base colour texture samples with, or None when
        it has no such set (a textured material then warns: its vertices get zeros)."""
        if material not in self.samplings:
            self.samplings[material] = base_color_sampling(self.doc, material)
        sampling = self.samplings[material]
        key = f"TEXCOORD_{sampling.texcoord}"
        if key not in attributes:
            if sampling.path is not None:
                self.warnings.append(f"{path}: no {key}, which {sampling.path} samples with; "
                                     "its texture coordinates are zero")
            return None
        texcoords = self._attribute(attributes, key, path, count, ("VEC2",))
        self.has_texcoords = True
        if sampling.matrix is None:
            return texcoords
        return _transformed(self.doc, texcoords, sampling, f"{path}.{key}")

    def _triangles(self, primitive, path, mode, count):
        if "indices" in primitive:
            ipath = f"{path}.indices"
            dtype, kind, _ = self.doc.accessor_info(primitive["indices"], ipath)
            if kind != "SCALAR" or dtype not in (np.uint8, np.uint16, np.uint32):
                raise self.doc.error(ipath, f"must be unsigned integer SCALAR, got {kind} {dtype}")
            self.doc.not_normalized(primitive["indices"], ipath, "indices are not fractions")
            indices = self.doc.accessor(primitive["indices"], ipath).ravel().astype(np.int64)
            if len(indices) and indices.max() >= count:
                raise self.doc.error(ipath, f"index {indices.max()} is out of range for {count} vertices")
        else:
            indices = np.arange(count, dtype=np.int64)
        return _assemble(indices, mode)

    def _morph(self, primitive, path, weights, positions, normals):
        targets = self.doc.list("targets", primitive, path)
        if not targets or weights is None or not np.any(weights):
            return positions, normals
        for t, target in enumerate(targets[:len(weights)]):
            tpath = f"{path}.targets[{t}]"
            if weights[t] == 0 or not isinstance(target, dict):
                continue
            if "POSITION" in target:
                positions = positions + weights[t] * self._attribute(target, "POSITION", tpath, len(positions), ("VEC3",))
            if "NORMAL" in target and normals is not None:
                normals = normals + weights[t] * self._attribute(target, "NORMAL", tpath, len(positions), ("VEC3",))
        return positions, normals

    def _influences(self, attributes, path, count, skin):
        palette_nodes, inverse_binds, bind_path = skin
        joint_sets, weight_sets, n = [], [], 0
        while f"JOINTS_{n}" in attributes:
            if f"WEIGHTS_{n}" not in attributes:
                raise self.doc.error(f"{path}.WEIGHTS_{n}", f"is required with JOINTS_{n}")
            dtype, _, _ = self.doc.accessor_info(attributes[f"JOINTS_{n}"], f"{path}.JOINTS_{n}")
            if dtype not in (np.uint8, np.uint16):
                raise self.doc.error(f"{path}.JOINTS_{n}", f"must be unsigned byte or unsigned short, got {dtype}")
            self.doc.not_normalized(attributes[f"JOINTS_{n}"], f"{path}.JOINTS_{n}", "joint indices are not fractions")
            joints = self._attribute(attributes, f"JOINTS_{n}", path, count, ("VEC4",)).astype(np.int64)
            if joints.max() >= len(palette_nodes):
                raise self.doc.error(f"{path}.JOINTS_{n}",
                                     f"joint {joints.max()} is out of range for a skin of {len(palette_nodes)}")
            weights = self._attribute(attributes, f"WEIGHTS_{n}", path, count, ("VEC4",))
            joint_sets.append(joints)
            weight_sets.append(np.asarray(weights, dtype=np.float64))
            n += 1
        joints, weights = np.hstack(joint_sets), np.hstack(weight_sets)
        if np.any(weights < 0):
            raise self.doc.error(f"{path}.WEIGHTS_0", "holds negative weights")
        weights = np.where(weights > 0, weights, 0.0)
        total = weights.sum(axis=1)
        unweighted = total == 0
        if unweighted.any():
            self.warnings.append(f"{path}: {int(unweighted.sum())} vertices have no weight; "
                                 "bound to their first joint")
            weights[unweighted, 0], total[unweighted] = 1.0, 1.0
        weights /= total[:, None]
        lookup = np.array([self.palette_entry(palette_nodes[j], inverse_binds[j], bind_path)
                           for j in range(len(palette_nodes))])
        return lookup[joints], weights

    def _append(self, positions, normals, joints, weights, triangles, texcoords, material):
        c = self.columns
        c["positions"].append(positions)
        c["normals"].append(normals)
        c["joints"].append(joints)
        c["weights"].append(weights)
        c["triangles"].append(triangles + self.vertex_count)
        c["texcoords"].append(texcoords)
        c["material"].append(np.full(len(positions), material, dtype=np.int16))

    def build(self):
        """The character's arrays from every primitive's, in whole-array operations: a
        small file may hold 10⁵ primitives, where numpy per primitive takes seconds."""
        c = self.columns
        if not c["positions"]:
            raise self.doc.error("meshes", "the scene has no triangle meshes")
        positions, triangles = np.vstack(c["positions"]), np.vstack(c["triangles"])
        width = max(j.shape[1] for j in c["joints"])
        joints, weights = _stacked(c["joints"], width, np.int64), _stacked(c["weights"], width, np.float64)
        mesh = SkinnedMesh(
            positions=positions, normals=self._normals(positions, triangles),
            triangles=triangles, joints=joints, weights=weights,
            palette_nodes=np.array([node for node, _ in self.palette], dtype=np.int64),
            inverse_binds=np.array(self.inverse_binds),
            flat_triangles=np.concatenate(c["flat_triangles"]) if c["flat_triangles"] else None,
        )
        texcoords = None
        if self.has_texcoords:
            texcoords = np.vstack([np.zeros((len(p), 2)) if t is None else t
                                   for p, t in zip(c["positions"], c["texcoords"])]).astype(np.float32)
        return mesh, self.parts, texcoords, np.concatenate(c["material"])

    def _normals(self, positions, triangles):
        """Unit normals: NORMAL where a primitive has it, area-weighted (flat: its corners
        are its own by then) where it has none, from all triangles at once, as no triangle
        spans primitives."""
        given = self.columns["normals"]
        missing = np.repeat([n is None for n in given], [len(p) for p in self.columns["positions"]])
        normals = vertex_normals(positions, triangles) if missing.any() else np.zeros_like(positions)
        if not missing.all():
            normals[~missing] = np.vstack([n for n in given if n is not None])
        return _unit(normals)


def _morph_weights(doc, node, node_path, mesh, mesh_path):
    """The default morph weights: the node's, else the mesh's, else none."""
    weights = doc.number_list(node, "weights", node_path)
    return weights if weights is not None else doc.number_list(mesh, "weights", mesh_path)


def _stacked(arrays, width, dtype):
    """``arrays`` (each ``(n_k, w_k)``, w_k ≤ width) one under another, zero-padded to ``width``."""
    out = np.zeros((sum(len(a) for a in arrays), width), dtype=dtype)
    start = 0
    for a in arrays:
        out[start:start + len(a), :a.shape[1]] = a
        start += len(a)
    return out


def _assemble(indices, mode):
    """Triangles ``(F, 3)`` of an index list by the glTF topology rules, each started at
    the corner three.js's ``toTrianglesDrawMode`` starts it at (the same triangle and
    winding as the spec's), so that per-corner vertices (:func:`per_corner`) line up."""
    if mode == TRIANGLES:
        return indices[: len(indices) // 3 * 3].reshape(-1, 3)
    p = np.arange(max(len(indices) - 2, 0))
    if mode == TRIANGLE_STRIP:
        odd = p % 2
        return np.stack([indices[p + 2 * odd], indices[p + 1], indices[p + 2 - 2 * odd]], axis=1)
    return np.stack([np.full_like(p, indices[0]), indices[p + 1], indices[p + 2]], axis=1)


def vertex_normals(positions, triangles):
    """Area-weighted vertex normals: the rest normals of a primitive without NORMAL,
    whose corners are vertices of their own by then (:func:`per_corner`), so they are its
    flat rest normals. Its triangles are also listed as ``SkinnedMesh.flat_triangles``,
    whose corners get the posed triangle's normal in every pose, as the glTF spec asks:
    the skin blend reshapes triangles that span joints, so skinned flat rest normals
    bias a bake (benchmarks/missing_normals.py: E ≈ 0.14 on Fox)."""
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    normals = np.zeros_like(positions)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face)
    return normals


def per_corner(triangles, *columns):
    """``columns`` (per-vertex arrays, or None) gathered at every triangle's corners in
    order, and the triangles of those corners (``3t, 3t + 1, 3t + 2``): a vertex of its
    own for each corner, so that each triangle can have its own normal, the glTF spec's
    flat normals, however the primitive was indexed. The order is three.js's
    ``toNonIndexed`` of the triangles, so an engine that loads the glTF finds the same
    vertices; a vertex in no triangle is dropped, as there."""
    corners = triangles.ravel()
    return [None if c is None else c[corners] for c in columns] + [np.arange(len(corners)).reshape(-1, 3)]


def _unit(v):
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(norm > 0, v / np.where(norm > 0, norm, 1.0), np.array([0.0, 1.0, 0.0]))


# -- animation ----------------------------------------------------------------------


def _read_clips(doc, skeleton, warnings):
    position = {int(n): k for k, n in enumerate(skeleton.node_ids)}
    clips, names = [], set()
    for a, animation in enumerate(doc.list("animations")):
        path = f"animations[{a}]"
        animation = doc.item("animations", a, path)
        name = doc.name(animation, path, f"animation_{a}")
        if name in names:
            warnings.append(f"{path}: duplicate clip name {shown(name)}; renamed {shown(f'{name}_{a}')}")
            name = f"{name}_{a}"
        names.add(name)
        channels, morphed = [], []
        for c, channel in enumerate(doc.list("channels", animation, path)):
            read = _read_channel(doc, animation, channel, f"{path}.channels[{c}]", position, warnings)
            if isinstance(read, Channel):
                channels.append(read)
            elif read is not None:
                morphed.append(read)
        if morphed:
            warnings.append(f"clip {shown(name)}: animated morph weights of nodes "
                            f"{', '.join(map(str, sorted(set(morphed))))} are ignored")
        clips.append(Clip(name, channels, skeleton.rest))
    return clips


def _read_channel(doc, animation, channel, path, position, warnings):
    """A :class:`Channel`, the node index of an animated morph weight, or None."""
    target = channel.get("target") if isinstance(channel, dict) else None
    if not isinstance(target, dict):
        raise doc.error(f"{path}.target", "is required")
    kind = target.get("path")
    if not isinstance(kind, str):
        raise doc.error(f"{path}.target.path", f"must be a string, got {shown(kind)}")
    if "node" not in target:
        return None  # targets defined by an extension
    node = target["node"]
    doc.item("nodes", node, f"{path}.target.node")
    if kind == "weights":
        return node
    if kind not in PATH_WIDTH:
        raise doc.error(f"{path}.target.path", f"unknown path {shown(kind)}")
    if node not in position:
        warnings.append(f"{path}: targets node {node}, which is not in the scene; ignored")
        return None
    samplers = doc.list("samplers", animation, path.rsplit(".", 1)[0])
    s = channel.get("sampler")
    if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < len(samplers):
        raise doc.error(f"{path}.sampler", f"{shown(s)} is not a valid sampler index")
    spath = f"{path.rsplit('.', 1)[0]}.samplers[{s}]"
    sampler = samplers[s]
    if not isinstance(sampler, dict):
        raise doc.error(spath, "must be an object")
    interpolation = sampler.get("interpolation", "LINEAR")
    if not isinstance(interpolation, str) or interpolation not in INTERPOLATIONS:
        raise doc.error(f"{spath}.interpolation", f"unknown interpolation {shown(interpolation)}")
    times = _sampler_input(doc, sampler, spath)
    width = PATH_WIDTH[kind]
    keys = 3 if interpolation == "CUBICSPLINE" else 1
    opath = f"{spath}.output"
    if "output" not in sampler:
        raise doc.error(opath, "is required")
    _, out_kind, out_count = doc.accessor_info(sampler["output"], opath)
    if out_kind != ("VEC4" if width == 4 else "VEC3") or out_count != keys * len(times):
        raise doc.error(opath, f"must hold {keys * len(times)} {('VEC4' if width == 4 else 'VEC3')} "
                               f"for {len(times)} keys, got {out_count} {out_kind}")
    values = doc.accessor(sampler["output"], opath).astype(np.float64).reshape(len(times), keys, width)
    if kind == "rotation":
        norms = np.linalg.norm(values[:, keys // 2], axis=1)
        if np.any(norms == 0):
            raise doc.error(opath, "holds a zero quaternion")
        values[:, keys // 2] /= norms[:, None]
    middle = values[:, keys // 2]
    cubic = interpolation == "CUBICSPLINE"
    return Channel(position[node], kind, INTERPOLATIONS[interpolation], times, middle,
                   values[:, 0] if cubic else None, values[:, 2] if cubic else None)


def _sampler_input(doc, sampler, path):
    ipath = f"{path}.input"
    if "input" not in sampler:
        raise doc.error(ipath, "is required")
    dtype, kind, _ = doc.accessor_info(sampler["input"], ipath)
    if kind != "SCALAR" or dtype != np.float32:
        raise doc.error(ipath, f"must be float SCALAR, got {kind} {dtype}")
    times = doc.accessor(sampler["input"], ipath).ravel().astype(np.float64)
    if np.any(np.diff(times) < 0):
        raise doc.error(ipath, "key times must increase")
    if times[0] < 0:
        raise doc.error(ipath, "key times must not be negative")
    return times


def _material(doc, index):
    path = f"materials[{index}]"
    material = doc.item("materials", index, path)
    pbr = material.get("pbrMetallicRoughness", {})
    if not isinstance(pbr, dict):
        raise doc.error(f"{path}.pbrMetallicRoughness", "must be an object")
    return {
        "name": doc.name(material, path, f"material_{index}"),
        "base_color_factor": doc.numbers(pbr, "baseColorFactor", f"{path}.pbrMetallicRoughness", 4, [1, 1, 1, 1]),
        "base_color_texture": _base_color_texture(doc, pbr, f"{path}.pbrMetallicRoughness"),
    }


def _base_color_texture(doc, pbr, path):
    """The index of a material's base colour texture, checked, or None."""
    info = pbr.get("baseColorTexture")
    if info is None:
        return None
    if not isinstance(info, dict):
        raise doc.error(f"{path}.baseColorTexture", "must be an object")
    index = doc.integer(info, "index", f"{path}.baseColorTexture")
    doc.item("textures", index, f"{path}.baseColorTexture.index")
    return index


# -- base colour texture coordinates ------------------------------------------------------


@dataclass
class TextureSampling:
    """How a material's base colour texture samples: the ``TEXCOORD_<texcoord>`` set,
    mapped by ``matrix`` (2 × 3 on ``(u, v, 1)``, None for none); ``path`` names the
    texture info (None when the material has no base colour texture)."""

    texcoord: int = 0
    matrix: np.ndarray = None
    path: str = None


def base_color_sampling(doc, material):
    """The texture coordinates a material's base colour texture samples with: the set
    its ``texCoord`` names (KHR_texture_transform's own ``texCoord`` overrides it), through
    the extension's transform. Applied at import, since a vertex has one material and
    the transform is affine, so the renderer needs one set and no transform. A vertex
    without a base colour texture keeps ``TEXCOORD_0`` as stored."""
    if material == -1:
        return TextureSampling()
    path = f"materials[{material}].pbrMetallicRoughness"
    pbr = doc.item("materials", material, f"materials[{material}]").get("pbrMetallicRoughness", {})
    if not isinstance(pbr, dict):
        raise doc.error(path, "must be an object")
    info = pbr.get("baseColorTexture")
    if info is None:
        return TextureSampling()
    path = f"{path}.baseColorTexture"
    if not isinstance(info, dict):
        raise doc.error(path, "must be an object")
    texcoord = doc.integer(info, "texCoord", path, default=0)
    transform = doc.extension(info, TEXTURE_TRANSFORM, path)
    if transform is None:
        return TextureSampling(texcoord, None, path)
    path = f"{path}.extensions.{TEXTURE_TRANSFORM}"
    texcoord = doc.integer(transform, "texCoord", path, default=texcoord)
    matrix = texture_transform_matrix(doc.numbers(transform, "offset", path, 2, [0.0, 0.0]),
                                      _finite_number(doc, transform, "rotation", path, 0.0),
                                      doc.numbers(transform, "scale", path, 2, [1.0, 1.0]))
    return TextureSampling(texcoord, matrix, path)


def texture_transform_matrix(offset, rotation, scale):
    """KHR_texture_transform's ``translation · rotation · scale`` as a 2 × 3 matrix on
    ``(u, v, 1)``. ``rotation`` turns UVs counter-clockwise in glTF's UV space, whose
    origin is the image's top left with v down: u' = cos·u + sin·v, v' = −sin·u + cos·v,
    as the extension's prose and its example (offset (0, 1), rotation π/2, scale 0.5:
    the lower-left quadrant, turned clockwise) define it and the Khronos sample viewer
    renders it. The GLSL listing in its README, read column-major, turns the other way
    (KhronosGroup/glTF#1563)."""
    c, s = math.cos(rotation), math.sin(rotation)
    turn = np.array([[c, s], [-s, c]])
    return np.hstack([turn * np.asarray(scale, dtype=np.float64), np.reshape(offset, (2, 1))])


def _transformed(doc, texcoords, sampling, path):
    """``texcoords`` mapped by the sampling's matrix, as float32; refused where a huge
    scale or offset would make them infinite."""
    matrix = sampling.matrix
    with np.errstate(over="ignore", invalid="ignore"):
        result = (np.asarray(texcoords, dtype=np.float64) @ matrix[:, :2].T + matrix[:, 2]).astype(np.float32)
    if not np.all(np.isfinite(result)):
        raise doc.error(sampling.path, f"maps {path} past float32 range")
    return result


def _finite_number(doc, obj, key, path, default):
    """``obj[key]``, one finite JSON number, or ``default`` when absent."""
    value = obj.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise doc.error(f"{path}.{key}", f"must be a number, got {shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer past float range
        number = math.inf
    if not math.isfinite(number):
        raise doc.error(f"{path}.{key}", "must be finite")
    return number
