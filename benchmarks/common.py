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
