"""artprt-three and the web sample (samples/web, which uses it) in headless Chromium: the
package's reader reads what artprt writes and refuses what the Python reader refuses,
naming the same field; the page's per-frame numbers equal the Python runtime's; its
picture equals the moderngl renderer's; and ``artprt web`` serves it.

The browser tests need Debian's ``chromium``, Python's ``playwright`` (which drives it;
no browser of its own) and three.js (``npm ci`` in artprt-three, or fetched into the
cache by ``artprt web``): ``.ci/run`` installs all three. Without them they skip,
except in CI (``CI=true`` or ``ARTPRT_REQUIRE_SHARED=1``), where they fail.
"""

import base64
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from contextlib import contextmanager

import numpy as np
import pytest
from helpers import HANG_GUARD_S, shared_asset
from prt_mutations import flip, inflate_number, set_header_length, splice, truncate

import artprt
from artprt.exporter.baselines import ambient_occlusion
from artprt.format import FormatError, read_asset
from artprt.format.asset import asset_bytes
from artprt.runtime import Character
from artprt.runtime.lighting import Lighting
from artprt.runtime.render import Renderer, look_at, perspective
from artprt.runtime.sh import clamped_cosine
from artprt.runtime.skeleton import Pose
from artprt.samples import three_js, web_server
from artprt.samples.sample_character import SAMPLE_PATH

CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-quic", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader"]
SIZE = (480, 360)
LIGHT_ANGLE = 0.7  # radians about +y: the page turns the light itself, as Lighting.rotated_about_y
RELATIVE = 1e-4  # JS numbers against the Python runtime's
# the screenshot against the moderngl image: 8-bit sRGB luminance, character pixels only
MASK_IOU = 0.99  # the pixels either image covers, shared by both
MEAN_LUMINANCE_DIFFERENCE = 1.5  # mean |Δ luminance| (of 255) over the pixels both cover
BACKGROUND = np.array([20, 20, 26])  # (0.08, 0.08, 0.1) as 8-bit


def _required():
    return os.environ.get("CI") == "true" or os.environ.get("ARTPRT_REQUIRE_SHARED") == "1"


def _missing(what):
    if _required():
        pytest.fail(f"{what} is required in CI (.ci/run installs it)")
    pytest.skip(f"{what} is missing: the browser tests need it (.ci/run installs it)")


def _three():
    """The pinned three.js's folder (npm ci in artprt-three, or the cache)."""
    try:
        return three_js.three_root()
    except three_js.ThreeError as error:
        _missing(f"three.js ({error})")


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("Python's playwright (pip install -e '.[test]')")
    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    if executable is None:
        _missing("Debian's chromium (apt-get install chromium)")
    _three()
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_FLAGS, headless=True)
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def robot_asset(tmp_path_factory):
    """RobotExpressive exported quickly (16 rays, two clips at 5 fps, 0.3 MB budget: the
    default joint-block layout), with its glTF."""
    from artprt.exporter.bake_cache import BakeCache
    from artprt.exporter.export import ExportOptions, export
    from artprt.exporter.frames import parse_clip_list

    source = shared_asset("RobotExpressive.glb")
    folder = tmp_path_factory.mktemp("robot_web")
    options = ExportOptions(train=parse_clip_list("Wave,Dance@0%:30%"), rays=16, fps=5, augment=0, budget_mb=0.3)
    export(source, folder / "robot.prt", options, jobs=2, cache=BakeCache(folder / "cache"), progress=False)
    return source, folder / "robot.prt"


@pytest.fixture(scope="module")
def flat_asset(tmp_path_factory):
    """The NORMAL-less bend rig of test_flat_normals (an indexed quad, whose corners the
    importer gives vertices of their own, and an unindexed strip), exported quickly: the
    page must un-index the quad as the importer did to find the asset's vertices."""
    from artprt.exporter.export import ExportOptions, export
    from rigs import bend_rig

    folder = tmp_path_factory.mktemp("flat_web")
    source = bend_rig(folder)
    export(source, folder / "flat.prt", ExportOptions(rays=16, fps=10, augment=0, pca="none"), progress=False)
    return source, folder / "flat.prt"


