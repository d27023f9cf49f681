"""Small, complete .prt contents for the format tests: every field present, tiny sizes."""

import numpy as np

from artprt.format import SH_CONVENTION
from artprt.format.quantize import encode
from artprt.format.schema import BY_NAME


def tiny_tensors(seed=0):
    """Four vertices, two triangles, three nodes, one clip with a cubic channel and a
    model with every piece, two of them quantized."""
    rng = np.random.default_rng(seed)
    v, f, a, k, c = 4, 6, 2, 3, 4
    tensors = {
        "mesh/positions": rng.normal(size=(v, 3)).astype(np.float32),
        "mesh/normals": _unit(rng.normal(size=(v, 3))).astype(np.float32),
        "mesh/triangles": np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint16),
        "mesh/texcoords": rng.uniform(size=(v, 2)).astype(np.float32),
        "mesh/material_index": np.array([0, 0, 1, -1], dtype=np.int16),
        "mesh/base_color_factor": rng.uniform(size=(2, 4)).astype(np.float32),
        "skin/joints": np.array([[0, 1], [1, 0], [0, 0], [1, 0]], dtype=np.uint8),
        "skin/weights": np.array([[0.5, 0.5], [1, 0], [1, 0], [0.25, 0.75]], dtype=np.float32),
        "skin/palette_nodes": np.array([1, 2], dtype=np.uint16),
        "skin/inverse_binds": np.tile(np.eye(4, dtype=np.float32), (2, 1, 1)),
        "skeleton/parents": np.array([-1, 0, 1], dtype=np.int32),
        "skeleton/rest_translation": rng.normal(size=(3, 3)).astype(np.float32),
        "skeleton/rest_rotation": _unit(rng.normal(size=(3, 4))).astype(np.float32),
        "skeleton/rest_scale": np.ones((3, 3), dtype=np.float32),
        "skeleton/joints": np.array([1, 2], dtype=np.uint16),
        "skeleton/node_ids": np.array([0, 1, 2], dtype=np.uint32),
        "clips/0/rotation/nodes": np.array([1, 2], dtype=np.uint16),
        "clips/0/rotation/interpolation": np.array([1, 2], dtype=np.uint8),
        "clips/0/rotation/key_offsets": np.array([0, 2, 5], dtype=np.uint32),
        "clips/0/rotation/times": np.array([0, 1, 0, 0.5, 1], dtype=np.float32),
        "clips/0/rotation/values": _unit(rng.normal(size=(5, 4))).astype(np.float32),
        "clips/0/rotation/in_tangents": rng.normal(size=(5, 4)).astype(np.float32),
        "clips/0/rotation/out_tangents": rng.normal(size=(5, 4)).astype(np.float32),
        "clips/0/translation/nodes": np.array([0], dtype=np.uint16),
        "clips/0/translation/interpolation": np.array([0], dtype=np.uint8),
        "clips/0/translation/key_offsets": np.array([0, 3], dtype=np.uint32),
        "clips/0/translation/times": np.array([0, 0.5, 1], dtype=np.float32),
        "clips/0/translation/values": rng.normal(size=(3, 3)).astype(np.float32),
    }
    tensors.update(model_arrays(rng, v, f, a, k, c, {"model/vertex_basis": "I8", "model/coefficients": "F16"}))
    return tensors


def model_arrays(rng, v, f, a, k, c, encodings):
    """A placeholder transfer model of the given sizes, stored under ``encodings``."""
    floats = {
        "model/feature_mean": rng.normal(size=f),
        "model/pose_basis": rng.normal(size=(f, a)),
        "model/coefficients": rng.normal(size=(k, c, a + 1)),
        "model/vertex_basis": rng.normal(size=(v, k)),
    }
    stored = {}
    for name, values in floats.items():
        stored.update(encode(name, values, encodings.get(name, "F32")))
    return stored


def block_tensors(seed=0, encodings=None):
    """``tiny_tensors`` with a model of vertex blocks instead (2 blocks of 3 slots, basis int8)."""
    rng = np.random.default_rng(seed)
    tensors = {n: a for n, a in tiny_tensors(seed).items() if not n.startswith("model/")}
    f, a, b, s, r, k, c = 6, 2, 2, 3, 1, 2, 4
    floats = {
        "blocks/feature_mean": rng.normal(size=f),
        "blocks/pose_basis": rng.normal(size=(f, a)),
        "blocks/projection": rng.normal(size=(b, a, r)),
        "blocks/coefficients": rng.normal(size=(b, k, c, r + 1)),
        "blocks/basis": rng.normal(size=(b, s, k)) * np.array([1.0, 100.0])[:, None, None],
    }
    encodings = {"blocks/basis": "I8"} if encodings is None else encodings
    for name, values in floats.items():
        tensors.update(encode(name, values, encodings.get(name, "F32"), per_block=BY_NAME[name].block_scales))
    tensors["blocks/rows"] = np.array([4, 0, 1, 3], np.uint32)
    return tensors


def joint_block_tensors(seed=0, encodings=None):
    """``block_tensors`` as a joint-frame model (FORMAT.md §3.6): block 0 in palette
    entry 1's frame, block 1 in entry 0's."""
    renamed = {n.replace("blocks/", "joint_blocks/") if n.startswith("blocks/") else n: a
               for n, a in block_tensors(seed, encodings and {k.replace("joint_blocks/", "blocks/"): v
                                                              for k, v in encodings.items()}).items()}
    return {**renamed, "joint_blocks/frames": np.array([1, 0], np.uint16)}


def tiny_metadata():
    return {
        "generator": "artprt tests",
        "source": {"file": "tiny.glb", "sha256": "ab" * 32},
        "sh": {"order": 2, "convention": SH_CONVENTION},
        "character_frame": {"definition": "root joint", "root_node": 1},
        "pose_features": {"kind": "matrix", "count": 6},
        "fit": {"ridge": 0.001}, "bake": {"rays": 256},
        "training_clips": ["walk@0%:60%"], "validation_clips": ["walk@60%:100%"],
        "errors": {"train": 0.05, "held_out": 0.07},
        "skeleton": {"names": ["root", "hip", "knee"]},
        "animation": [{"name": "walk", "duration": 1.0}],
        "materials": [{"name": "skin"}, {"name": "cloth"}],
    }


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
