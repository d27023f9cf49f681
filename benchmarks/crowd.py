"""Crowds: N instances of one character per frame, on the CPU path and the GPU path.

    python benchmarks/crowd.py [ASSET.prt ...] [--counts 1 8 32 128] [--frames 100] [--budget-mb X ...] [--cache DIR]

With no assets, exports RobotExpressive and BrainStem as ``benchmarks/runtime.py`` does
(the default 1 MB model, or each ``--budget-mb``). For each asset and each instance count N, every instance on its
own clip (the asset's clips in turn) at its own phase, under its own turn of the ``sky``
preset, placed on a grid (``preview.camera.crowd_layout``):

- CPU path: ``frame`` (sample the poses, ``Character.evaluate``: skin and shade every
  instance) against ``skinning`` (sample, joint matrices, skin), medians over frames
  taken in alternating rounds (``exporter/speed.py``), and their ratio;
- GPU path: ``gpu_cpu`` (sample, ``evaluate_weights`` and the upload of palettes and
  block weights: all the CPU does per frame, timed on its own, since llvmpipe's drawing
  runs on the same cores and would evict its caches) in ms and per instance, and
  frames per second at 1280×720 of the whole frame (CPU work, one instanced draw per
  material, and ``glFinish``, no read-back), with the GL renderer's name;
- threads: every figure above in the environment the script was started in (nothing
  set: the runtime's own policy, ``runtime/threads.py``), and in the same alternating
  rounds the CPU ratio and ``gpu_cpu`` with the policy off and BLAS on one thread (the
  ``one_thread`` figures, as the benchmarks set it before the runtime did) and with the
  policy off in the default environment (``no_policy``); ``environment`` records the
  variables that set threads and the BLAS numpy loaded;
- memory: bytes per instance that a crowd holds after a frame (tracemalloc, every
  Python allocation, numpy's included) on each path, against the bytes per instance
  the GPU path uploads each frame (float32 palettes and padded block weights, and with a
  capsule prior the posed capsules and the world light) and the pose's own bytes;
- draw: the same instanced draw with PRT shading against unshadowed SH shading of the
  skinned normal (the shader without transfer), each ended by ``glFinish``, in
  alternating rounds, and their ratio. Each draw uploads what it shades with first, so
  PRT's includes the block weights (hundreds of KB against a few for the sky): the
  ratio leans against PRT.

Fewer frames are drawn for large N (at least 4), so a run takes minutes. Prints one
JSON object per asset and count and writes benchmarks/results/crowd.json.
"""

import argparse
import json
import os
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np
from threadpoolctl import ThreadpoolController

from common import context, speed_assets, write_results  # benchmarks/ is on sys.path

from artprt.exporter.bake_cache import BakeCache, default_cache_folder
from artprt.exporter.speed import alternating_timings, median_ms, turning_skies
from artprt.runtime import Character, set_blas_threads
from artprt.runtime.render import Renderer, create_context
from artprt.runtime.threads import blas_libraries, blas_threads
from artprt.preview.camera import Camera, crowd_layout

SIZE = (1280, 720)
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
BLAS = ThreadpoolController().select(user_api="blas").lib_controllers  # made once: entering a limit per frame costs


def one_thread(step):
    """``step`` as the benchmarks ran it before the runtime had a policy: the runtime's
    policy off and BLAS on one thread, set and restored around each call (a microsecond)."""
    def run(k):
        policy, counts = set_blas_threads(None), [library.get_num_threads() for library in BLAS]
        for library in BLAS:
            library.set_num_threads(1)
        try:
            step(k)
        finally:
            for library, count in zip(BLAS, counts):
                library.set_num_threads(count)
            set_blas_threads(policy)
    return run


def no_policy(step):
    """``step`` with the runtime's policy off, in the default environment."""
    def run(k):
        policy = set_blas_threads(None)
        try:
            step(k)
        finally:
            set_blas_threads(policy)
    return run


