"""Small glTF files that describe a lot: `artprt inspect` of files under 1 MB made of many
mesh nodes, many meshes, many skinned instances or a deep chain, each timed as a user
runs it (a fresh process, nothing set). The bound is 10 s and 2 GB for any file under 1 MB.

    python benchmarks/small_files.py [--repeats 3]
"""

import argparse
import base64
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import context, write_results

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)


def base(blob=TRIANGLE.tobytes()):
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return {"asset": {"version": "2.0"}, "buffers": [{"byteLength": len(blob), "uri": uri}],
            "bufferViews": [{"buffer": 0, "byteLength": len(blob)}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}


def instanced_nodes(count=50_000):
    """One mesh, instanced by ``count`` nodes under one root."""
    gltf = base()
    gltf["nodes"] = [{"children": list(range(1, count + 1))}] + [{"mesh": 0}] * count
    gltf["scenes"] = [{"nodes": [0]}]
    return gltf


def distinct_meshes(count=15_000):
    """``count`` meshes (all over the one accessor), one node each."""
    gltf = instanced_nodes(count)
    gltf["meshes"] = [{"primitives": [{"attributes": {"POSITION": 0}}]} for _ in range(count)]
    gltf["nodes"] = [gltf["nodes"][0]] + [{"mesh": k} for k in range(count)]
    return gltf


def skinned_instances(count=30_000):
    """One skinned mesh instanced by ``count`` nodes, all bound to one skin of one joint."""
    blob = TRIANGLE.tobytes() + np.zeros((3, 4), np.uint8).tobytes() + np.tile(np.float32([1, 0, 0, 0]), (3, 1)).tobytes()
    gltf = base(blob)
    gltf["bufferViews"] = [{"buffer": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 12},
                           {"buffer": 0, "byteOffset": 48, "byteLength": 48}]
    gltf["accessors"] += [{"bufferView": 1, "componentType": 5121, "count": 3, "type": "VEC4"},
                          {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"}]
    gltf["meshes"][0]["primitives"][0]["attributes"].update(JOINTS_0=1, WEIGHTS_0=2)
    gltf["skins"] = [{"joints": [0]}]
    gltf["nodes"] = [{"children": list(range(1, count + 1))}] + [{"mesh": 0, "skin": 0}] * count
    gltf["scenes"] = [{"nodes": [0]}]
    return gltf


def deep_chain(depth=40_000):
    """A chain of ``depth`` nodes with the mesh at its end."""
    gltf = base()
    gltf["nodes"] = [{"children": [k + 1]} for k in range(depth)] + [{"mesh": 0}]
    gltf["scenes"] = [{"nodes": [0]}]
    return gltf


def timed_inspect(path, repeats):
    """Median wall seconds of ``artprt inspect --json`` and the largest peak resident
    memory of a run, in a fresh process each time."""
    seconds, peak = [], 0
    for _ in range(repeats):
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "artprt", "inspect", str(path), "--json"],
                                capture_output=True, text=True)
        seconds.append(time.perf_counter() - start)
        if result.returncode != 0:
            raise SystemExit(f"{path}: {result.stderr.strip()}")
        peak = max(peak, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
    return float(np.median(seconds)), peak, json.loads(result.stdout)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    run, results = context(), []
    with tempfile.TemporaryDirectory() as folder:
        for make in (instanced_nodes, distinct_meshes, skinned_instances, deep_chain):
            path = Path(folder) / f"{make.__name__}.gltf"
            path.write_text(json.dumps(make(), separators=(",", ":")))
            seconds, peak, summary = timed_inspect(path, args.repeats)
            result = {"name": "small_file_inspect", "file": make.__name__, "bytes": path.stat().st_size,
                      "nodes": summary["nodes"], "vertices": summary["vertices"],
                      "median_seconds": round(seconds, 3), "peak_rss_bytes_any_run": peak,
                      "within_bound": path.stat().st_size < 2**20 and seconds < 10 and peak < 2**31, **run}
            print(json.dumps(result), flush=True)
            results.append(result)
    write_results("small_files", results)


if __name__ == "__main__":
    main()
