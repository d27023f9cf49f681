"""The web sample's frame time in headless Chromium (WebGL on SwiftShader, the CPU), and
artprt-three's JS cost per instance in crowds of N = 1, 8 and 32.

    python benchmarks/web_frame.py [--glb FILE.glb --asset ASSET.prt] [--frames 500] [--crowd-frames 60]
                                   [--size 1280x720] [--cache DIR]

With no files, exports RobotExpressive with the default 1 MB model at a quick 64-ray,
10 fps training bake (as ``benchmarks/runtime.py``: speed depends on the model's
sizes, not its accuracy). Serves the page (``artprt web``'s server), plays the first
clip, and times frames back to back with ``window.artprt.benchmark``: each frame is the
mixer's update, the artprt CPU work (pose features, lights into the joint frames, block
weights, their upload into a texture), three.js's draw, and one pixel read back (which
waits for the draw; Chromium's ``gl.finish()`` does not). The same frames with
unshadowed shading (the same shader, no transfer sum, no CPU work) run in alternating
rounds after a warm-up. Then crowds (``PRTCrowd``: one program, one weights texture
uploaded once per frame) of N clones, each with its own clip, phase and light: per frame
the N mixers' updates, ``crowd.update()`` (every member's pose read, features, joint
lights and block weights into the shared texture) and the draw. The JS cost per
instance is the median of the members' updates, each timed alone; the whole update's
median over N is reported beside it, and is higher on a loaded machine (a 40 ms
stretch of work is preempted and collected where a 0.4 ms one is not). Reports medians and 99th percentiles in
ms, one JSON object per result, and writes benchmarks/results/web_frame.json.
SwiftShader draws on the same two cores that run the page, so the absolute numbers say
little about a GPU: the ratio and the CPU part do.
"""

import argparse
import json
import shutil
import tempfile
import threading
from pathlib import Path

import numpy as np

from common import SHARED, context, write_results  # benchmarks/ is on sys.path

FLAGS = ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-quic", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader"]
ROUNDS = 5
WARM_UP = 60
CROWDS = (1, 8, 32)


def measure(source, asset, frames, crowd_frames, size):
    from playwright.sync_api import sync_playwright

    from artprt.samples.three_js import three_root
    from artprt.samples.web_server import make_server

    server = make_server(source, asset, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=shutil.which("chromium"), args=FLAGS, headless=True)
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(server.url)
            page.wait_for_function("document.body.dataset.ready", timeout=300_000)
            if page.evaluate("document.body.dataset.ready") != "true":
                raise SystemExit(f"the page failed: {page.evaluate('window.artprtError')}")
            renderer = page.evaluate("""() => { const gl = artprt.renderer.getContext();
                const info = gl.getExtension('WEBGL_debug_renderer_info');
                return info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER); }""")
            shape = page.evaluate("artprt.state().shape")
            times = {"artprt": [], "unshadowed": []}
            cpu = []
            for mode in times:
                page.evaluate(f"artprt.benchmark({WARM_UP}, {json.dumps(mode)})")
            for _ in range(ROUNDS):  # alternating rounds: the machine's drift falls on both
                for mode in times:
                    result = page.evaluate(f"artprt.benchmark({max(frames // ROUNDS, 1)}, {json.dumps(mode)})")
                    times[mode] += result["total"]
                    if mode == "artprt":
                        cpu += result["cpu"]
            crowds = {count: {"cpu": [], "each": [], "animation": [], "total": []} for count in CROWDS}
            for count in CROWDS:
                page.evaluate(f"artprt.crowdBenchmark({count}, {WARM_UP // 4})")
            for _ in range(ROUNDS):  # alternating rounds again
                for count in CROWDS:
                    result = page.evaluate(f"artprt.crowdBenchmark({count}, {max(crowd_frames // ROUNDS, 1)})")
                    for key, values in crowds[count].items():
                        values += result[key]
            version = browser.version
            browser.close()
    finally:
        server.shutdown()
        server.server_close()
    three = json.loads((three_root() / "package.json").read_text())["version"]

    def stats(values):
        return float(np.median(values)), float(np.percentile(values, 99))

    (frame, frame99), (plain, plain99), (work, work99) = stats(times["artprt"]), stats(times["unshadowed"]), stats(cpu)
    about = {"asset": Path(asset).name, "size": list(size), "blocks": shape[0], "vertex_components": shape[2],
             "webgl_renderer": renderer, "browser": f"Chromium {version}", "three": three}
    single = {"name": "web_frame", **about, "frames": len(times["artprt"]),
              "frame_ms": frame, "frame_p99_ms": frame99, "fps": 1000.0 / frame,
              "unshadowed_frame_ms": plain, "unshadowed_frame_p99_ms": plain99, "frame_ratio": frame / plain,
              "artprt_cpu_ms": work, "artprt_cpu_p99_ms": work99}
    results = [single]
    for count, result in crowds.items():
        (update, update99), (each, each99), (animation, _), (total, total99) = (
            stats(result[k]) for k in ("cpu", "each", "animation", "total"))
        results.append({"name": "web_frame_crowd", **about, "instances": count, "frames": len(result["total"]),
                        "artprt_cpu_per_instance_ms": each, "artprt_cpu_per_instance_p99_ms": each99,
                        "artprt_cpu_ms": update, "artprt_cpu_p99_ms": update99, "artprt_cpu_ms_over_n": update / count,
                        "mixer_per_instance_ms": animation / count, "frame_ms": total, "frame_p99_ms": total99})
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--glb", type=Path, help="the glTF (default: ../shared/assets/RobotExpressive.glb)")
    parser.add_argument("--asset", type=Path, help="its .prt (default: exported here)")
    parser.add_argument("--frames", type=int, default=500, help="timed frames per mode (default 500)")
    parser.add_argument("--crowd-frames", type=int, default=60, help="timed frames per crowd size (default 60)")
    parser.add_argument("--size", default="1280x720", help="the page's size (default 1280x720)")
    parser.add_argument("--cache", type=Path, help="bake cache for the default export (default: the user's)")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.lower().split("x"))
    source = args.glb or SHARED / "RobotExpressive.glb"
    with tempfile.TemporaryDirectory() as folder:
        asset = args.asset
        if asset is None:
            from artprt.exporter.bake_cache import BakeCache, default_cache_folder
            from artprt.exporter.export import ExportOptions, export

            asset = Path(folder) / f"{source.stem}.prt"
            export(source, asset, ExportOptions(rays=64, fps=10.0), jobs=2,
                   cache=BakeCache(args.cache or default_cache_folder()))
        results = [{**result, **context()} for result in measure(source, asset, args.frames, args.crowd_frames, size)]
    for result in results:
        print(json.dumps(result), flush=True)
    write_results("web_frame", results)


if __name__ == "__main__":
    main()
