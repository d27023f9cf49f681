"""Playback and the demo: videos, stills and comparisons on disk, shading that matches
ray-traced truth to the asset's E, and one-line errors."""

import json
import os
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest
from scipy.ndimage import label

from artprt.exporter import load_character
from artprt.exporter.bake import BakeSettings, bake
from artprt.exporter.bake_cache import BakeCache
from artprt.exporter.frames import PoseSample
from artprt.exporter.metrics import transfer_error
from artprt.runtime import Character
from artprt.runtime.lighting import PRESETS, Lighting
from artprt.preview.camera import crowd_layout
from artprt.samples.sample_character import SAMPLE_PATH
from helpers import HANG_GUARD_S, artprt, shared_asset

HELD_OUT = [PoseSample("crouch", t) for t in (1.1, 1.4, 1.7, 1.95)]


@pytest.fixture(scope="module")
def held_out(sample_asset):
    """Model and ray-traced irradiance transfer of held-out crouch frames."""
    asset, cache = sample_asset
    character = Character.load(asset)
    truth = bake(load_character(SAMPLE_PATH), HELD_OUT, BakeSettings(order=4, rays=512), jobs=2,
                 cache=BakeCache(cache), progress=False).transfer
    poses = [character.clips[f.clip].sample(f.time) for f in HELD_OUT]
    model = np.array([character.transfer(p) for p in poses])
    return character, poses, model, truth


def shaded_error(character, poses, truth, lights):
    """Relative RMS error of evaluate's irradiance against truth under ``lights``: every
    pose under every light, one crowd."""
    crowd = character.new_instances(len(lights) * len(poses))
    for i in range(crowd.count):
        crowd.poses[i].assign(poses[i % len(poses)])
    character.evaluate(crowd, np.repeat([light.coefficients for light in lights], len(poses), axis=0))
    irradiance = crowd.radiance / (character.albedo / np.pi)
    expected = np.tile(truth, (len(lights), 1, 1)) @ crowd.character_lights
    return np.sqrt(np.sum((irradiance - expected) ** 2) / np.sum(expected ** 2))


def test_shaded_radiance_has_the_error_of_the_asset(held_out):
    """E is the expected relative error under random light with SH amplitude 1/(l+1):
    shading many such lights through ``evaluate`` must give E back."""
    character, poses, model, truth = held_out
    error = transfer_error(model, truth)
    rng = np.random.default_rng(0)
    scale = 1.0 / (np.repeat(np.arange(4), 2 * np.arange(4) + 1) + 1.0)
    lights = [Lighting(rng.normal(size=(16, 3)) * scale[:, None]) for _ in range(200)]
    assert shaded_error(character, poses, truth, lights) == pytest.approx(error, rel=0.15)
    for name in PRESETS:  # a hand-picked light: the same size of error
        assert shaded_error(character, poses, truth, [Lighting.preset(name)]) < 2.0 * error


def test_play_writes_a_gif_and_a_folder_of_frames(sample_asset, tmp_path):
    asset, _ = sample_asset
    gif = tmp_path / "walk.gif"
    result = artprt("play", SAMPLE_PATH, asset, "--clip", "walk", "--rotate-light", "--orbit", "--size", "96x64",
                    "--max-frames", "4", "-o", gif)
    assert result.returncode == 0, result.stderr
    frames = iio.imread(gif, index=None)
    assert frames.shape == (4, 64, 96, 3)
    assert frames[0].std() > 5  # a character, not an empty frame
    assert not np.array_equal(frames[0], frames[-1])
    folder = tmp_path / "frames"
    assert artprt("play", SAMPLE_PATH, asset, "--clip", "wave", "--size", "64x64", "--max-frames", "2",
                  "--light", "studio", "-o", folder).returncode == 0
    assert sorted(p.name for p in folder.iterdir()) == ["frame_0000.png", "frame_0001.png"]


def test_play_compare_puts_truth_artprt_and_unshadowed_over_their_error_maps(sample_asset, tmp_path):
    asset, cache = sample_asset
    still = tmp_path / "compare.png"
    result = artprt("play", SAMPLE_PATH, asset, "--clip", "crouch", "--compare", "--max-frames", "1",
                    "--truth-rays", "64", "--cache", cache, "--size", "80x60", "-o", still)
    assert result.returncode == 0, result.stderr
    assert "shaded error" in result.stdout
    image = iio.imread(still)
    assert image.shape == (120, 240, 3)
    scale, artprt_map, unshadowed_map = (image[60:, c:c + 80].astype(float) for c in (0, 80, 160))
    assert scale[30, 68, 0] > 200 > scale[30, 12, 0]  # the colour bar runs from dark to bright
    below_labels = slice(22, None)  # a 12-pixel label from row 6: at 80 px wide it can spill into the next panel
    assert unshadowed_map[below_labels].mean() > artprt_map[below_labels].mean()  # artprt is closer to truth


def test_play_writes_an_mp4(sample_asset, tmp_path):
    asset, _ = sample_asset
    video = tmp_path / "wave.mp4"
    assert artprt("play", SAMPLE_PATH, asset, "--clip", "wave", "--size", "64x48", "--max-frames", "3",
                  "-o", video).returncode == 0
    assert iio.imread(video, index=None).shape[1:] == (48, 64, 3)


