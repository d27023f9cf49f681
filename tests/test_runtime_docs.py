"""docs/RUNTIME.md's engine loops, and README's, run as written: each path's code block is
taken from the page's text and executed, in a folder holding the demo's files."""

import os
import re
from pathlib import Path

import numpy as np
import pytest

from artprt.runtime import set_blas_threads
from artprt.runtime.threads import blas_threads
from artprt.samples.sample_character import SAMPLE_PATH

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "RUNTIME.md"
README = GUIDE.parent.parent / "README.md"


def section_code(title, page=GUIDE):
    """The Python code blocks of the section of ``page`` headed ``title``, joined."""
    text = page.read_text(encoding="utf-8")
    section = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert section, f"{page.name} has no section {title!r}"
    blocks = re.findall(r"```python\n(.*?)```", section.group(1), re.S)
    assert blocks, f"section {title!r} has no python block"
    return "\n".join(blocks)


@pytest.fixture
def demo_folder(sample_asset, tmp_path, monkeypatch):
    """A working folder with out/demo/sample.prt and sample.glb, as ``artprt demo`` leaves them."""
    demo = tmp_path / "out" / "demo"
    demo.mkdir(parents=True)
    os.symlink(sample_asset[0], demo / "sample.prt")
    os.symlink(SAMPLE_PATH, demo / "sample.glb")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_cpu_loop_runs_as_written_and_its_crowd_loops(demo_folder):
    namespace = {}
    exec(compile(section_code("The CPU path"), "docs/RUNTIME.md: The CPU path", "exec"), namespace)
    character, crowd, phases, t = (namespace[name] for name in ("character", "crowd", "phases", "t"))
    walk = character.clips["walk"]
    assert (t + phases).max() > walk.duration  # past the clip's end: without the loop it would hold its last pose
    expected = walk.sample((t + phases[0]) % walk.duration)
    np.testing.assert_allclose(crowd.poses[0].rotation, expected.rotation, atol=1e-9)  # weight 0: walk alone
    assert np.isfinite(crowd.vertex_radiance).all() and crowd.vertex_radiance.flags.c_contiguous
    assert np.ptp(crowd.positions[:, :, 0].mean(axis=1)) > 8  # the instances stand apart


def test_the_readmes_loop_runs_as_written_and_loops_its_clip(demo_folder):
    namespace = {}
    exec(compile(section_code("The runtime", README), "README.md: The runtime", "exec"), namespace)
    character, crowd, phases, t = (namespace[name] for name in ("character", "crowd", "phases", "t"))
    walk = character.clips["walk"]
    assert (t + phases).max() > walk.duration  # past the clip's end, it loops
    np.testing.assert_allclose(crowd.poses[0].rotation, walk.sample((t + phases[0]) % walk.duration).rotation,
                               atol=1e-9)  # instance 0 blends with weight 0: the walk alone
    assert np.isfinite(crowd.radiance).all() and np.ptp(crowd.positions[:, :, 0].mean(axis=1)) > 8


def test_the_headless_gpu_loop_runs_as_written_and_draws_the_crowd(demo_folder):
    namespace = {}
    exec(compile(section_code("The GPU path, headless"), "docs/RUNTIME.md: The GPU path, headless", "exec"),
         namespace)
    image, crowd = namespace["image"], namespace["crowd"]
    assert image.shape == (360, 640, 3) and image.dtype == np.uint8
    background = np.round(255 * np.array([0.08, 0.08, 0.1]))  # the clear colour, as stored
    drawn = np.abs(image.astype(float) - background).max(axis=2) > 12
    assert 0.02 < drawn.mean() < 0.9  # the crowd is in view, and not all of it
    assert not crowd.has_vertex_buffers  # the GPU path never made the CPU's vertex buffers


def test_the_thread_override_runs_as_written():
    exec(compile(section_code("Threads"), "docs/RUNTIME.md: Threads", "exec"), {})
    assert blas_threads() == 1
    set_blas_threads(1)


def test_the_windowed_loop_is_valid_python_for_the_same_calls():
    """No display and no pyglet here: the window's loop is compiled, and its runtime
    calls are the headless loop's."""
    code = section_code("The GPU path in a window")
    compile(code, "docs/RUNTIME.md: The GPU path in a window", "exec")
    for call in ("character.sample(", "character.evaluate_weights(", "renderer.show(", "renderer.draw(",
                 "ctx.copy_framebuffer(ctx.screen, renderer.framebuffer)"):
        assert call in code
