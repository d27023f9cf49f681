"""``artprt bake`` as a user runs it."""

import numpy as np
import pytest

from artprt.exporter import load_character
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import artprt


def test_bake_writes_the_npz_and_a_rerun_comes_from_the_cache(tmp_path):
    out, cache = tmp_path / "bake.npz", tmp_path / "cache"
    args = ("bake", SAMPLE_PATH, "--clips", "wave@0:0.1,walk@90%:100%", "--rays", "16", "--order", "3",
            "--jobs", "2", "--cache", cache, "-o", out)
    vertices = load_character(SAMPLE_PATH).mesh.vertex_count
    first = artprt(*args)
    assert first.returncode == 0, first.stderr
    assert f"baked 7 frames of {vertices} vertices at 16 rays (0 from the cache, 0 repeated poses)" in first.stdout
    assert "frame" in first.stderr  # the progress bar
    with np.load(out) as bake:
        assert bake["transfer"].shape == (7, vertices, 9)
        assert list(bake["clips"]) == ["wave"] * 3 + ["walk"] * 4
        np.testing.assert_allclose(bake["times"][3:], [0.9, 28 / 30, 29 / 30, 1.0])
        transfer = bake["transfer"].copy()
    second = artprt(*args)
    assert "(7 from the cache, 0 repeated poses)" in second.stdout
    with np.load(out) as bake:
        assert bake["transfer"].tobytes() == transfer.tobytes()


def test_bake_errors_are_one_line(tmp_path):
    cases = [
        (("--clips", "dance"), "no clip named 'dance'"),
        (("--clips", "wave@3:1"), "START < END"),
        (("--order", "9"), "--order must be an integer from 1 to 8"),
        (("--rays", "0"), "--rays must be an integer from 1 to 65536"),
        (("--fps", "inf"), "--fps must be a number above 0"),
        (("--jobs", "2", "--scheduler", "tcp://127.0.0.1:9"), "with --scheduler the cluster's workers bake"),
        (("--scheduler", "tcp://127.0.0.1:9"), "cannot connect"),
    ]
    for extra, message in cases:
        result = artprt("bake", SAMPLE_PATH, *extra, "--no-cache", "-o", tmp_path / "b.npz")
        assert result.returncode == 2, (extra, result.stderr)
        assert message in result.stderr and "Traceback" not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "b.npz").exists()
    folder = tmp_path / "out.npz"
    folder.mkdir()
    result = artprt("bake", SAMPLE_PATH, "--no-cache", "-o", folder)
    assert result.returncode == 2 and "is a folder" in result.stderr
    (tmp_path / "afile").write_text("")
    result = artprt("bake", SAMPLE_PATH, "--cache", tmp_path / "afile", "-o", tmp_path / "b.npz")
    assert result.returncode == 2 and "--cache" in result.stderr and "Traceback" not in result.stderr


def test_bake_on_a_cluster_scheduler_gives_the_local_bytes(tmp_path):
    distributed = pytest.importorskip("distributed")
    args = ("bake", SAMPLE_PATH, "--clips", "crouch@0:0.2", "--rays", "16", "--no-cache")
    local = artprt(*args, "-o", tmp_path / "local.npz")
    assert local.returncode == 0, local.stderr
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = artprt(*args, "--scheduler", cluster.scheduler_address, "-o", tmp_path / "remote.npz")
    assert remote.returncode == 0, remote.stderr
    with np.load(tmp_path / "local.npz") as a, np.load(tmp_path / "remote.npz") as b:
        assert a["transfer"].tobytes() == b["transfer"].tobytes()
