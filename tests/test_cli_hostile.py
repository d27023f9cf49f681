"""The CLI against hostile input, as a user runs it: one line on stderr naming the file
and field, exit 2 (validate: 1), no traceback; nothing overwritten or half-written."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import HANG_GUARD_S, artprt, assert_one_line, rewritten
from rigs import two_bone_rig, write

from artprt.format import read_asset
from artprt.samples.sample_character import SAMPLE_PATH


def rig(tmp_path, name="bend", times=(0.0, 1.0), file="rig.glb"):
    """The two-bone test rig with one clip called ``name`` keyed at ``times``."""
    builder = two_bone_rig(times=times, angles_deg=np.linspace(0, 90, len(times)))
    builder.gltf.animations[0].name = name
    return write(tmp_path, builder, file)


@pytest.mark.parametrize("args, code, fragments", [
    (["pose", SAMPLE_PATH, "--clip", "wave", "--time", "nan", "-o", "x.ply"], 2, ["argument --time: 'nan' is not a finite"]),
    (["pose", SAMPLE_PATH, "--time", "soon", "-o", "x.ply"], 2, ["argument --time: 'soon' is not a number"]),
    (["bake", SAMPLE_PATH, "--fps", "nan", "-o", "x.npz"], 2, ["--fps must be a number above 0"]),
    (["export", SAMPLE_PATH, "--budget-mb", "nan", "-o", "x.prt"], 2, ["--budget-mb must be a number above 0, finite, got nan"]),
    (["export", SAMPLE_PATH, "--lambda", "inf", "-o", "x.prt"], 2, ["--lambda must be auto or a finite number, at least 0, got inf"]),
    (["export", SAMPLE_PATH, "--augment", "1000000000", "-o", "x.prt"], 2, ["--augment must be an integer from 0 to 100000"]),
    (["export", SAMPLE_PATH, "--layout", "spiral", "-o", "x.prt"], 2, ["argument --layout: invalid choice"]),
    (["evaluate", SAMPLE_PATH, "x.prt", "--seed", "-1", "-o", "report"], 2, ["--seed must be an integer at least 0, got -1"]),
    (["validate", "fifo.prt"], 1, ["fifo.prt: is not a regular file"]),
    (["inspect", "fifo.prt"], 2, ["fifo.prt: is not a regular file"]),
    (["inspect", "no\nsuch.prt"], 2, ["no\\nsuch.prt: cannot read file"]),
])
def test_bad_input_ends_in_one_line(tmp_path, args, code, fragments):
    os.mkfifo(tmp_path / "fifo.prt")  # read without a writer, it would block forever
    result = subprocess.run([sys.executable, "-m", "artprt", *map(str, args)], cwd=tmp_path,
                            capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert_one_line(result, *fragments, code=code)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo.prt"]


def test_play_refuses_a_rate_its_file_cannot_hold(sample_asset, tmp_path):
    for fps, output in (("0.001", "x.gif"), ("200", "x.gif"), ("0.0001", "x.mp4")):
        result = artprt("play", SAMPLE_PATH, sample_asset[0], "--clip", "walk", "--fps", fps, "-o", tmp_path / output)
        assert_one_line(result, f"a {Path(output).suffix} file plays", f"not --fps {fps}")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("corruption, fragment", [("nan_rest_rotation", "skeleton/rest_rotation: holds NaN"),
                                                  ("flipped_byte", "checksum: mismatch")])
def test_play_refuses_an_asset_validate_refuses(sample_asset, tmp_path, corruption, fragment):
    asset = tmp_path / "bad.prt"
    if corruption == "nan_rest_rotation":
        rewritten(sample_asset[0], asset, lambda t: t["skeleton/rest_rotation"].__setitem__((1, 0), np.nan))
    else:  # the lowest bit of a vertex position: the file stays well formed and finite, but is not as written
        data = bytearray(sample_asset[0].read_bytes())
        data[data.find(read_asset(sample_asset[0])["mesh/positions"].tobytes()[:64])] ^= 0x01
        asset.write_bytes(bytes(data))
    assert artprt("validate", asset).returncode == 1
    result = artprt("play", SAMPLE_PATH, asset, "--clip", "walk", "--max-frames", "1", "-o", tmp_path / "x.png")
    assert_one_line(result, f"{asset}: {fragment}")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("command", ["play", "evaluate"])
def test_a_fifo_as_the_source_is_refused_without_blocking(sample_asset, tmp_path, command):
    os.mkfifo(tmp_path / "fifo.glb")  # hashed with a plain open, it would block forever
    extra = ["--clip", "walk"] if command == "play" else []
    result = artprt(command, tmp_path / "fifo.glb", sample_asset[0], *extra, "-o", tmp_path / "out.png")
    assert_one_line(result, "fifo.glb", "not a regular file")


def test_without_a_recorded_hash_play_compares_skeleton_and_mesh(sample_asset, tmp_path):
    asset = rewritten(sample_asset[0], tmp_path / "nohash.prt", drop_hash=True)
    other = rig(tmp_path)
    result = artprt("play", other, asset, "--clip", "walk", "-o", tmp_path / "x.png")
    assert_one_line(result, f"{other}: is not the file nohash.prt was exported from",
                    "the asset has 18 skeleton nodes, the glTF 3")
    still = tmp_path / "walk.png"
    played = artprt("play", SAMPLE_PATH, asset, "--clip", "walk", "--size", "32x32", "-o", still)
    assert played.returncode == 0 and still.is_file(), played.stderr


def test_pose_refuses_to_write_over_its_input_by_any_name(tmp_path):
    character = tmp_path / "X.glb"
    shutil.copyfile(SAMPLE_PATH, character)
    (tmp_path / "link.glb").symlink_to(character)
    os.link(character, tmp_path / "hard.glb")
    for source, output in (("X.glb", "X.glb"), ("X.glb", "link.glb"), ("link.glb", "./X.glb"), ("X.glb", "hard.glb")):
        result = subprocess.run([sys.executable, "-m", "artprt", "pose", source, "-o", output], cwd=tmp_path,
                                capture_output=True, text=True, timeout=HANG_GUARD_S)
        assert_one_line(result, f"-o {Path(output)}: is the input {source}")
    assert character.read_bytes() == SAMPLE_PATH.read_bytes()


def terminated(args, ready, timeout=HANG_GUARD_S):
    """Run artprt, send SIGTERM once ``ready()`` holds (a write is under way), and
    return the finished process with its stderr."""
    process = subprocess.Popen([sys.executable, "-m", "artprt", *map(str, args)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout
    while not ready():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the command never started writing"
        time.sleep(0.02)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=timeout)
    return process.returncode, stderr


def test_sigterm_during_play_leaves_no_partial_video(sample_asset, tmp_path):
    video = tmp_path / "walk.gif"
    code, stderr = terminated(["play", SAMPLE_PATH, sample_asset[0], "--clip", "walk", "--fps", "100", "-o", video],
                              lambda: any(tmp_path.glob(".walk.gif.*.tmp")))
    assert code == 128 + signal.SIGTERM and stderr.strip().splitlines()[-1] == "artprt: terminated", stderr
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_a_bake_leaves_finished_frames_and_no_temporary(tmp_path):
    cache, output = tmp_path / "cache", tmp_path / "out" / "wave.npz"

    def frames_cached():
        return any(p.suffix == ".npz" or not p.name.startswith(".") for p in cache.rglob("*") if p.is_file())

    code, stderr = terminated(["bake", SAMPLE_PATH, "--clips", "wave", "--rays", "1024", "--jobs", "2",
                               "--cache", cache, "-o", output], frames_cached)
    assert code == 128 + signal.SIGTERM and "Traceback" not in stderr, stderr
    left = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert left and not output.exists()
    assert not [p for p in left if p.name.endswith(".tmp")], left


def test_names_from_files_cannot_forge_lines(tmp_path):
    forged = "artprt: error: forged"
    character = rig(tmp_path, name=f"bend\n{forged}")
    inspected = artprt("inspect", character)
    assert inspected.returncode == 0 and forged not in inspected.stdout.splitlines()
    assert f"bend\\n{forged}: 1.000 s" in inspected.stdout
    posed = artprt("pose", character, "--clip", "run", "-o", tmp_path / "x.ply")
    assert_one_line(posed, "no clip named 'run'", "bend\\n")


def test_clips_named_with_at_and_comma_are_selected_escaped(tmp_path):
    character = rig(tmp_path, name="Hit,Heavy@2")
    output = tmp_path / "hit.npz"
    result = artprt("bake", character, "--clips", "Hit\\,Heavy\\@2@0:0.5", "--fps", "10", "--rays", "16",
                    "--no-cache", "-o", output)
    assert result.returncode == 0, result.stderr
    with np.load(output) as baked:
        assert baked["clips"].tolist() == ["Hit,Heavy@2"] * 5
        np.testing.assert_allclose(baked["times"], [0, 0.1, 0.2, 0.3, 0.4])


def test_a_key_at_ten_million_seconds_costs_only_the_frames_kept(tmp_path):
    character = rig(tmp_path, times=(0.0, 1e7))
    output = tmp_path / "two.npz"
    result = artprt("bake", character, "--max-frames", "2", "--rays", "16", "--no-cache", "-o", output)
    assert result.returncode == 0, result.stderr
    with np.load(output) as baked:
        assert baked["times"].tolist() == pytest.approx([0.0, 1e7], rel=1e-5)
    everything = artprt("bake", character, "--rays", "16", "--no-cache", "-o", tmp_path / "all.npz")
    assert_one_line(everything, "frames at 30 fps, more than the 100,000", "choose fewer")