@contextmanager
def served(source, asset):
    """``artprt web``'s server for a pair of files, on a free port, in a thread."""
    server = web_server.make_server(source, asset, port=0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.url
    finally:
        server.shutdown()
        server.server_close()


@contextmanager
def page_for(browser, source, asset):
    """The sample page for a pair of files, loaded (its error, if it has one, fails the test)."""
    with served(source, asset) as url:
        page = browser.new_page(viewport={"width": SIZE[0], "height": SIZE[1]})
        try:
            page.goto(url)
            page.wait_for_function("document.body.dataset.ready", timeout=120_000)
            if page.evaluate("document.body.dataset.ready") != "true":
                pytest.fail(f"the page failed: {page.evaluate('window.artprtError')}")
            yield page
        finally:
            page.close()


CASES = {  # name: (the fixture giving the files, clip, time); every asset but one carries a capsule prior
    "sample joint blocks": ("sample_blocks_asset", "wave", 0.4),
    "sample global basis": ("sample_asset", "crouch", 1.0),  # the crouch's bottom: beyond its training box
    "sample without a prior": ("sample_plain_asset", "wave", 0.4),
    "RobotExpressive": ("robot_asset", "Wave", 0.8),
    "indexed without NORMAL": ("flat_asset", "bend", 0.7),
}


def case_files(request, name):
    fixture, clip, time = CASES[name]
    value = request.getfixturevalue(fixture)
    source, asset = value if fixture in ("robot_asset", "flat_asset") else \
        (SAMPLE_PATH, value[0] if fixture == "sample_asset" else value)
    return source, asset, clip, time


def pose_the_page(page, clip, time, mode="artprt"):
    """Stop the page's clock at ``clip`` at ``time`` under the turned light; its numbers."""
    page.evaluate(f"artprt.pose({json.dumps(clip)}, {time}, {LIGHT_ANGLE}, {json.dumps(mode)})")
    return page.evaluate("artprt.state()")


def python_frame(character, state):
    """The Python runtime's frame at the page's pose (its local TRS, node by node) and light."""
    n = character.skeleton.node_count
    instances = character.new_instances()
    instances.poses[0].assign(Pose(*(np.reshape(state[key], (n, width)) for key, width in
                                     (("translations", 3), ("rotations", 4), ("scales", 3)))))
    character.evaluate(instances, Lighting.preset("sky").rotated_about_y(LIGHT_ANGLE))
    return instances


def prior_radiance(character, instances):
    """``(V, 3)``: what the capsule prior adds to instance 0's radiance (the Python runtime's)."""
    part = np.zeros((character.mesh.vertex_count, 1, 3), np.float32)
    character.prior.add_radiance(instances.positions, instances.normals, instances.palette, instances.world_lights,
                                 part)
    return part[:, 0] * character.albedo_over_pi


@pytest.mark.parametrize("name", CASES)
def test_the_page_computes_the_python_runtimes_weights_and_radiance(browser, request, name):
    source, asset, clip, time = case_files(request, name)
    character = Character.load(asset)
    with page_for(browser, source, asset) as page:
        state = pose_the_page(page, clip, time)
    # three.js's AnimationMixer poses the character as the asset's clip does
    expected = character.clips[clip].sample(time)
    rotations = np.reshape(state["rotations"], (-1, 4))
    assert np.abs(np.abs(np.sum(rotations * expected.rotation, axis=1)) - 1).max() < 1e-6
    np.testing.assert_allclose(np.reshape(state["translations"], (-1, 3)), expected.translation, atol=1e-6)
    instances = python_frame(character, state)
    np.testing.assert_allclose(state["features"], instances.features[0], atol=1e-9)
    np.testing.assert_allclose(np.reshape(state["worldLight"], (-1, 3)), instances.world_lights[0], atol=1e-9)
    # block weights (B, 3, K) and every vertex's radiance, to 1e-4 of their size
    weights = instances.weights[:, 0]
    np.testing.assert_allclose(np.reshape(state["weights"], weights.shape), weights, rtol=RELATIVE,
                               atol=RELATIVE * np.abs(weights).max())
    radiance = instances.radiance[0]
    np.testing.assert_allclose(np.reshape(state["radiance"], radiance.shape), radiance, rtol=RELATIVE,
                               atol=RELATIVE * np.abs(radiance).mean())
    assert (character.prior is None) == (name == "sample without a prior")
    if character.prior is not None:  # the prior is a part the page could not leave out and still agree
        assert np.abs(prior_radiance(character, instances)).max() > 100 * RELATIVE * np.abs(radiance).mean()
    # static AO's occlusion: the rest pose's transfer, l = 0 over the open lobe's
    occlusion = np.clip(ambient_occlusion(character.transfer(character.rest_pose())), 0.0, 1.0)
    np.testing.assert_allclose(state["occlusion"], occlusion, rtol=RELATIVE, atol=RELATIVE)


def moderngl_image(character, source, clip, time, mode):
    """The moderngl renderer's picture of the frame, its view and projection, and the exposure."""
    from artprt.exporter.textures import base_color_images

    instances = character.new_instances()
    character.sample(instances, clip, time)
    character.evaluate(instances, Lighting.preset("sky").rotated_about_y(LIGHT_ANGLE))
    points = instances.positions[0]
    low, high = points.min(axis=0), points.max(axis=0)
    target, radius = (low + high) / 2, np.linalg.norm(high - low) / 2
    distance = 3.2 * radius  # a little from the side, so the light's turn and the shadows show
    view = look_at(target + np.array([0.4 * distance, 0.25 * radius, distance]), target)
    projection = perspective(np.radians(35.0), SIZE[0] / SIZE[1], distance / 100, distance + 4 * radius)
    exposure = 0.85 / np.percentile(instances.radiance[0] @ np.array([0.2126, 0.7152, 0.0722]), 99)
    renderer = Renderer(character, SIZE, textures=base_color_images(source))
    try:
        renderer.set_palette(instances.palette)
        if mode == "artprt":
            renderer.show(instances)  # the block weights, and a prior's capsules and light
        elif mode == "model alone":  # artprt without its capsule prior: what a shader that left it out would draw
            renderer.set_vertex_radiance(instances.radiance[0] - prior_radiance(character, instances))
        elif mode == "unshadowed":
            renderer.set_unshadowed(instances.world_lights)
        else:  # static AO: the rest pose's occlusion times unshadowed light, as artprt view draws it
            occlusion = np.clip(ambient_occlusion(character.transfer(character.rest_pose())), 0.0, 1.0)
            lobes = clamped_cosine(instances.normals[0].astype(np.float64), character.sh_order)
            renderer.set_vertex_radiance(character.albedo_over_pi * (lobes @ instances.world_lights[0])
                                         * occlusion[:, None])
        renderer.exposure = exposure
        image = renderer.render(projection @ view).copy()
    finally:
        renderer.release()
    return image, view, projection, exposure


def page_image(page, clip, time, mode, view, projection, exposure):
    from PIL import Image

    pose_the_page(page, clip, time, mode)
    page.evaluate(f"artprt.setSize({SIZE[0]}, {SIZE[1]})")
    page.evaluate(f"artprt.setCamera({json.dumps(view.ravel().tolist())}, {json.dumps(projection.ravel().tolist())})")
    page.evaluate(f"artprt.setExposure({exposure})")
    data = page.evaluate("artprt.capture()").split(",", 1)[1]
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))


def image_difference(a, b):
    """(mask IoU, mean |Δ luminance| over the pixels both images cover) of two 8-bit sRGB images."""
    covered = [np.abs(image.astype(int) - BACKGROUND).max(axis=-1) > 6 for image in (a, b)]
    both, either = covered[0] & covered[1], covered[0] | covered[1]
    luminance = [image.astype(float) @ np.array([0.2126, 0.7152, 0.0722]) for image in (a, b)]
    return both.sum() / either.sum(), float(np.abs(luminance[0] - luminance[1])[both].mean())


@pytest.mark.parametrize("name", ["sample joint blocks", "RobotExpressive", "sample without a prior"])
def test_the_pages_picture_is_the_moderngl_renderers(browser, request, name, tmp_path):
    source, asset, clip, time = case_files(request, name)
    character = Character.load(asset)
    with page_for(browser, source, asset) as page:
        results = {}
        for mode in ("artprt", "unshadowed", "static AO"):
            reference, view, projection, exposure = moderngl_image(character, source, clip, time, mode)
            results[mode] = reference, page_image(page, clip, time, mode, view, projection, exposure)
    for mode, (reference, shown) in results.items():
        iou, difference = image_difference(shown, reference)
        assert iou >= MASK_IOU and difference <= MEAN_LUMINANCE_DIFFERENCE, (mode, iou, difference)
    # the metric tells shadows apart: artprt's page against unshadowed moderngl is far off
    _, shadows = image_difference(results["artprt"][1], results["unshadowed"][0])
    assert shadows > 2 * MEAN_LUMINANCE_DIFFERENCE, shadows
    if character.prior is not None:  # and a page that left the capsule prior out would be too
        _, prior = image_difference(results["artprt"][1], moderngl_image(character, source, clip, time, "model alone")[0])
        assert prior > 2 * MEAN_LUMINANCE_DIFFERENCE, prior


# -- artprt-three's reader against the Python reader -------------------------------------


