"""The artprt command as a user runs it: output, files, and one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from helpers import HANG_GUARD_S, artprt

from artprt.exporter import load_character
from artprt.samples.sample_character import SAMPLE_PATH


def test_inspect_json_reports_the_character():
    result = artprt("inspect", SAMPLE_PATH, "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["vertices"] == load_character(SAMPLE_PATH).mesh.vertex_count and summary["joints"] == 17
    assert {c["name"] for c in summary["clips"]} == {"walk", "wave", "crouch", "reach"}
    assert {"vertices", "triangles", "joints", "clips", "warnings"} <= summary.keys()
    text = artprt("inspect", SAMPLE_PATH)
    assert "walk: 1.000 s" in text.stdout


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_pose_writes_the_skinned_mesh_in_vertex_order(tmp_path, suffix):
    out = tmp_path / f"posed{suffix}"
    result = artprt("pose", SAMPLE_PATH, "--clip", "wave", "--time", "1.0", "-o", out)
    assert result.returncode == 0, result.stderr
    c = load_character(SAMPLE_PATH)
    expected, _ = c.rig.skin(c.clip("wave").sample(1.0))
    written = trimesh.load(out, process=False, force="mesh")
    assert np.allclose(written.vertices, expected, atol=1e-5)
    assert np.array_equal(written.faces, c.mesh.triangles)


@pytest.mark.parametrize("args, message", [
    (["inspect", "missing.glb"], "cannot read file"),
    (["pose", SAMPLE_PATH, "--clip", "fly", "-o", "x.ply"], "no clip named 'fly' (clips: walk, wave, crouch, reach)"),
    (["pose", SAMPLE_PATH, "-o", "x.stl"], "unknown mesh format"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    result = subprocess.run([sys.executable, "-m", "artprt", *map(str, args)], cwd=tmp_path,
                            capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_corrupt_file_names_the_file_and_leaves_outputs_alone(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(SAMPLE_PATH.read_bytes()[:5000])
    out = tmp_path / "keep.ply"
    out.write_bytes(b"previous")
    result = artprt("pose", bad, "-o", out)
    assert result.returncode == 2 and f"{bad}: truncated GLB" in result.stderr
    assert out.read_bytes() == b"previous"
