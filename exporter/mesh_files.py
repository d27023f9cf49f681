"""Write a posed mesh as PLY, OBJ or GLB, atomically, keeping the vertex order."""

import io
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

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


def write_atomic(path, data):
    """Write bytes to a temporary file beside ``path``, flush, then rename over it, so
    a crash never leaves a half-written file where a good one was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, _new_file_mode())
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _new_file_mode():
    """The mode an ordinary new file gets (mkstemp makes its files private)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask
