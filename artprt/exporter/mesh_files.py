"""Write a posed mesh as PLY, OBJ or GLB, atomically, keeping the vertex order."""

import io
from pathlib import Path

import numpy as np
import trimesh

from ..format.atomic import write_atomic

FORMATS = (".ply", ".obj", ".glb")


def write_mesh(path, positions, normals, triangles):
    """Write a triangle mesh; every vertex is kept, in order, even if unreferenced."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".obj":
        data = _obj_bytes(positions, normals, triangles)
    elif suffix in FORMATS:
        mesh = trimesh.Trimesh(positions, triangles, vertex_normals=normals, process=False)
        data = mesh.export(file_type=suffix[1:])
    else:
        raise ValueError(f"{path}: unknown mesh format {suffix!r} (use {', '.join(FORMATS)})")
    write_atomic(path, data)


def _obj_bytes(positions, normals, triangles):
    """OBJ written directly: trimesh's exporter drops vertices no face references."""
    out = io.StringIO()
    np.savetxt(out, positions, fmt="v %.9g %.9g %.9g")
    np.savetxt(out, normals, fmt="vn %.6g %.6g %.6g")
    faces = np.repeat(np.asarray(triangles, dtype=np.int64) + 1, 2, axis=1)
    np.savetxt(out, faces, fmt="f %d//%d %d//%d %d//%d")
    return out.getvalue().encode()