def test_play_crowd_draws_each_instance_apart_on_its_own_clip(sample_asset, tmp_path):
    """Two instances side by side: two separate figures in the still, in different poses."""
    still = tmp_path / "crowd.png"
    result = artprt("play", SAMPLE_PATH, sample_asset[0], "--clip", "wave", "--crowd", "2", "--size", "160x80",
                    "--max-frames", "1", "-o", still)
    assert result.returncode == 0, result.stderr
    assert "(2 instances)" in result.stdout
    figures, count = label(iio.imread(still).max(axis=2) > 40)
    assert count >= 2
    areas = np.sort(np.bincount(figures.ravel())[1:])[::-1]
    assert areas[1] > 0.3 * areas[0] > 50  # two figures of a size, not one and some noise
    character = Character.load(sample_asset[0])
    layout = crowd_layout(character, 5, [character.clips["wave"]])
    assert len({tuple(p[:3, 3]) for p in layout.placements}) == 5  # five places
    assert len(set(np.round(layout.clip_times(0.0), 6))) == 5  # five phases


def test_a_crowd_too_large_for_memory_is_refused_before_any_work(sample_asset, tmp_path, monkeypatch):
    from artprt.samples import playback

    vertices = load_character(SAMPLE_PATH).mesh.vertex_count
    monkeypatch.setattr(playback, "MAX_CROWD_VERTICES", 10 * vertices)
    with pytest.raises(playback.PlaybackError,
                       match=f"--crowd 11: {vertices:,} vertices each make more than {10 * vertices:,}"):
        playback.play(SAMPLE_PATH, sample_asset[0], tmp_path / "x.png", playback.PlaybackOptions("walk", crowd=11))
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("args, message", [
    (["--clip", "walk", "--crowd", "2000"], "--crowd must be an integer from 0 to 1024, got 2000"),
    (["--clip", "walk", "--crowd", "2", "--compare"], "--crowd cannot be used with compare"),
    (["--clip", "jump"], "no clip 'jump' (clips: walk, wave, crouch, reach)"),
    (["--clip", "walk", "--size", "33x20"], "--size must be an even width and height from 16 to 8192, got (33, 20)"),
    (["--clip", "walk", "--light", "dusk"], "dusk"),
    (["--clip", "walk", "--fps", "0"], "--fps must be a number above 0 and at most 240, got 0.0"),
    (["--clip", "walk", "--fps", "inf"], "--fps must be a number above 0 and at most 240, got inf"),
    (["--clip", "walk", "--fps", "1000"], "--fps must be a number above 0 and at most 240, got 1000.0"),
])
def test_play_errors_are_one_line(sample_asset, tmp_path, args, message):
    result = artprt("play", SAMPLE_PATH, sample_asset[0], *args, "-o", tmp_path / "x.gif")
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.gif").exists()


@pytest.mark.parametrize("name, message", [("x.avi", "write .mp4, .gif, .png (a still) or a folder"),
                                           ("folder.png", "is a folder; give a file name"),
                                           ("missing/x.gif", "does not exist")])
def test_play_refuses_outputs_it_cannot_write_before_any_work(sample_asset, tmp_path, name, message):
    (tmp_path / "folder.png").mkdir()
    result = artprt("play", SAMPLE_PATH, sample_asset[0], "--clip", "walk", "--compare", "-o", tmp_path / name)
    assert result.returncode == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1  # no bake progress: refused first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.png"]


def test_play_refuses_a_gltf_the_asset_was_not_exported_from(sample_asset, tmp_path):
    fox = shared_asset("Fox.glb")
    result = artprt("play", fox, sample_asset[0], "--clip", "walk", "-o", tmp_path / "x.gif")
    assert result.returncode == 2
    assert "is not the file sample.prt was exported from" in result.stderr


def test_an_interrupted_video_leaves_the_old_file(sample_asset, tmp_path):
    from artprt.preview.video import FrameWriter

    video = tmp_path / "old.gif"
    video.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with FrameWriter(video, 30) as writer:
            writer.write(np.zeros((16, 16, 3), np.uint8))
            raise KeyboardInterrupt
    assert video.read_bytes() == b"old" and list(tmp_path.iterdir()) == [video]


def test_the_demo_exports_plays_and_compares_on_its_own(tmp_path):
    result = artprt("demo", "-o", tmp_path / "demo", "--jobs", "2")
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "demo"
    report = json.loads((folder / "export.json").read_text())
    assert report["validation_error"] < report["mean_transfer_validation_error"]
    assert iio.imread(folder / "wave.mp4", index=None).shape == (60, 480, 640, 3)
    height, width, _ = iio.imread(folder / "compare.png").shape
    assert width == 1440 and 960 < height < 1100  # two rows of panels, and the caption under them
    assert Character.load(folder / "sample.prt").model is not None
    # The still shows shadowing at a glance: unshadowed is far from the truth over the body
    # (0.12 of the mean luminance on sample character 1 under the sky, measured before version 2),
    # artprt near it.
    figures = json.loads((folder / "still.json").read_text())
    assert figures["unshadowed_difference"] >= 0.35
    assert figures["artprt_difference"] <= 0.4 * figures["unshadowed_difference"]
    assert figures["artprt_error"] < figures["unshadowed_error"] / 2


def test_the_viewer_without_a_display_says_so_and_opens_nothing(sample_asset):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run([sys.executable, "-m", "artprt", "view", SAMPLE_PATH, sample_asset[0], "--clip", "walk"],
                            capture_output=True, text=True, timeout=HANG_GUARD_S, env=env)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "artprt: error: no display (DISPLAY and WAYLAND_DISPLAY are unset): use artprt play to render a video instead"]
