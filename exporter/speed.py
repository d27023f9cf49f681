"""CPU time of a runtime frame against skinning alone (EVALUATION.md, speed).

Shared by ``benchmarks/runtime.py`` and ``artprt evaluate``, so that both report the
same figure: a frame (sample the pose, skin, evaluate transfer, shade:
``Character.evaluate``) over the frames of the character's longest clip under a turning
sky, and skinning (sample and skin) in the same run.
"""

import time

import numpy as np

from ..runtime.lighting import Lighting


def timings(step, count, warmup=50):
    """Seconds of ``step(k)`` for ``count`` frames after ``warmup``."""
    seconds = []
    for k in range(warmup + count):
        start = time.perf_counter()
        step(k)
        seconds.append(time.perf_counter() - start)
    return np.array(seconds[warmup:])


def turning_sky(order, count=64):
    """The ``sky`` preset turned about +y in ``count`` steps: a light that moves every frame."""
    sky = Lighting.preset("sky", order=order)
    return [sky.rotated_about_y(a) for a in np.linspace(0, 2 * np.pi, count, endpoint=False)]


def frame_timings(character, frames=500):
    """Median and 99th-percentile milliseconds of a frame and of skinning, and their ratio."""
    clip = max(character.clips.values(), key=lambda c: c.duration)
    times = np.linspace(0.0, clip.duration, frames + 50)
    lights = turning_sky(character.sh_order)
    pose, frame = character.rest_pose(), character.new_frame()
    positions, normals = character.rig.empty_vertices(), character.rig.empty_vertices()

    def full(k):
        clip.sample(times[k], out=pose)
        character.evaluate(pose, lights[k % len(lights)], out=frame)

    def skinning(k):
        clip.sample(times[k], out=pose)
        character.rig.pose(pose, positions, normals)

    frame_s, skin_s = timings(full, frames), timings(skinning, frames)
    skin_only_s = timings(lambda k: character.rig.pose(pose, positions, normals), frames)
    return {
        "clip": clip.name, "frames": frames,
        "frame_ms_median": 1e3 * float(np.median(frame_s)), "frame_ms_p99": 1e3 * float(np.percentile(frame_s, 99)),
        "skinning_ms_median": 1e3 * float(np.median(skin_s)),
        "skinning_ms_p99": 1e3 * float(np.percentile(skin_s, 99)),
        "skin_only_ms_median": 1e3 * float(np.median(skin_only_s)),
        "ratio": float(np.median(frame_s) / np.median(skin_s)),
        "ratio_to_skin_only": float(np.median(frame_s) / np.median(skin_only_s)),
    }