def js_read(page, data):
    """artprt-three's verdict on bytes: ``{"ok": True}`` or ``{"ok": False, "field", "message"}``."""
    encoded = base64.b64encode(data).decode()
    return page.evaluate("""async (encoded) => {
        const { readPRT } = await import('artprt-three');
        const bytes = Uint8Array.from(atob(encoded), (c) => c.charCodeAt(0));
        try { await readPRT(bytes, 'bad.prt'); return { ok: true }; }
        catch (error) { return { ok: false, name: error.name, field: error.field, message: error.message }; }
    }""", encoded)


def python_read(path, data):
    path.write_bytes(data)
    try:
        read_asset(path, verify=True)
    except FormatError as error:
        return {"ok": False, "field": error.field}
    return {"ok": True}


def rebuilt(asset, tensors=None, **doc):
    """The asset's bytes written again with tensors replaced (None: removed) and metadata keys changed."""
    stored = {name: np.asarray(a) for name, a in asset.tensors.items()}
    for name, value in (tensors or {}).items():
        if value is None:
            stored.pop(name)
        else:
            stored[name] = value
    return asset_bytes(stored, {**asset.metadata, **doc})


def test_prt_js_refuses_what_the_python_reader_refuses(browser, sample_blocks_asset, tmp_path):
    data = sample_blocks_asset.read_bytes()
    asset = read_asset(sample_blocks_asset)
    rows = asset["joint_blocks/rows"].copy()
    rows[3] = 2 ** 16 - 1
    joints, radii = asset["prior/capsule_joints"].copy(), asset["prior/capsule_radii"].copy()
    joints[1], radii[2] = len(asset["skin/palette_nodes"]), 0.0
    named = {  # bytes: the field both readers must name
        truncate(data, 5): "header",
        set_header_length(data, 2 ** 40): "header",
        flip(data, [8 * (len(data) - 3)]): "checksum",
        rebuilt(asset, schema_version="2.0"): "metadata.schema_version",
        rebuilt(asset, {"joint_blocks/frames": None}): "joint_blocks/frames",
        rebuilt(asset, {"joint_blocks/rows": rows}): "joint_blocks/rows",
        rebuilt(asset, {"joint_blocks/basis.scale": None}): "joint_blocks/basis.scale",
        rebuilt(asset, {"skin/palette_nodes": asset["skin/palette_nodes"].astype(np.float32)}): "skin/palette_nodes",
        # the capsule prior (FORMAT.md 3.8): a palette entry beyond P, a radius of 0, an
        # occlusion above 1, a prior without the model it is part of, a tensor missing
        rebuilt(asset, {"prior/capsule_joints": joints}): "prior/capsule_joints",
        rebuilt(asset, {"prior/capsule_radii": radii}): "prior/capsule_radii",
        rebuilt(asset, {"prior/occlusion": np.full_like(asset["prior/occlusion"], 1.5)}): "prior/occlusion",
        rebuilt(asset, {name: None for name in asset.tensors if name.startswith("joint_blocks/")}): "prior/occlusion",
        rebuilt(asset, {"prior/capsule_ends": None}): "prior/capsule_ends",
    }
    rng = np.random.default_rng(20)
    fuzzed = [flip(data, rng.integers(0, 8 * len(data), 3)) for _ in range(8)]
    fuzzed += [inflate_number(data, int(rng.integers(0, 1000)), int(value)) for value in (0, 7, 2 ** 31, 2 ** 53, 10 ** 30)]
    fuzzed += [truncate(data, int(rng.integers(8, len(data)))) for _ in range(4)]
    fuzzed += [splice(data, int(rng.integers(0, 400)), bytes(rng.integers(0, 256, 12, dtype=np.uint8))) for _ in range(4)]
    with page_for(browser, SAMPLE_PATH, sample_blocks_asset) as page:
        assert js_read(page, data) == {"ok": True}
        for bad, field in named.items():
            verdict = js_read(page, bad)
            assert verdict["name"] == "PRTError" and verdict["field"] == field, verdict
            assert verdict["message"].startswith(f"bad.prt: {field}: ") and "\n" not in verdict["message"]
            assert python_read(tmp_path / "bad.prt", bad)["field"] == field
            if field == "metadata.schema_version":
                assert "file has schema version 2.0; this reader reads version 1.5" in verdict["message"]
        for bad in fuzzed:
            verdict, expected = js_read(page, bad), python_read(tmp_path / "fuzzed.prt", bad)
            assert verdict["ok"] == expected["ok"] and verdict.get("field") == expected.get("field"), (verdict, expected)


# -- artprt web --------------------------------------------------------------------------


ODD_PATHS = ("../web_server.py", "%2e%2e/%2e%2e/pyproject.toml", "asset/../../pyproject.toml", "asset/cache",
             "package-lock.json/x", "asset/sample_blocks.prt%00.js", "main.js%00", "%00", "index.html%00.js",
             "three/../../pyproject.toml", "three/build/%2e%2e/package.json", "three/package.json",
             "artprt-three/package-lock.json", "artprt-three/src/../package-lock.json",
             "artprt-three/node_modules/three/build/three.module.js", "..%5c..%5cpyproject.toml", "main.js%5c",
             "/etc/passwd", "%2fetc%2fpasswd", "asset//sample_blocks.prt", "./main.js", "%ff%fe.js", "main.js%0a",
             "a" * 5000, "three/build/" + "x/" * 300 + "y.js", "web/main.js", "__init__.py", "three_js.py")


def fetch(url):
    with urllib.request.urlopen(url, timeout=30) as response:
        return response.headers.get("Content-Type"), response.read()


def test_artprt_web_serves_the_page_the_modules_and_the_files(sample_blocks_asset):
    _three()
    with served(SAMPLE_PATH, sample_blocks_asset) as url:
        kind, page = fetch(url)
        assert kind == "text/html" and b'type="importmap"' in page
        config = json.loads(fetch(url + "config.json")[1])
        np.testing.assert_allclose(config["light"], Lighting.preset("sky").coefficients)
        assert fetch(url + config["prt"])[1] == sample_blocks_asset.read_bytes()
        assert fetch(url + config["glb"]) == ("model/gltf-binary", SAMPLE_PATH.read_bytes())
        for module in ("main.js", "artprt-three/src/index.js", "artprt-three/src/prt.js",
                       "three/build/three.module.js", "three/examples/jsm/loaders/GLTFLoader.js"):
            assert fetch(url + module)[0] == "text/javascript"  # module scripts need a JavaScript type
        assert json.loads(fetch(url + "artprt-three/package.json")[1])["name"] == "artprt-three"
        for outside in ODD_PATHS:
            with pytest.raises(urllib.error.HTTPError) as refused:
                fetch(url + outside)
            assert refused.value.code == 404, outside


