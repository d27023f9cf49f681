"""Compressed glTF geometry: ``KHR_draco_mesh_compression`` and ``EXT_meshopt_compression``.

The decoding itself is the maintained libraries' (DracoPy, and meshoptimizer's Python
package); this module checks the extensions' JSON against what it points into, asks the
document to bound the decoded size (meshopt's before anything is allocated; Draco's
after DracoPy's C++ decoder has made it, which Python cannot see), and hands back plain
arrays or bytes, so that accessors read compressed data as they read any other. It knows
the document only by its checked-access methods (``integer``, ``item``, ``extension``,
``error``, ``shown``, ``claim``, ``buffer_range``, ``view_bytes``).
"""

import importlib.util
from functools import cache

import numpy as np

DRACO = "KHR_draco_mesh_compression"
MESHOPT = "EXT_meshopt_compression"
DECODERS = {  # extension -> (module that decodes it, the install that brings it)
    DRACO: ("DracoPy", "pip install 'artprt[export]'"),
    MESHOPT: ("meshoptimizer", "pip install 'artprt[meshopt]'"),
}
MESHOPT_MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
MESHOPT_FILTERS = ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL")
TRIANGLES = 4


@cache
def decoder_installed(extension):
    """Whether the package that decodes ``extension`` can be imported."""
    return importlib.util.find_spec(DECODERS[extension][0]) is not None


def missing_decoder(extension):
    """The ``pip install`` that brings the decoder of ``extension``, or None when it is there."""
    return None if decoder_installed(extension) else DECODERS[extension][1]


def _decoder(doc, extension, path):
    module, install = DECODERS[extension]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise doc.error(path, f"{extension} needs the {module} package, which is not installed: "
                              f"{install}") from None


# -- EXT_meshopt_compression ------------------------------------------------------------


def meshopt_view(doc, view, path):
    """The bytes of buffer view ``view`` (at ``path``), decoded from the range of another
    buffer that its EXT_meshopt_compression extension names, with the filter applied."""
    epath = f"{path}.extensions.{MESHOPT}"
    extension = doc.extension(view, MESHOPT, path)
    count = doc.integer(extension, "count", epath, minimum=1)
    stride = doc.integer(extension, "byteStride", epath, minimum=1)
    mode = _choice(doc, extension, "mode", epath, MESHOPT_MODES)
    filter_name = _choice(doc, extension, "filter", epath, MESHOPT_FILTERS, default="NONE")
    _check_meshopt_layout(doc, epath, mode, filter_name, count, stride)
    length = doc.integer(view, "byteLength", path, minimum=1)
    if count * stride > length:
        raise doc.error(f"{epath}.count", f"{count} elements of {stride} bytes exceed the view's "
                                          f"byteLength {length}")
    source = doc.buffer_range(extension, epath)
    doc.claim(count * stride, epath)
    meshopt = _decoder(doc, MESHOPT, epath)
    try:
        return memoryview(_decode_meshopt(meshopt, mode, filter_name, source, count, stride))
    except (RuntimeError, ValueError) as exc:
        raise doc.error(epath, f"does not decode: {exc}") from None


MESHOPT_FILTER_DECODERS = {"OCTAHEDRAL": "decode_filter_oct", "QUATERNION": "decode_filter_quat",
                           "EXPONENTIAL": "decode_filter_exp"}


def _decode_meshopt(meshopt, mode, filter_name, source, count, stride):
    """``count × stride`` decoded bytes (uint8) of one compressed view."""
    if mode == "ATTRIBUTES":
        decoded = meshopt.decode_vertex_buffer(count, stride, source).view(np.uint8).reshape(-1)
        if filter_name != "NONE":
            decoded = getattr(meshopt, MESHOPT_FILTER_DECODERS[filter_name])(decoded, count, stride)
        return decoded
    decode = meshopt.decode_index_buffer if mode == "TRIANGLES" else meshopt.decode_index_sequence
    return np.ascontiguousarray(decode(count, stride, source).view(np.uint8)[:count * stride])


