"""Median time to load a RobotExpressive-sized .prt, memory-mapped, with every check
the reader does (all but the checksum and the value scans, which ``validate`` adds).

    python benchmarks/format_load.py [--loads 1000] [FILE.glb]

Until the fit exists the model is a placeholder of realistic shape: F = 126 pose
features, A = 15 pose components, K = 500 vertex components, SH order 4, the vertex
basis int8 and the coefficients float16. Prints one JSON object and writes it to
benchmarks/results/format_load.json.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, SHARED, context, write_results  # noqa: E402  (benchmarks/ is on sys.path)

sys.path.insert(0, str(ROOT / "tests"))

from prt_assets import model_arrays  # noqa: E402

from artprt.exporter import load_character  # noqa: E402
from artprt.exporter.asset_content import character_metadata, write_character_asset  # noqa: E402
from artprt.format import read_asset, validate_asset  # noqa: E402

SIZES = {"F": 126, "A": 15, "K": 500, "order": 4}


def measure(glb, loads, folder):
    character = load_character(glb)
    v, c = character.mesh.vertex_count, SIZES["order"] ** 2
    model = model_arrays(np.random.default_rng(0), v, SIZES["F"], SIZES["A"], SIZES["K"], c,
                         {"model/vertex_basis": "I8", "model/coefficients": "F16"})
    path = Path(folder) / "robot.prt"
    write_character_asset(character, path, model, {"sh": character_metadata(character, SIZES["order"])["sh"],
                                                   "pose_features": {"kind": "matrix", "count": SIZES["F"]}})
    for _ in range(20):
        read_asset(path)
    times = []
    for _ in range(loads):
        start = time.perf_counter()
        read_asset(path)
        times.append(time.perf_counter() - start)
    start = time.perf_counter()
    problems = validate_asset(path)
    validate_s = time.perf_counter() - start
    asset = read_asset(path)
    return {
        "name": "format_load",
        "character": Path(glb).name,
        "vertices": v,
        "model": {**SIZES, "vertex_basis": "I8", "coefficients": "F16"},
        "tensors": len(asset.tensors),
        "bytes": asset.size,
        "model_bytes": asset.model_bytes,
        "loads": loads,
        "median_ms": 1e3 * float(np.median(times)),
        "p99_ms": 1e3 * float(np.percentile(times, 99)),
        "validate_ms": 1e3 * validate_s,
        "valid": not problems,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?", type=Path, default=SHARED / "RobotExpressive.glb")
    parser.add_argument("--loads", type=int, default=1000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        result = measure(args.file, args.loads, folder)
    result.update(context())
    print(json.dumps(result))
    write_results("format_load", result)


if __name__ == "__main__":
    main()
