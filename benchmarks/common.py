"""What every benchmark records beside its figures, and where it writes them."""

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "assets"
STANDARD_SPLITS = {  # ../shared/assets/ATTRIBUTION.md: train clips, held-out clips
    "RobotExpressive.glb": ("Dance,Death,Idle,Jump,Punch,Running,ThumbsUp,Walking,Wave", "No,Sitting,Standing,WalkJump,Yes"),
    "Fox.glb": ("Survey,Walk", "Run"),
    "BrainStem.glb": ("animation_0@0%:60%", "animation_0@60%:100%"),
}


def default_export(source, train, held_out, output, cache, jobs=2):
    """``artprt export`` with no model options on a train / held-out split: artprt's default asset."""
    from artprt.exporter.export import ExportOptions, export
    from artprt.exporter.frames import parse_clip_list

    options = ExportOptions(train=parse_clip_list(train), validate=parse_clip_list(held_out))
    return export(source, output, options, jobs=jobs, cache=cache)


SPEED_CHARACTERS = ("RobotExpressive.glb", "BrainStem.glb")


def speed_assets(folder, cache, budget_mb=None):
    """The shared speed characters exported into ``folder`` with the default options (or
    a model budget) through the bake cache, at a quick 64-ray, 10 fps training bake:
    speed depends on the model's sizes, not on its accuracy. A character whose smallest
    model is above the budget is left out, and says so."""
    from artprt.exporter.export import ExportOptions, export

    assets = []
    for name in SPEED_CHARACTERS:
        suffix = "" if budget_mb is None else f"_{budget_mb:g}MB"
        output = Path(folder) / f"{Path(name).stem}{suffix}.prt"
        try:
            export(SHARED / name, output, ExportOptions(rays=64, fps=10.0, budget_mb=budget_mb), jobs=2, cache=cache)
        except ValueError as error:
            if budget_mb is None:
                raise
            print(f"{name}: {error}; left out", file=sys.stderr)
            continue
        assets.append(output)
    return assets


def context():
    """The command (absolute paths as their names: no machine's folders in the record),
    the commit and the machine of this run."""
    arguments = [Path(a).name if os.path.isabs(a) else a for a in sys.argv]
    return {"command": " ".join([Path(sys.executable).name] + arguments), "commit": _commit(),
            "machine": _machine()}


def write_results(name, results):
    """``benchmarks/results/NAME.json``: the same objects the script printed."""
    out = ROOT / "benchmarks" / "results" / f"{name}.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")


def fuzz_main(name, run, cases, description):
    """A fuzz benchmark's command line: ``--cases`` (default ``cases``) and ``--seed``
    cases of ``run(cases, seed, folder)`` in a scratch folder (in memory where there is
    one), printed and written as ``name``'s results; exit 1 on any failure."""
    import argparse
    import tempfile
    import time

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--cases", type=int, default=cases)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    shm = Path("/dev/shm")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=shm if shm.is_dir() else None) as folder:
        result = {"name": name, **run(args.cases, args.seed, folder)}
    result.update(seconds=round(time.perf_counter() - start, 1), **context())
    print(json.dumps(result))
    write_results(name, result)
    return 1 if result["failures"] else 0


def _machine():
    return (f"{platform.machine()} {platform.processor() or platform.platform()}, "
            f"{os.cpu_count()} cores, python {platform.python_version()}, numpy {np.__version__}")


def _commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