def environment():
    """The variables that set threads (None: unset), the BLAS numpy loaded and its
    default thread count, and the runtime's policy."""
    return {"variables": {name: os.environ.get(name) for name in THREAD_VARIABLES},
            "blas": [{key: info.get(key) for key in ("internal_api", "version", "num_threads", "threading_layer")}
                     for info in blas_libraries()],
            "runtime_blas_threads": blas_threads()}


class Crowd:
    """N instances of a character on the crowd layout, with a clip time and a light per frame."""

    def __init__(self, character, count, frames):
        self.character, self.count = character, count
        self.layout = crowd_layout(character, count)
        self.times = np.arange(frames + 50) / 30.0  # the crowd's clock, at 30 fps
        self.lights = turning_skies(character.sh_order, count)

    def new_instances(self):
        return self.layout.new_instances(self.character)

    def sample(self, instances, k):
        self.character.sample(instances, self.layout.clips, self.layout.clip_times(self.times[k]))

    def light(self, k):
        return self.lights[k % len(self.lights)]

    def skin(self, instances, k):
        """What a renderer does without artprt: sample, joint matrices, skin (the ratios' denominator)."""
        self.sample(instances, k)
        self.character.joint_matrices(instances)
        self.character.skin(instances)


def cpu_path(crowd, frames):
    character = crowd.character
    shaded, skinned = crowd.new_instances(), crowd.new_instances()

    def frame(k):
        crowd.sample(shaded, k)
        character.evaluate(shaded, crowd.light(k))

    def skinning(k):
        crowd.skin(skinned, k)

    medians = median_ms(alternating_timings({"frame": frame, "skinning": skinning, "frame_one_thread": one_thread(frame),
                                             "skinning_one_thread": one_thread(skinning)}, frames))
    return {"cpu_frame_ms": medians["frame"], "cpu_skinning_ms": medians["skinning"],
            "cpu_ratio": medians["frame"] / medians["skinning"],
            "cpu_frame_ms_one_thread": medians["frame_one_thread"],
            "cpu_skinning_ms_one_thread": medians["skinning_one_thread"],
            "cpu_ratio_one_thread": medians["frame_one_thread"] / medians["skinning_one_thread"]}


def gpu_path(crowd, frames, draw_frames, ctx):
    character = crowd.character
    instances = crowd.new_instances()
    renderer = Renderer(character, SIZE, ctx=ctx, instances=crowd.count)
    crowd.sample(instances, 0)
    character.joint_matrices(instances)
    character.skin(instances)
    view = Camera.around(instances.positions, SIZE).view_projection(0.0)

    def cpu(k):
        crowd.sample(instances, k)
        character.evaluate_weights(instances, crowd.light(k))
        renderer.show(instances)

    def whole(k):
        cpu(k)
        renderer.draw(view)
        ctx.finish()

    def draw_prt(k):
        renderer.set_weights(instances.weights)
        if instances.posed_capsules is not None:  # and the capsule prior's inputs
            renderer.set_prior(instances.posed_capsules.packed, instances.world_lights)
        renderer.draw(view)
        ctx.finish()

    def draw_unshadowed(k):
        renderer.set_unshadowed(instances.world_lights)
        renderer.draw(view)
        ctx.finish()

    try:  # the CPU's share alone: beside llvmpipe's drawing, which runs on the same cores, it would pay for its cache
        seconds = {**alternating_timings({"cpu": cpu, "cpu_one_thread": one_thread(cpu), "cpu_no_policy": no_policy(cpu)},
                                         frames, warmup=10),
                   **alternating_timings({"whole": whole}, draw_frames, rounds=1, warmup=2)}
        cpu(0)
        draws = alternating_timings({"prt": draw_prt, "unshadowed": draw_unshadowed}, draw_frames, warmup=2, rewarm=1)
    finally:
        renderer.release()
    cpu_ms, one_ms, free_ms, whole_ms = (median_ms(seconds)[name] for name in
                                         ("cpu", "cpu_one_thread", "cpu_no_policy", "whole"))
    prt_ms, unshadowed_ms = (median_ms(draws)[name] for name in ("prt", "unshadowed"))
    return {"gpu_cpu_ms": cpu_ms, "gpu_cpu_ms_per_instance": cpu_ms / crowd.count,
            "gpu_cpu_ms_per_instance_one_thread": one_ms / crowd.count,
            "gpu_cpu_ratio_to_one_thread": cpu_ms / one_ms,
            "gpu_cpu_ms_per_instance_no_policy": free_ms / crowd.count,
            "gpu_fps": 1e3 / whole_ms, "draw_prt_ms": prt_ms,
            "draw_unshadowed_ms": unshadowed_ms, "draw_ratio": prt_ms / unshadowed_ms,
            "gpu_renderer": ctx.info["GL_RENDERER"], "gpu_size": list(SIZE)}


