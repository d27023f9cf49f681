"""The core install is the format and the runtime on numpy: nothing else may be imported
to load an asset and shade a crowd, and the package asks for nothing else."""

import json
import subprocess
import sys
from importlib.metadata import requires

from packaging.requirements import Requirement

CORE = {"numpy", "threadpoolctl"}  # threadpoolctl: the runtime's BLAS thread policy, pure Python

# Runs in a fresh interpreter where every third-party module but the core's is missing,
# as it is after `pip install artprt` with no extras.
LEAN_CROWD = r"""
import importlib.abc, json, sys

AT_START = set(sys.modules)  # what site loaded (an editable install's finder, setuptools' hook)
ALLOWED = set(sys.stdlib_module_names) | {"artprt", "numpy", "threadpoolctl"}

class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] not in ALLOWED:
            raise ModuleNotFoundError(f"No module named {name!r} (not in the core install)", name=name)
        return None

sys.meta_path.insert(0, NotInstalled())

import numpy as np
from artprt.runtime import Character, Lighting

character = Character.load(sys.argv[1])
crowd = character.new_instances(8)
names = sorted(character.clips)
clips = [names[i % len(names)] for i in range(8)]
character.sample(crowd, clips, np.linspace(0.0, 0.5, 8))
character.evaluate(crowd, Lighting.preset("sky"))
radiance = np.asarray(crowd.radiance)
loaded = {m.partition(".")[0] for m in set(sys.modules) - AT_START}
cython = {m for m in loaded if m.startswith("_cython_") or m == "cython_runtime"}  # made by numpy's compiled modules
third_party = sorted(loaded - set(sys.stdlib_module_names) - cython)
print(json.dumps({"shape": radiance.shape, "finite": bool(np.isfinite(radiance).all()),
                  "spread": float(radiance.std(axis=0).max()), "modules": third_party}))
"""


def test_the_runtime_loads_an_asset_and_shades_a_crowd_on_the_core_install_alone(sample_asset):
    result = subprocess.run([sys.executable, "-c", LEAN_CROWD, str(sample_asset[0])], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["shape"][0] == 8 and report["shape"][2] == 3
    assert report["finite"]
    assert report["spread"] > 0.0, "eight instances on different clips and times shaded alike"
    assert set(report["modules"]) <= {"artprt"} | CORE


def test_the_package_requires_only_the_core_without_extras():
    core = {Requirement(r).name for r in requires("artprt") if "extra ==" not in r}
    assert core == CORE


def test_a_command_whose_extra_is_missing_says_which_extra_to_install(tmp_path):
    blocked = LEAN_CROWD.split("import numpy as np")[0] + "from artprt.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    result = subprocess.run([sys.executable, "-c", blocked, "sample", "-o", str(tmp_path / "s.glb")],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "pip install 'artprt[export]'" in lines[0]
    assert not (tmp_path / "s.glb").exists()
