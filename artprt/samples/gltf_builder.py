"""A small helper over pygltflib for writing glTF files from numpy arrays.

The sample character and the tests' hand-made rigs are written with it; it packs every
array into one binary buffer (4-byte aligned) and returns accessor indices.
"""

import numpy as np
import pygltflib

COMPONENT = {
    np.dtype(np.int8): pygltflib.BYTE, np.dtype(np.uint8): pygltflib.UNSIGNED_BYTE,
    np.dtype(np.int16): pygltflib.SHORT, np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT,
    np.dtype(np.uint32): pygltflib.UNSIGNED_INT, np.dtype(np.float32): pygltflib.FLOAT,
}
KIND = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class GltfBuilder:
    def __init__(self):
        self.gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator="artprt"))
        self.blob = bytearray()

    def view(self, data, target=None, stride=None):
        """Append raw bytes as a buffer view; returns its index."""
        data = bytes(data)
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        self.gltf.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=len(self.blob), byteLength=len(data), target=target, byteStride=stride))
        self.blob.extend(data)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array, kind=None, normalized=False, target=None, bounds=False):
        """Append a ``(count, components)`` array (matrices as ``(count, 4, 4)``, stored
        column-major as glTF wants); returns the accessor index."""
        array = np.asarray(array)
        if array.ndim == 3:
            flat = np.ascontiguousarray(array.transpose(0, 2, 1)).reshape(len(array), -1)
        else:
            flat = array.reshape(len(array), -1)
        kind = kind or KIND[flat.shape[1]]
        view = self.view(np.ascontiguousarray(flat).tobytes(), target=target)
        self.gltf.accessors.append(pygltflib.Accessor(
            bufferView=view, componentType=COMPONENT[flat.dtype], count=len(flat), type=kind,
            normalized=normalized or None,
            min=flat.min(axis=0).tolist() if bounds else None,
            max=flat.max(axis=0).tolist() if bounds else None,
        ))
        return len(self.gltf.accessors) - 1

    def add(self, collection, item):
        """Append a pygltflib object to ``gltf.<collection>``; returns its index."""
        items = getattr(self.gltf, collection)
        items.append(item)
        return len(items) - 1

    def glb_bytes(self):
        """The file as GLB bytes (deterministic for the same inputs)."""
        self.gltf.buffers = [pygltflib.Buffer(byteLength=len(self.blob))]
        self.gltf.set_binary_blob(bytes(self.blob))
        return b"".join(self.gltf.save_to_bytes())