def memory(crowd):
    """Bytes per instance a crowd holds after one frame on each path (tracemalloc, a warm
    crowd first, so that what is made once per process is not counted), the bytes per
    instance the GPU path uploads per frame, and the pose's."""
    character = crowd.character
    held = {}
    for path, frame in (("gpu", character.evaluate_weights), ("cpu", character.evaluate)):
        warm = crowd.new_instances()
        crowd.sample(warm, 0)
        frame(warm, crowd.light(0))
        tracemalloc.start()
        instances = crowd.new_instances()
        crowd.sample(instances, 0)
        frame(instances, crowd.light(0))
        held[path] = tracemalloc.get_traced_memory()[0] / crowd.count
        tracemalloc.stop()
        del instances, warm
    model = character.model
    uploaded = 64 * character.mesh.palette_size + model.block_count * 3 * 16 * -(-model.vertex_components // 4)
    if character.prior is not None:  # posed capsules and the world light
        uploaded += 32 * character.prior.capsule_count + 12 * character.sh_order ** 2
    pose = 10 * 8 * character.skeleton.node_count
    return {"bytes_per_instance_gpu": held["gpu"], "bytes_per_instance_cpu": held["cpu"],
            "uploaded_bytes_per_instance": uploaded, "pose_bytes_per_instance": pose,
            "gpu_bytes_to_uploaded": (held["gpu"] - pose) / uploaded}


def measure(path, count, frames, ctx):
    character = Character.load(path)
    draw_frames = max(4, frames // max(1, count // 2))  # llvmpipe takes seconds to draw a large crowd
    crowd = Crowd(character, count, frames)
    model = character.model
    return {"name": "crowd", "asset": Path(path).name, "instances": count, "frames": frames,
            "draw_frames": draw_frames, "vertices": character.mesh.vertex_count, "blocks": model.block_count,
            "vertex_components": model.vertex_components,
            **cpu_path(crowd, frames), **gpu_path(crowd, frames, draw_frames, ctx), **memory(crowd),
            "environment": environment()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("assets", nargs="*", type=Path)
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 8, 32, 128])
    parser.add_argument("--frames", type=int, default=100, help="frames timed on the CPU path (fewer drawn above N = 4)")
    parser.add_argument("--budget-mb", type=float, nargs="+", default=[None],
                        help="export the default characters at these model budgets (default: the default 1 MB)")
    parser.add_argument("--cache", type=Path, help="bake cache for the default exports (default: the user's)")
    args = parser.parse_args()
    ctx = create_context()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        cache = BakeCache(args.cache or default_cache_folder())
        assets = args.assets or [path for budget in args.budget_mb for path in speed_assets(folder, cache, budget)]
        for path in assets:
            for count in args.counts:
                result = {**measure(path, count, args.frames, ctx), **context()}
                print(json.dumps(result), flush=True)
                results.append(result)
    write_results("crowd", results)


if __name__ == "__main__":
    main()
