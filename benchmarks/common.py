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


def context():
    """The command, the commit and the machine of this run."""
    return {"command": " ".join([Path(sys.executable).name] + sys.argv), "commit": _commit(),
            "machine": _machine()}


def write_results(name, results):
    """``benchmarks/results/NAME.json``: the same objects the script printed."""
    out = ROOT / "benchmarks" / "results" / f"{name}.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")


def _machine():
    return (f"{platform.machine()} {platform.processor() or platform.platform()}, "
            f"{os.cpu_count()} cores, python {platform.python_version()}, numpy {np.__version__}")


def _commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
