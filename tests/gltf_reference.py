"""An independent, deliberately plain implementation of glTF 2.0 posing and skinning.

It shares no code with artprt: pygltflib reads the file, scipy's Rotation and Slerp do
the quaternion work, node transforms are composed recursively, and each mesh node is
skinned on its own. It covers what the test characters use (float and unsigned
accessors, LINEAR and STEP keys, TRS nodes), and is the yardstick for artprt's posing.
"""

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation, Slerp

DTYPES = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Reference:
    def __init__(self, path):
        self.gltf = pygltflib.GLTF2().load(str(path))
        self.blob = self.gltf.binary_blob()

    def read(self, index):
        a = self.gltf.accessors[index]
        view = self.gltf.bufferViews[a.bufferView]
        width, dtype = WIDTH[a.type], np.dtype(DTYPES[a.componentType])
        stride = view.byteStride or width * dtype.itemsize
        start = (view.byteOffset or 0) + (a.byteOffset or 0)
        rows = [np.frombuffer(self.blob, dtype, width, start + i * stride) for i in range(a.count)]
        return np.array(rows, dtype=np.float64 if dtype.kind == "f" else np.int64)

    def local_trs(self, clip_name, time):
        """{node: (t, r, s)} for every node, animated by the named clip at ``time``."""
        trs = {}
        for i, node in enumerate(self.gltf.nodes):
            trs[i] = [np.array(node.translation or [0, 0, 0], float),
                      np.array(node.rotation or [0, 0, 0, 1], float),
                      np.array(node.scale or [1, 1, 1], float)]
        if clip_name is None:
            return trs
        animation = next(a for a in self.gltf.animations if a.name == clip_name)
        for channel in animation.channels:
            path = channel.target.path
            if path not in ("translation", "rotation", "scale"):
                continue
            sampler = animation.samplers[channel.sampler]
            times, values = self.read(sampler.input)[:, 0], self.read(sampler.output)
            t = min(max(time, times[0]), times[-1])
            slot = {"translation": 0, "rotation": 1, "scale": 2}[path]
            if sampler.interpolation == "STEP":
                value = values[np.searchsorted(times, t, side="right") - 1]
            elif path == "rotation":
                value = Slerp(times, Rotation.from_quat(values))([t]).as_quat()[0] if len(times) > 1 else values[0]
            else:
                value = np.array([np.interp(t, times, values[:, k]) for k in range(values.shape[1])])
            trs[channel.target.node][slot] = value
        return trs

    def global_matrices(self, trs):
        result = {}

        def visit(node, parent):
            t, r, s = trs[node]
            local = np.eye(4)
            local[:3, :3] = Rotation.from_quat(r).as_matrix() @ np.diag(s)
            local[:3, 3] = t
            result[node] = parent @ local
            for child in self.gltf.nodes[node].children or []:
                visit(child, result[node])

        for root in self.gltf.scenes[self.gltf.scene or 0].nodes:
            visit(root, np.eye(4))
        return result

    def posed_positions(self, clip_name=None, time=0.0):
        """Scene-space positions of every mesh node's vertices, by node index."""
        world = self.global_matrices(self.local_trs(clip_name, time))
        out = []
        for i in sorted(world):
            node = self.gltf.nodes[i]
            if node.mesh is None:
                continue
            for primitive in self.gltf.meshes[node.mesh].primitives:
                p = self.read(primitive.attributes.POSITION)
                ph = np.hstack([p, np.ones((len(p), 1))])
                if node.skin is None or primitive.attributes.JOINTS_0 is None:
                    out.append((ph @ world[i].T)[:, :3])
                    continue
                skin = self.gltf.skins[node.skin]
                ibm = self.read(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
                joints = [world[j] @ ibm[k] for k, j in enumerate(skin.joints)]
                js, ws = self.read(primitive.attributes.JOINTS_0), self.read(primitive.attributes.WEIGHTS_0)
                ws = ws / ws.sum(axis=1, keepdims=True)
                skinned = np.zeros_like(p)
                for k in range(4):
                    m = np.array(joints)[js[:, k]]
                    skinned += ws[:, k, None] * np.einsum("vij,vj->vi", m, ph)[:, :3]
                out.append(skinned)
        return np.vstack(out)
