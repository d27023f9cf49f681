"""Median time to load a RobotExpressive-sized .prt, memory-mapped: with the structural
checks the reader always does (``read_asset``), and with the value scans and the
checksum too (``read_asset(verify=True)``, as ``Character.load`` reads an asset for
playback and evaluation, and as ``validate`` checks it).

    python benchmarks/format_load.py [--loads 1000] [FILE.glb]

Until the fit exists the model is a placeholder of realistic shape: F = 126 pose
features, A = 15 pose components, K = 500 vertex components, SH order 4, the vertex
basis int8 and the coefficients float16. The two loads take turns in ten rounds, so
that drift in the machine's speed touches both alike. ``median_ms`` and ``p99_ms`` are
the plain load's (as before the verified load was timed), ``verified_median_ms`` and
``verified_p99_ms`` the verified one's; ``load_average`` is the machine's one-minute
load when the run began (above its core count, every figure is slower). Prints one
JSON object and writes it to benchmarks/results/format_load.json.
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from common import SHARED, context, write_results  # benchmarks/ is on sys.path
from prt_assets import model_arrays  # noqa: E402

from artprt.exporter import load_character  # noqa: E402
from artprt.exporter.asset_content import character_metadata, write_character_asset  # noqa: E402
from artprt.format import read_asset, validate_asset  # noqa: E402

SIZES = {"F": 126, "A": 15, "K": 500, "order": 4}
ROUNDS = 10


def timed_loads(path, loads, rounds=ROUNDS):
    """Seconds of ``loads`` plain and ``loads`` verified reads of ``path``, after a warm-up,
    the two taking turns in ``rounds`` rounds."""
    for verify in (False, True):
        for _ in range(20):
            read_asset(path, verify=verify)
    times = {False: [], True: []}
    for _ in range(rounds):
        for verify in (False, True):
            for _ in range(max(1, loads // rounds)):
                start = time.perf_counter()
                read_asset(path, verify=verify)
                times[verify].append(time.perf_counter() - start)
    return times[False], times[True]


def measure(glb, loads, folder):
    load_average = os.getloadavg()[0]
    character = load_character(glb)
    v, c = character.mesh.vertex_count, SIZES["order"] ** 2
    model = model_arrays(np.random.default_rng(0), v, SIZES["F"], SIZES["A"], SIZES["K"], c,
                         {"model/vertex_basis": "I8", "model/coefficients": "F16"})
    path = Path(folder) / "robot.prt"
    write_character_asset(character, path, model, {"sh": character_metadata(character, SIZES["order"])["sh"],
                                                   "pose_features": {"kind": "matrix", "count": SIZES["F"]}})
    plain, verified = timed_loads(path, loads)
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
        "median_ms": 1e3 * float(np.median(plain)),
        "p99_ms": 1e3 * float(np.percentile(plain, 99)),
        "verified_median_ms": 1e3 * float(np.median(verified)),
        "verified_p99_ms": 1e3 * float(np.percentile(verified, 99)),
        "validate_ms": 1e3 * validate_s,
        "valid": not problems,
        "load_average": round(load_average, 2),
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