def test_the_cli_prints_the_url_and_serves_until_terminated(sample_blocks_asset):
    command = [sys.executable, "-m", "artprt", "web", SAMPLE_PATH, sample_blocks_asset, "--port", "0", "--no-browser"]
    process = subprocess.Popen(list(map(str, command)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        url = line.split(" at ", 1)[1].split()[0]
        assert url.startswith("http://127.0.0.1:") and "sample_blocks.prt" in line
        assert json.loads(fetch(url + "config.json")[1])["prt"] == "asset/sample_blocks.prt"
    finally:
        process.send_signal(signal.SIGTERM)
        _, errors = process.communicate(timeout=30)
    assert process.returncode == 128 + signal.SIGTERM and "Traceback" not in errors


@pytest.mark.parametrize("arguments, message", [
    (["missing.glb", "{asset}"], "missing.glb: cannot read file"),
    (["{glb}", "missing.prt"], "missing.prt: cannot read file"),
    (["{not_the_source}", "{asset}"], "not_the_source.glb: is not the file sample_blocks.prt was exported from"),
    (["{asset}", "{asset}"], "sample_blocks.prt: the page loads a .glb or .gltf file"),
    (["{glb}", "{asset}", "--clip", "fly"], "sample_blocks.prt: no clip 'fly'"),
    (["{glb}", "{asset}", "--light", "moon"], "moon: is neither a preset"),
    (["{glb}", "{asset}", "--port", "70000"], "--port must be from 0 to 65535"),
])
def test_the_cli_refuses_bad_input_in_one_line(sample_blocks_asset, tmp_path, arguments, message):
    not_the_source = tmp_path / "not_the_source.glb"
    not_the_source.write_bytes(b"glTF" + bytes(60))
    values = {"asset": sample_blocks_asset, "glb": SAMPLE_PATH, "not_the_source": not_the_source}
    result = subprocess.run([sys.executable, "-m", "artprt", "web", *(a.format(**values) for a in arguments),
                             "--no-browser"], capture_output=True, text=True, timeout=HANG_GUARD_S)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_the_packages_version_is_the_python_packages():
    root = three_js.package_root()
    python = artprt.__version__
    package = json.loads((root / "package.json").read_text())
    lock = json.loads((root / "package-lock.json").read_text())
    assert package["version"] == lock["version"] == lock["packages"][""]["version"] == python
    assert package["name"] == "artprt-three" and "three" in package["peerDependencies"]
    assert lock["packages"]["node_modules/three"]["version"] == package["devDependencies"]["three"]  # the pin


# -- non-finite values: both readers --------------------------------------------------


@pytest.fixture(scope="module")
def reader_page(browser, sample_blocks_asset):
    with page_for(browser, SAMPLE_PATH, sample_blocks_asset) as page:
        yield page


def _agree(page, bad, tmp_path, field):
    """artprt-three names ``field``; the Python reader the same (issue 32 makes it refuse
    these; until then it accepts them, and the comparison is an expected failure)."""
    verdict = js_read(page, bad)
    assert verdict["ok"] is False and verdict["field"] == field, verdict
    assert verdict["message"].startswith(f"bad.prt: {field}: ") and "\n" not in verdict["message"]
    expected = python_read(tmp_path / "bad.prt", bad)
    if expected["ok"]:
        pytest.xfail(f"the Python reader accepts what artprt-three refuses at {field} (issue 32)")
    assert expected["field"] == field


@pytest.mark.parametrize("value", [np.inf, -np.inf, np.nan])
@pytest.mark.parametrize("companion", ["joint_blocks/basis.scale", "joint_blocks/coefficients.offset"])
def test_a_non_finite_quantization_companion_is_refused(reader_page, sample_blocks_asset, tmp_path, companion, value):
    asset = read_asset(sample_blocks_asset)
    if companion not in asset.tensors:
        pytest.skip(f"{companion} is not in this export (not int8)")
    changed = np.array(asset[companion], dtype=np.float32)
    changed.flat[len(changed.flat) // 2] = value
    _agree(reader_page, rebuilt(asset, {companion: changed}), tmp_path, companion)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_a_non_finite_number_under_an_unknown_metadata_key_is_refused(reader_page, sample_blocks_asset, tmp_path, literal):
    from artprt.format.asset import asset_bytes as write

    asset = read_asset(sample_blocks_asset)
    stored = {name: np.asarray(a) for name, a in asset.tensors.items()}
    data = write(stored, {**asset.metadata, "vendor_note": {"gain": 123456789.0}})
    bad = data.replace(b"123456789.0", literal.encode().ljust(11))  # same length: the header stays the same size
    assert bad != data
    assert js_read(reader_page, data) == {"ok": True}
    _agree(reader_page, _rehashed(bad), tmp_path, "__metadata__.artprt")


def _rehashed(data):
    """``data`` with its artprt_sha256 recomputed, so that only the change is wrong."""
    import hashlib

    start = data.index(b'"artprt_sha256":"') + len(b'"artprt_sha256":"')
    zeroed = data[:start] + b"0" * 64 + data[start + 64:]
    return data[:start] + hashlib.sha256(zeroed).hexdigest().encode() + data[start + 64:]


# -- artprt web under hostile clients ---------------------------------------------------


def _start_web(asset, **env):
    command = [sys.executable, "-m", "artprt", "web", SAMPLE_PATH, asset, "--port", "0", "--no-browser"]
    process = subprocess.Popen(list(map(str, command)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, **env})
    for line in process.stdout:
        if line.startswith("serving "):
            return process, line.split(" at ", 1)[1].split()[0]
    _, errors = process.communicate(timeout=30)
    pytest.fail(f"artprt web did not start: {errors}")


def _reset(port, request):
    """Send ``request``, read a little, and reset the connection (RST, not FIN)."""
    import socket
    import struct

    with socket.create_connection(("127.0.0.1", port), timeout=60) as client:  # a hang guard
        client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        client.sendall(request)
        if request.endswith(b"\r\n\r\n"):
            client.recv(100)


def test_clients_that_reset_leave_one_line_each_and_a_server_that_answers(sample_blocks_asset):
    import socket
    from concurrent.futures import ThreadPoolExecutor

    _three()
    process, url = _start_web(sample_blocks_asset)
    port = int(url.rsplit(":", 1)[1].strip("/"))
    try:
        requests = [b"GET /three/build/three.core.js HTTP/1.1\r\nHost: x\r\n\r\n",  # reset while it sends 1 MB
                    b"GET /config.json HTTP/1.1\r\nHo",  # reset mid-header
                    b"GET /asset/sample_blocks.prt HTTP/1.1\r\n\r\n"]
        with ThreadPoolExecutor(8) as pool:
            list(pool.map(lambda i: _reset(port, requests[i % len(requests)]), range(50)))
        for raw in (b"GET /main.js\x00 HTTP/1.0\r\n\r\n", b"GET /../pyproject.toml HTTP/1.0\r\n\r\n",
                    b"GET /asset/sample_blocks.prt%00.js HTTP/1.0\r\n\r\n", b"GET \xff\xfe HTTP/1.0\r\n\r\n"):
            with socket.create_connection(("127.0.0.1", port), timeout=60) as client:
                client.sendall(raw)
                status = client.makefile("rb").readline()
            assert status.split()[1] in (b"404", b"400"), (raw, status)
        assert json.loads(fetch(url + "config.json")[1])["prt"] == "asset/sample_blocks.prt"  # still answering
        assert fetch(url + "main.js")[0] == "text/javascript"
    finally:
        process.send_signal(signal.SIGINT)  # stderr left undrained until it exits
        _, errors = process.communicate(timeout=30)
    lines = errors.strip().splitlines()
    assert "Traceback" not in errors and process.returncode != 0 and "artprt: interrupted" in lines, errors
    logged = [line for line in lines if line != "artprt: interrupted"]  # a handler may still log after it
    assert 4 <= len(logged) <= 50 + 4 and all(line.startswith("artprt web: 127.0.0.1:") for line in logged), errors


# -- the unshadowed snippet: both renderers' copies, one output --------------------------


def test_the_unshadowed_snippets_of_both_renderers_give_one_output():
    """runtime/render.py's unshadowed() and artprt-three's prtUnshadowed(), compiled
    side by side in one GL program (a compute shader), on the same normals and light,
    against numpy's clamped cosine."""
    import re

    from artprt.runtime import render
    from artprt.runtime.sh import clamped_cosine_factors

    order = 4
    python_glsl = re.search(r"vec3 unshadowed\(vec3 n\) \{.*?\n\}\n", render._VERTEX_SHADER, re.S).group(0)
    js = (three_js.package_root() / "src" / "shader.js").read_text()
    js_glsl = re.search(r"export const UNSHADOWED_GLSL = /\* glsl \*/ `(.*?)`;", js, re.S).group(1)
    lobe = ", ".join(f"{v:.9e}" for v in clamped_cosine_factors(order).ravel())  # as render.py writes it
    source = f"""#version 430
#define ORDER {order}
#define PRT_ORDER {order}
layout(local_size_x = 1) in;
layout(std430, binding = 0) readonly buffer Normals {{ vec4 normals[]; }};
layout(std430, binding = 1) writeonly buffer Values {{ vec4 values[]; }};  // (python, js) per normal
uniform vec3 prtSky[ORDER * ORDER];
const float LOBE[ORDER * ORDER] = float[]({lobe});
const float PRT_LOBE[ORDER * ORDER] = float[]({lobe});
vec3 sky_light(int k) {{ return prtSky[k]; }}
{python_glsl}
{js_glsl}
void main() {{
    uint i = gl_GlobalInvocationID.x;
    values[2 * i] = vec4(unshadowed(normals[i].xyz), 0.0);
    values[2 * i + 1] = vec4(prtUnshadowed(normals[i].xyz), 0.0);
}}
"""
    rng = np.random.default_rng(33)
    normals = rng.normal(size=(500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    light = rng.normal(size=(order * order, 3))
    context = render.create_context()
    try:
        shader = context.compute_shader(source)
        shader["prtSky"].value = [tuple(map(float, row)) for row in light]
        context.buffer(np.pad(normals, ((0, 0), (0, 1))).astype("f4").tobytes()).bind_to_storage_buffer(0)
        output = context.buffer(reserve=len(normals) * 32)
        output.bind_to_storage_buffer(1)
        shader.run(len(normals))
        values = np.frombuffer(output.read(), dtype="f4").reshape(-1, 2, 4)[..., :3]
    finally:
        context.release()
    expected = clamped_cosine(normals, order) @ light
    np.testing.assert_array_equal(values[:, 0], values[:, 1])  # the same arithmetic, bit for bit
    np.testing.assert_allclose(values[:, 1], expected, atol=1e-5 * np.abs(expected).max())




def test_the_capsule_snippets_of_both_renderers_give_one_output():
    """runtime/render.py's capsule_sh() and artprt-three's prtCapsuleSH() (the prior's
    per-capsule term), side by side in one compute shader, on the same points, normals
    and capsules, against the CPU's vertex pass (runtime/prior.py) with one capsule, whose
    overlap scale is 1, its fade included."""
    import re
    from types import SimpleNamespace

    from artprt.runtime import render
    from artprt.runtime.capsules import nearest_on_segments
    from artprt.runtime.prior import FADE, CapsulePrior
    from artprt.runtime.sh import basis_factors, clamped_cosine

    fade = FADE
    order = 4
    python_glsl = re.search(r"float capsule_sh\(.*?\n\}\n", render._VERTEX_SHADER, re.S).group(0)
    js = (three_js.package_root() / "src" / "shader.js").read_text()
    js_glsl = re.search(r"export const CAPSULE_GLSL = /\* glsl \*/ `(.*?)`;", js, re.S).group(1)
    basis = ", ".join(f"{v:.9e}" for v in basis_factors(order).ravel())
    source = f"""#version 430
#define ORDER {order}
#define PRT_ORDER {order}
#define FADE {fade:.9e}
#define PRT_FADE {fade:.9e}
layout(local_size_x = 1) in;
layout(std430, binding = 0) readonly buffer Inputs {{ vec4 inputs[]; }};  // p, n, (a, r), b per case
layout(std430, binding = 1) writeonly buffer Values {{ float values[]; }};  // (python, js) × (F, hidden)
const float PI = 3.141592653589793;
const float PRT_PI = 3.141592653589793;
const float BASIS[ORDER * ORDER] = float[]({basis});
const float PRT_BASIS[ORDER * ORDER] = float[]({basis});
{python_glsl}
{js_glsl}
void main() {{
    uint i = gl_GlobalInvocationID.x;
    vec3 p = inputs[4 * i].xyz, n = inputs[4 * i + 1].xyz, a = inputs[4 * i + 2].xyz, b = inputs[4 * i + 3].xyz;
    float r = inputs[4 * i + 2].w;
    float python[ORDER * ORDER], js[ORDER * ORDER];
    for (int k = 0; k < ORDER * ORDER; ++k) python[k] = js[k] = 0.0;
    values[2 * 17 * i] = capsule_sh(p, n, a, b, r, python);
    values[(2 * i + 1) * 17] = prtCapsuleSH(p, n, a, b, r, js);
    for (int k = 0; k < ORDER * ORDER; ++k) {{
        values[2 * 17 * i + 1 + k] = python[k];
        values[(2 * i + 1) * 17 + 1 + k] = js[k];
    }}
}}
"""
    rng = np.random.default_rng(29)
    count = 400
    points = rng.normal(size=(count, 3)) * 0.5
    normals = rng.normal(size=(count, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    ends = rng.normal(size=(count, 2, 3)) * 0.6
    ends[:40, 1] = ends[:40, 0]  # spheres
    radii = rng.uniform(0.05, 0.8, count)
    inputs = np.zeros((count, 4, 4), np.float32)
    inputs[:, 0, :3], inputs[:, 1, :3], inputs[:, 2, :3], inputs[:, 3, :3] = points, normals, ends[:, 0], ends[:, 1]
    inputs[:, 2, 3] = radii
    context = render.create_context()
    try:
        shader = context.compute_shader(source)
        context.buffer(inputs.tobytes()).bind_to_storage_buffer(0)
        output = context.buffer(reserve=count * 2 * 17 * 4)
        output.bind_to_storage_buffer(1)
        shader.run(count)
        values = np.frombuffer(output.read(), dtype="f4").reshape(count, 2, 17)
    finally:
        context.release()
    np.testing.assert_array_equal(values[:, 0], values[:, 1])  # the same arithmetic, bit for bit
    p64, n64, e64, r64 = (inputs[:, 0, :3].astype(float), inputs[:, 1, :3].astype(float),
                          inputs[:, 2:, :3].astype(float), inputs[:, 2, 3].astype(float))
    h = np.array([np.linalg.norm(nearest_on_segments(p64[i:i + 1], e64[i:i + 1])) for i in range(count)]) / r64
    one_vertex = SimpleNamespace(joints=np.zeros((1, 1), int), weights=np.ones((1, 1)), vertex_count=1)
    identity = np.eye(4)[None].repeat(2, axis=0)
    expected = np.concatenate([
        clamped_cosine(n64[i:i + 1], order) - CapsulePrior([1], e64[i:i + 1], r64[i:i + 1], [1.0], one_vertex).transfer(
            inputs[i:i + 1, 0, :3], inputs[i:i + 1, 1, :3], identity, order) for i in range(count)]) / np.pi
    seen = h > 1.0
    assert 0.2 < seen.mean() < 0.95 and (expected[:, 0] > 1e-3).sum() > 50  # inside, outside, near and far
    assert (values[~seen, 0] == 0).all()
    # float32 against float64: the horizon case's F is a difference of terms near 1, good to
    # a few 1e-5 (and g_l's near h = 1)
    np.testing.assert_allclose(values[:, 0, 1:], expected, atol=1e-4 * np.abs(expected).max(), rtol=1e-3)
    # F itself: hidden's l = 0 is F g_0 Y_00
    np.testing.assert_allclose(values[:, 0, 0], expected[:, 0] * 2 * np.sqrt(np.pi), atol=5e-5, rtol=1e-3)

# -- artprt-three in an app of its own, installed with npm -------------------------------

APP = """<!doctype html>
<body style="margin: 0">
<script>
  addEventListener('error', (event) => { window.appError = String(event.message); document.body.dataset.ready = 'error'; });
  addEventListener('unhandledrejection', (event) => { window.appError = String(event.reason?.message ?? event.reason); document.body.dataset.ready = 'error'; });
</script>
<script type="importmap">
  { "imports": { "three": "./node_modules/three/build/three.module.js",
                 "three/addons/": "./node_modules/three/examples/jsm/",
                 "artprt-three": "./node_modules/artprt-three/src/index.js" } }
</script>
<script type="module">
  import * as THREE from 'three';
  import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
  import { registerPRT, attachPRT } from 'artprt-three';

  const renderer = new THREE.WebGLRenderer({ antialias: true });
  renderer.setSize(innerWidth, innerHeight);
  document.body.append(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color().setRGB(0.08, 0.08, 0.1, THREE.SRGBColorSpace);
  const camera = new THREE.PerspectiveCamera(35, innerWidth / innerHeight, 0.1, 100);
  camera.position.set(0, 1, 6);

  const gltf = await registerPRT(new GLTFLoader()).loadAsync('character.glb');  // and character.prt
  scene.add(gltf.scene);
  const mesh = gltf.scene.getObjectByProperty('isSkinnedMesh', true);
  const shading = attachPRT(mesh, gltf.userData.prt);
  const mixer = new THREE.AnimationMixer(gltf.scene);
  mixer.clipAction(gltf.animations[0]).play();
  const light = [[1.8, 1.8, 2.0], [1.2, 1.2, 1.4], [0, 0, 0], [0, 0, 0]];
  const clock = new THREE.Clock();
  renderer.setAnimationLoop(() => {
    mixer.update(clock.getDelta());
    shading.update(light);
    renderer.render(scene, camera);
  });
  window.app = { THREE, gltf, mesh, shading, mixer, renderer, scene, camera };
  document.body.dataset.ready = 'true';
</script>
"""

APP_FRAME = """({ clip, time, light, view, projection, exposure, size }) => {
  const { THREE, gltf, shading, mixer, renderer, scene, camera } = window.app;
  renderer.setAnimationLoop(null);
  mixer.stopAllAction();
  mixer.clipAction(THREE.AnimationClip.findByName(gltf.animations, clip)).play();
  mixer.setTime(time);
  shading.update(light);
  renderer.setPixelRatio(1);
  renderer.setSize(size[0], size[1]);
  camera.matrixAutoUpdate = camera.matrixWorldAutoUpdate = false;
  camera.matrixWorldInverse.fromArray(view).transpose();
  camera.matrixWorld.copy(camera.matrixWorldInverse).invert();
  camera.projectionMatrix.fromArray(projection).transpose();
  camera.projectionMatrixInverse.copy(camera.projectionMatrix).invert();
  shading.exposure = exposure;
  renderer.render(scene, camera);
  return { ...shading.snapshot(), image: renderer.domElement.toDataURL('image/png') };
}"""


@contextmanager
def static_site(folder):
    """A plain static file server for ``folder``, as an app's developer would use."""
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    class Quiet(SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), lambda *a: Quiet(*a, directory=str(folder)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="module")
def npm_app(tmp_path_factory, sample_blocks_asset):
    """A minimal three.js app (APP, the package README's) with artprt-three packed from
    the repository and installed with npm beside the pinned three.js, and the sample
    character as character.glb and character.prt."""
    npm = shutil.which("npm")
    if npm is None:
        _missing("npm")
    _three()
    package = three_js.package_root()
    version, _ = three_js.pinned()
    folder = tmp_path_factory.mktemp("npm_app")
    packed = subprocess.run([npm, "pack", str(package), "--pack-destination", str(folder)], capture_output=True,
                            text=True, timeout=300)
    assert packed.returncode == 0, packed.stderr
    tarball = next(folder.glob("artprt-three-*.tgz"))
    (folder / "package.json").write_text(json.dumps({
        "name": "app", "private": True, "dependencies": {"artprt-three": f"file:{tarball.name}", "three": version}}))
    installed = subprocess.run([npm, "install", "--no-audit", "--no-fund", "--prefer-offline"], cwd=folder,
                               capture_output=True, text=True, timeout=600)
    assert installed.returncode == 0, installed.stderr
    assert not (folder / "node_modules" / "artprt-three").is_symlink()  # a real install, not a link to the repo
    shutil.copyfile(SAMPLE_PATH, folder / "character.glb")
    shutil.copyfile(sample_blocks_asset, folder / "character.prt")
    (folder / "index.html").write_text(APP)
    return folder


def test_a_minimal_app_with_the_npm_package_shades_a_skinned_mesh_as_the_python_runtime(browser, npm_app):
    from PIL import Image

    clip, time = "wave", 0.4
    asset = npm_app / "character.prt"
    character = Character.load(asset)
    reference, view, projection, exposure = moderngl_image(character, SAMPLE_PATH, clip, time, "artprt")
    light = Lighting.preset("sky").rotated_about_y(LIGHT_ANGLE).coefficients
    with static_site(npm_app) as url:
        page = browser.new_page(viewport={"width": SIZE[0], "height": SIZE[1]})
        try:
            page.goto(url)
            page.wait_for_function("document.body.dataset.ready", timeout=120_000)
            assert page.evaluate("document.body.dataset.ready") == "true", page.evaluate("window.appError")
            assert page.evaluate("app.mesh.isSkinnedMesh && app.shading.meshes.length") == 1
            state = page.evaluate(APP_FRAME, {"clip": clip, "time": time, "light": light.tolist(),
                                              "view": view.ravel().tolist(), "projection": projection.ravel().tolist(),
                                              "exposure": exposure, "size": list(SIZE)})
        finally:
            page.close()
    instances = python_frame(character, state)
    np.testing.assert_allclose(state["features"], instances.features[0], atol=1e-9)
    weights, radiance = instances.weights[:, 0], instances.radiance[0]
    np.testing.assert_allclose(np.reshape(state["weights"], weights.shape), weights, rtol=RELATIVE,
                               atol=RELATIVE * np.abs(weights).max())
    np.testing.assert_allclose(np.reshape(state["radiance"], radiance.shape), radiance, rtol=RELATIVE,
                               atol=RELATIVE * np.abs(radiance).mean())
    shown = np.asarray(Image.open(io.BytesIO(base64.b64decode(state["image"].split(",", 1)[1]))).convert("RGB"))
    iou, difference = image_difference(shown, reference)
    assert iou >= MASK_IOU and difference <= MEAN_LUMINANCE_DIFFERENCE, (iou, difference)


# -- crowds ------------------------------------------------------------------------------

CROWD_CHECK = """async (count) => {
  const A = window.artprt, { THREE, SkeletonUtils, renderer, scene } = A;
  const { attachPRT } = await import('artprt-three');
  const { crowd, members, group } = A.crowd(count);
  const side = 160, gl = renderer.getContext();
  A.setSize(side, side);
  const box = new THREE.Box3().setFromObject(A.gltf.scene, true);
  const centre = box.getCenter(new THREE.Vector3()), reach = box.getSize(new THREE.Vector3()).length();
  const eye = new THREE.PerspectiveCamera(35, 1, reach / 100, reach * 10);
  const read = () => {
    renderer.render(scene, eye);
    const pixels = new Uint8Array(side * side * 4);
    gl.readPixels(0, 0, side, side, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    return pixels;
  };
  members.forEach((m) => { m.object.visible = false; });
  const background = read();  // nothing but the background
  const results = [];
  for (let i = 0; i < members.length; i++) {
    const m = members[i];
    members.forEach((other, j) => { other.object.visible = j === i; });
    eye.position.copy(m.object.position).add(new THREE.Vector3(centre.x + 0.3 * reach, centre.y, centre.z + 1.6 * reach));
    eye.lookAt(m.object.position.clone().add(centre));
    const inCrowd = read();
    const object = SkeletonUtils.clone(A.gltf.scene);
    object.visible = true;
    object.position.copy(m.object.position);
    scene.add(object);
    const mixer = new THREE.AnimationMixer(object);
    mixer.clipAction(THREE.AnimationClip.findByName(A.gltf.animations, m.clip)).play();
    mixer.setTime(m.phase);
    const single = attachPRT(object, A.asset);
    single.exposure = crowd.exposure;
    single.update(m.instance.light);
    group.visible = false;
    const alone = read();
    group.visible = true;
    scene.remove(object);
    let weightError = 0, weightScale = 0, pixelError = 0, covered = 0;
    single.weights.forEach((w, k) => {
      weightError = Math.max(weightError, Math.abs(w - m.instance.weights[k]));
      weightScale = Math.max(weightScale, Math.abs(w));
    });
    for (let p = 0; p < alone.length; p++) pixelError = Math.max(pixelError, Math.abs(alone[p] - inCrowd[p]));
    for (let p = 0; p < alone.length; p += 4) covered += Math.abs(alone[p] - background[p]) + Math.abs(alone[p + 1] - background[p + 1]) > 12;
    results.push({ weightError, weightScale, pixelError, covered });
  }
  members.forEach((other) => { other.object.visible = true; });
  const spread = members[0].instance.weights.reduce((s, w, k) => Math.max(s, Math.abs(w - members[1].instance.weights[k])), 0);
  return { results, spread };
}"""


def test_a_crowd_of_32_renders_each_member_as_its_single_rendering(browser, sample_blocks_asset):
    with page_for(browser, SAMPLE_PATH, sample_blocks_asset) as page:
        members = page.evaluate("artprt.showCrowd(32)")
        assert len(members) == 32 and len({m["clip"] for m in members}) == 4
        assert len({round(m["angle"], 6) for m in members}) == 32  # each its own light
        checked = page.evaluate(CROWD_CHECK, 32)
    results = checked["results"]
    scale = max(r["weightScale"] for r in results)
    assert checked["spread"] > 0.05 * scale  # members differ: a crowd that drew member 0 everywhere fails
    for i, r in enumerate(results):
        assert r["weightError"] <= 1e-6 * scale, (i, r)  # the same arithmetic on the same pose and light
        assert r["covered"] > 500, (i, r)  # the member is in view
        assert r["pixelError"] <= 2, (i, r)  # its slot of the shared texture is its own


def test_the_controls_sit_beside_the_view_at_960_px(browser, sample_blocks_asset):
    with served(SAMPLE_PATH, sample_blocks_asset) as url:
        page = browser.new_page(viewport={"width": 960, "height": 540})
        try:
            page.goto(url)
            page.wait_for_function("document.body.dataset.ready", timeout=120_000)
            panel, canvas = (page.evaluate(f"document.querySelector('{s}').getBoundingClientRect().toJSON()")
                             for s in ("#panel", "canvas"))
        finally:
            page.close()
    assert panel["right"] <= canvas["left"] and canvas["right"] <= 960 and canvas["width"] >= 700, (panel, canvas)


# -- after README's install --------------------------------------------------------------


def test_a_fresh_clone_installed_as_the_readme_says_serves_a_page_that_renders(browser, sample_blocks_asset,
                                                                              tmp_path):
    """The repository's files (tracked and new, as a clone has them; no node_modules)
    installed with README's command into a new virtual environment, then ``artprt web``
    with nothing cached: it fetches the pinned three.js itself and the page renders.
    Minutes: the install is the user's whole ``pip install .``."""
    import re

    root = three_js.package_root().parent
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    install = re.search(r'python3 -m venv \.venv && \. \.venv/bin/activate && pip install "(\.(\[[a-z,]+\])?)"(?= )',
                        (root / "README.md").read_text())
    assert install, "README's install command changed: update this test"
    clone = tmp_path / "clone"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=root, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for name in filter(None, files):
        if (root / name).is_file():
            (clone / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / name, clone / name)
    assert not (clone / "artprt-three" / "node_modules").exists()
    environment = {key: value for key, value in os.environ.items() if not key.startswith(("VIRTUAL_ENV", "PYTHON"))}
    environment["ARTPRT_CACHE"] = str(tmp_path / "cache")  # a user with nothing cached
    subprocess.run([sys.executable, "-m", "venv", ".venv"], cwd=clone, check=True, timeout=300)
    result = subprocess.run([".venv/bin/pip", "install", "-q", install.group(1)], cwd=clone, env=environment, capture_output=True,
                            text=True, timeout=1200)
    assert result.returncode == 0, result.stderr[-2000:]
    command = [clone / ".venv/bin/artprt", "web", SAMPLE_PATH, sample_blocks_asset, "--port", "0", "--no-browser"]
    process = subprocess.Popen(list(map(str, command)), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=environment)
    try:
        line = process.stdout.readline()
        if not line.startswith("serving "):
            _, errors = process.communicate(timeout=30)
            if "cannot fetch three.js" in errors and not _required():
                pytest.skip(f"the npm registry is out of reach: {errors.strip()}")
            pytest.fail(f"artprt web did not start: {errors}")
        url = line.split(" at ", 1)[1].split()[0]
        served_package = json.loads(fetch(url + "artprt-three/package.json")[1])
        assert served_package["version"] == json.loads((root / "artprt-three/package.json").read_text())["version"]
        page = browser.new_page(viewport={"width": SIZE[0], "height": SIZE[1]})
        try:
            page.goto(url)
            page.wait_for_function("document.body.dataset.ready", timeout=120_000)
            assert page.evaluate("document.body.dataset.ready") == "true", page.evaluate("window.artprtError")
            covered = page.evaluate("""() => { artprt.pose('wave', 0.4); artprt.setSize(240, 180);
                const gl = artprt.renderer.getContext(), pixels = new Uint8Array(240 * 180 * 4);
                artprt.renderer.render(artprt.scene, artprt.camera);
                gl.readPixels(0, 0, 240, 180, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
                let n = 0;
                for (let p = 0; p < pixels.length; p += 4) n += Math.abs(pixels[p] - 20) + Math.abs(pixels[p + 2] - 26) > 12;
                return n; }""")
        finally:
            page.close()
    finally:
        process.send_signal(signal.SIGTERM)
        _, errors = process.communicate(timeout=30)
    assert covered > 1000  # the character is drawn, not just the background
    assert "fetching three.js" in errors and "Traceback" not in errors
    assert (tmp_path / "cache" / "web").is_dir()


# -- fetching the pinned three.js ---------------------------------------------------------


def _tarball(folder, version, body=b"export const REVISION = 'test';\n"):
    """An npm-style tarball (package/...) of a stand-in three.js, and its npm integrity."""
    import hashlib
    import tarfile

    source = folder / "source" / "package"
    (source / "build").mkdir(parents=True)
    (source / "package.json").write_text(json.dumps({"name": "three", "version": version}))
    (source / "build" / "three.module.js").write_bytes(body)
    path = folder / "registry" / "three" / "-" / f"three-{version}.tgz"
    path.parent.mkdir(parents=True)
    with tarfile.open(path, "w:gz") as tar:
        tar.add(source, arcname="package")
    return path, "sha512-" + base64.b64encode(hashlib.sha512(path.read_bytes()).digest()).decode()


def test_three_js_is_fetched_checked_and_unpacked_once(tmp_path, monkeypatch):
    version = "0.0.1-test"
    _, integrity = _tarball(tmp_path, version)
    target = tmp_path / "cache" / f"three-{version}"
    notes = []
    with static_site(tmp_path / "registry") as registry:
        monkeypatch.setenv("npm_config_registry", registry)
        with pytest.raises(three_js.ThreeError, match="the tarball's sha512 is not the lock file's"):
            three_js.fetch(version, "sha512-" + "A" * 86 + "==", target, notes.append)
        assert not target.exists() and list(target.parent.iterdir()) == []  # nothing half there
        three_js.fetch(version, integrity, target, notes.append)
    assert three_js._is_three(target, version) and (target / "build" / "three.module.js").read_text().startswith("export")
    assert notes[0].startswith(f"fetching three.js {version}") and registry in notes[0]


def test_three_js_out_of_reach_is_one_line_saying_what_to_do(tmp_path, monkeypatch):
    monkeypatch.setenv("npm_config_registry", "http://127.0.0.1:9/")  # the discard port: nothing listens
    with pytest.raises(three_js.ThreeError) as refused:
        three_js.fetch("0.187.0", "sha512-x", tmp_path / "three-0.187.0", lambda text: None)
    message = str(refused.value)
    assert "cannot fetch three.js 0.187.0" in message and "connect once, or run npm ci in" in message
    assert "\n" not in message and not (tmp_path / "three-0.187.0").exists()


def test_a_cache_that_cannot_be_written_is_one_line(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("ARTPRT_CACHE", str(blocked))
    monkeypatch.setattr(three_js, "package_root", lambda: tmp_path / "package")  # no node_modules beside it
    (tmp_path / "package").mkdir()
    (tmp_path / "package" / "package-lock.json").write_text(json.dumps(
        {"packages": {"node_modules/three": {"version": "0.187.0", "integrity": "sha512-x"}}}))
    with pytest.raises(three_js.ThreeError, match="cannot unpack three.js into the cache .*set ARTPRT_CACHE"):
        three_js.three_root(lambda text: None)