def _check_meshopt_layout(doc, path, mode, filter_name, count, stride):
    """The strides and counts that the extension's spec allows for each mode and filter."""
    if mode == "ATTRIBUTES" and (stride % 4 or stride > 256):
        raise doc.error(f"{path}.byteStride", f"must be a multiple of 4 up to 256 for ATTRIBUTES, got {stride}")
    if mode != "ATTRIBUTES" and stride not in (2, 4):
        raise doc.error(f"{path}.byteStride", f"must be 2 or 4 for {mode}, got {stride}")
    if mode == "TRIANGLES" and count % 3:
        raise doc.error(f"{path}.count", f"must be a multiple of 3 for TRIANGLES, got {count}")
    if filter_name != "NONE" and mode != "ATTRIBUTES":
        raise doc.error(f"{path}.filter", f"{filter_name} applies to ATTRIBUTES only, not {mode}")
    allowed = {"OCTAHEDRAL": (4, 8), "QUATERNION": (8,)}.get(filter_name)
    if allowed and stride not in allowed:
        raise doc.error(f"{path}.byteStride", f"must be {' or '.join(map(str, allowed))} for the "
                                              f"{filter_name} filter, got {stride}")


def _choice(doc, obj, key, path, choices, default=None):
    value = obj.get(key, default)
    if not isinstance(value, str) or value not in choices:
        raise doc.error(f"{path}.{key}", f"must be one of {', '.join(choices)}, got {doc.shown(value)}")
    return value


# -- KHR_draco_mesh_compression ---------------------------------------------------------


def draco_attributes(doc, primitive, path):
    """``[(accessor index, decoded values (count, components), path)]`` for every
    attribute a KHR_draco_mesh_compression primitive (at ``path``) keeps in its Draco
    mesh, and for its indices (the mesh's triangles, as Draco orders them)."""
    epath = f"{path}.extensions.{DRACO}"
    extension = doc.extension(primitive, DRACO, path)
    mode = primitive.get("mode", TRIANGLES)
    if mode != TRIANGLES:
        raise doc.error(f"{path}.mode", f"must be TRIANGLES (4) with {DRACO}, got {doc.shown(mode)}")
    if "indices" not in primitive:
        raise doc.error(f"{path}.indices", f"is required with {DRACO}")
    semantics = _draco_semantics(doc, extension, primitive, epath)
    data = doc.view_bytes(doc.integer(extension, "bufferView", epath), f"{epath}.bufferView")
    mesh = _decode_draco(doc, data, epath)
    found = []
    for semantic, unique_id in semantics.items():
        attribute = mesh.get_attribute_by_unique_id(unique_id)
        if attribute is None:
            raise doc.error(f"{epath}.attributes.{semantic}", f"Draco attribute {unique_id} is not in the mesh")
        values = np.asarray(attribute["data"])
        found.append((primitive["attributes"][semantic], values.reshape(len(values), -1),
                      f"{path}.attributes.{semantic}"))
    found.append((primitive["indices"], np.asarray(mesh.faces).reshape(-1, 1), f"{path}.indices"))
    for accessor, _, apath in found:
        doc.item("accessors", accessor, apath)
    return found


def _draco_semantics(doc, extension, primitive, path):
    """The extension's ``attributes``: primitive semantic -> Draco attribute id."""
    semantics = extension.get("attributes")
    if not isinstance(semantics, dict) or not semantics:
        raise doc.error(f"{path}.attributes", "must be an object naming at least one attribute")
    attributes = primitive.get("attributes")
    for semantic in semantics:
        doc.integer(semantics, semantic, f"{path}.attributes")
        if not isinstance(attributes, dict) or semantic not in attributes:
            raise doc.error(f"{path}.attributes.{semantic}", "names no attribute of the primitive")
    return semantics


def _decode_draco(doc, data, path):
    draco = _decoder(doc, DRACO, path)
    try:
        mesh = draco.decode(bytes(data))
    except Exception as exc:  # DracoPy raises its own FileTypeException, ValueError, MemoryError
        raise doc.error(path, f"does not decode as a Draco mesh: {exc}") from None
    if not hasattr(mesh, "faces"):
        raise doc.error(path, "holds a Draco point cloud, not a mesh")
    return mesh
