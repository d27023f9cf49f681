"""glTF files that many test modules build: a one-triangle document, a textured one,
and a file with its normals taken out; written where a test asks."""

import base64
import io
import json

import numpy as np
import pygltflib


TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)


def embedded(blob):
    return "data:application/octet-stream;base64," + base64.b64encode(blob).decode()


def triangle_gltf(blob=TRIANGLE.tobytes()):
    """One triangle mesh node; POSITION is accessor 0 over buffer view 0."""
    return {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob), "uri": embedded(blob)}],
        "bufferViews": [{"buffer": 0, "byteLength": len(blob)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0,
    }


def save(tmp_path, gltf, name="case.gltf"):
    path = tmp_path / name
    path.write_text(gltf if isinstance(gltf, str) else json.dumps(gltf))
    return path


def png_bytes(pixels):
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(pixels).save(out, "PNG")
    return out.getvalue()


def textured_file(tmp_path, image, materials=1):
    """A .gltf whose ``materials`` all sample one texture of ``image`` (encoded bytes)."""
    gltf = {"asset": {"version": "2.0"},
            "images": [{"uri": "data:image/png;base64," + base64.b64encode(image).decode()}],
            "textures": [{"source": 0}],
            "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}] * materials}
    path = tmp_path / "textured.gltf"
    path.write_text(json.dumps(gltf))
    return path


def without_normals(source, folder):
    gltf = pygltflib.GLTF2().load(str(source))
    for mesh in gltf.meshes:
        for primitive in mesh.primitives:
            primitive.attributes.NORMAL = None
    out = folder / "no_normal.glb"
    gltf.save_binary(str(out))
    return out
