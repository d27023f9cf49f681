"""What the CLI writes, against hostile places to write it: no output replaces a file an
input reads or names (a .gltf's buffers and images, a light, the asset), nor a device
node or a FIFO; a disk that fills up ends in one line naming the file, and leaves the
old file as it was; the commands' inputs run in bounded memory (an address-space limit)."""

import io
import json
import os
import resource
import stat
import struct
import subprocess
import sys

import imagecodecs
import numpy as np
import pytest
from PIL import Image

from artprt.samples.sample_character import SAMPLE_PATH
from helpers import assert_one_line

ADDRESS_SPACE = 2**31  # the 2 GB bound of any input under 1 MB


def run(args, cwd, file_size=None, address_space=ADDRESS_SPACE):
    """``artprt ARGS`` in ``cwd`` under an address-space limit, and a file-size limit
    (a disk with only that much room: writes past it fail with EFBIG, as with ENOSPC)."""
    def limits():
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))
        if file_size is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_size, file_size))
    return subprocess.run([sys.executable, "-m", "artprt", *map(str, args)], cwd=cwd, preexec_fn=limits,
                          capture_output=True, text=True, timeout=300)


def assert_ends_in_one_error(result, *fragments):
    """Exit 2, one ``artprt: error:`` line holding every fragment, last; no traceback
    (progress bars may come before it)."""
    errors = [line for line in result.stderr.splitlines() if line.startswith("artprt: error:")]
    assert result.returncode == 2 and len(errors) == 1, (result.returncode, result.stderr)
    assert result.stderr.strip().splitlines()[-1] == errors[0] and "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in errors[0], errors[0]


def external_gltf(folder, buffer="mesh.bin", image="skin.png"):
    """The sample character as a .gltf with its buffer and a base-colour image beside it."""
    raw = SAMPLE_PATH.read_bytes()
    (json_length,) = struct.unpack_from("<I", raw, 12)
    doc = json.loads(raw[20:20 + json_length])
    (bin_length,) = struct.unpack_from("<I", raw, 20 + json_length)
    (folder / buffer).write_bytes(raw[28 + json_length:28 + json_length + bin_length])
    doc["buffers"][0]["uri"] = buffer
    png = io.BytesIO()
    Image.new("RGB", (4, 4), (200, 120, 90)).save(png, "PNG")
    (folder / image).write_bytes(png.getvalue())
    doc.update(images=[{"uri": image}], textures=[{"source": 0}])
    doc["materials"][0].setdefault("pbrMetallicRoughness", {})["baseColorTexture"] = {"index": 0}
    (folder / "character.gltf").write_text(json.dumps(doc))
    return folder / "character.gltf"


def snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and not p.is_symlink()}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A folder holding the external-file character and a quick export of it."""
    folder = tmp_path_factory.mktemp("external")
    external_gltf(folder)
    result = run(["export", "character.gltf", "-o", "character.prt", "--train", "wave@0:0.3", "--rays", "8",
                  "--pca", "2,4", "--augment", "0", "--no-cache"], folder)
    assert result.returncode == 0, result.stderr
    return folder


@pytest.mark.parametrize("args, target", [
    (["pose", "character.gltf", "-o", "{}"], "geometry.obj"),
    (["bake", "character.gltf", "--clips", "wave@0:0.1", "--rays", "8", "--no-cache", "-o", "{}"], "geometry.npz"),
    (["export", "character.gltf", "--train", "wave@0:0.1", "--rays", "8", "--pca", "2,4", "--no-cache",
      "-o", "{}"], "geometry.prt"),
])
def test_no_command_writes_over_the_buffer_a_gltf_names(tmp_path, args, target):
    """The buffer is named like each command's output, so only the reference tells."""
    external_gltf(tmp_path, buffer=target)
    before = snapshot(tmp_path)
    result = run([a.format(target) for a in args], tmp_path)
    assert_one_line(result, f"-o {target}: is the input {target}")
    assert snapshot(tmp_path) == before


def test_play_writes_over_no_texture_light_or_asset_by_any_name(exported):
    before = snapshot(exported)
    os.link(exported / "skin.png", exported / "linked.png")
    (exported / "light.hdr").write_bytes(imagecodecs.rgbe_encode(np.ones((8, 16, 3), np.float32)))
    os.link(exported / "light.hdr", exported / "light.png")
    (exported / "asset.gif").symlink_to("character.prt")
    play = ["play", "character.gltf", "character.prt", "--clip", "wave", "--max-frames", "1", "--size", "32x32"]
    for output, fragment in (("skin.png", "-o skin.png: is the input skin.png"),
                             ("linked.png", "-o linked.png: is the input skin.png"),
                             ("asset.gif", "-o asset.gif: is the input character.prt")):
        assert_one_line(run(play + ["-o", output], exported), fragment)
    # the light is read before the first frame is written; the write itself refuses it
    result = run(play + ["--light", "light.hdr", "-o", "light.png"], exported)
    assert_ends_in_one_error(result, "light.png: is an input of this command (read as light.hdr)")
    assert {k: v for k, v in snapshot(exported).items() if k in before} == before
    assert (exported / "light.png").read_bytes() == (exported / "light.hdr").read_bytes()


@pytest.mark.parametrize("command", ["pose", "bake", "play"])
def test_device_nodes_and_fifos_are_never_outputs(exported, command, tmp_path):
    os.mkfifo(tmp_path / "pipe.ply")
    outputs = [tmp_path / "pipe.ply"]
    try:  # a device node of our own (root in a container may make one; elsewhere the FIFO stands alone)
        os.mknod(tmp_path / "null.npz", stat.S_IFCHR | 0o666, os.makedev(1, 3))
        outputs.append(tmp_path / "null.npz")
    except PermissionError:
        pass
    args = {"pose": ["pose", "character.gltf", "-o"],
            "bake": ["bake", "character.gltf", "--clips", "wave@0:0.1", "--rays", "8", "--no-cache", "-o"],
            "play": ["play", "character.gltf", "character.prt", "--clip", "wave", "--max-frames", "1", "-o"]}[command]
    for output in outputs:
        suffix = {"pose": ".ply", "bake": ".npz", "play": ".gif"}[command]
        target = output if output.suffix == suffix else output.with_name(output.stem + suffix)
        if not target.exists():
            os.symlink(output, target)  # a name with the command's suffix, leading to the special file
        kind = os.stat(target).st_mode
        result = run(args + [target], exported)
        assert_one_line(result, f"-o {target}: is not a regular file")
        assert os.stat(target).st_mode == kind


@pytest.mark.parametrize("args, output", [
    (["play", "character.gltf", "character.prt", "--clip", "wave", "--max-frames", "4", "--size", "128x96"], "out.mp4"),
    (["play", "character.gltf", "character.prt", "--clip", "wave", "--max-frames", "4", "--size", "128x96"], "out.gif"),
    (["play", "character.gltf", "character.prt", "--clip", "wave", "--size", "256x192"], "out.png"),
    (["export", "character.gltf", "--train", "wave@0:0.2", "--rays", "8", "--pca", "2,4", "--augment", "0",
      "--no-cache"], "out.prt"),
    (["bake", "character.gltf", "--clips", "wave@0:0.1", "--rays", "8", "--no-cache"], "out.npz"),
    (["pose", "character.gltf"], "out.ply"),
], ids=["mp4", "gif", "png", "prt", "npz", "ply"])
def test_a_full_disk_ends_in_one_line_naming_the_file_and_keeps_the_old_one(exported, args, output):
    old = exported / output
    old.write_bytes(b"the file as it was")
    result = run(args + ["-o", output], exported, file_size=2000)
    assert_ends_in_one_error(result, f"{output}: cannot write file: ")
    assert old.read_bytes() == b"the file as it was"
    assert not [p.name for p in exported.iterdir() if p.name.startswith(f".{output}")]
    old.unlink()


def test_bake_refuses_a_seed_beyond_int64_before_baking(tmp_path):
    result = run(["bake", SAMPLE_PATH, "--seed", str(2**63), "--rays", "8", "--no-cache", "-o", "x.npz"], tmp_path)
    assert_one_line(result, f"--seed must be an integer from 0 to {2**63 - 1}, got {2**63}")
    assert "bake:" not in result.stderr and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("light, fragment", [
    ("huge.exr", "huge.exr: parts[0].dataWindow: is 4096 x 4096 pixels, more than the 2,097,152"),
    ("claims.hdr", "claims.hdr: resolution: is 100000 x 100000 pixels"),
    ("big.json", "big.json: coefficients[1]: must be finite"),
    ("fifo.exr", "fifo.exr: is not a regular file"),
])
def test_light_files_end_in_one_line_under_the_address_space_limit(exported, tmp_path, light, fragment):
    import OpenEXR

    plane = np.zeros((4096, 4096), np.float32)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"R": plane, "G": plane, "B": plane}) as exr:
        exr.write(str(tmp_path / "huge.exr"))
    (tmp_path / "claims.hdr").write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 100000\n" + bytes(99))
    (tmp_path / "big.json").write_text('{"order": 2, "coefficients": [[1, 1, 1], [%d, 0, 0], [0, 0, 0], [0, 0, 0]]}'
                                       % 10**400)
    os.mkfifo(tmp_path / "fifo.exr")
    assert all(p.stat().st_size < 2**20 for p in tmp_path.iterdir() if p.is_file())
    result = run(["play", "character.gltf", "character.prt", "--clip", "wave", "--light", tmp_path / light,
                  "--max-frames", "1", "-o", tmp_path / "x.png"], exported)
    assert_one_line(result, fragment)
    assert not (tmp_path / "x.png").exists()


def test_an_interrupted_mp4_stops_its_encoder_and_leaves_the_old_file(tmp_path):
    from artprt.preview.video import FrameWriter

    video = tmp_path / "old.mp4"
    video.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with FrameWriter(video, 30) as writer:
            writer.write(np.zeros((16, 16, 3), np.uint8))
            encoder = writer._encoder
            raise KeyboardInterrupt
    assert encoder.process.poll() is not None  # ffmpeg is gone, not left running
    assert video.read_bytes() == b"old" and list(tmp_path.iterdir()) == [video]
    with FrameWriter(video, 30) as writer:  # and a whole one replaces it
        for shade in range(0, 250, 50):
            writer.write(np.full((16, 16, 3), shade, np.uint8))
    assert video.read_bytes()[4:8] == b"ftyp" and list(tmp_path.iterdir()) == [video]
