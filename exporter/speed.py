"""CPU time of a runtime frame against skinning alone (EVALUATION.md, speed).

Shared by ``benchmarks/runtime.py`` and ``artprt evaluate``, so that both report the
same figure: a frame (sample the pose, skin, evaluate transfer, shade:
``Character.evaluate``) over the frames of the character's longest clip under a turning
sky, and skinning (sample and skin) in the same run.
"""

import time

import numpy as np

from ..runtime.lighting import Lighting


def timings(step, count, warmup=50, first=0):
    """Seconds of ``step(k)`` for ``count`` frames after ``warmup``, k counting from ``first``."""
    seconds = []
    for k in range(first, first + warmup + count):
        start = time.perf_counter()
        step(k)
        seconds.append(time.perf_counter() - start)
    return np.array(seconds[warmup:])


def turning_sky(order, count=64):
    """The ``sky`` preset turned about +y in ``count`` steps: a light that moves every frame."""
    sky = Lighting.preset("sky", order=order)
    return [sky.rotated_about_y(a) for a in np.linspace(0, 2 * np.pi, count, endpoint=False)]


def frame_timings(character, frames=500, rounds=10):
    """Median and 99th-percentile milliseconds of a frame and of skinning, and their ratio.

    The three measurements take turns in ``rounds`` runs of frames/rounds each (50
    warm-up frames before the first, 5 before each later one), so that a machine whose
    speed drifts over seconds slows them alike and the ratio holds; each run keeps its
    own cache behaviour, as a run of frames in an engine would. Together the runs
    measure the clip times 50 … frames + 49 once each.
    """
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

    def skin_only(k):
        character.rig.pose(pose, positions, normals)

    steps = (full, skinning, skin_only)
    run = max(frames // rounds, 1)
    seconds = [[timings(step, run, warmup=50)] for step in steps]
    for first in range(45 + run, 45 + run * rounds, run):  # each run warms up on the 5 times before it
        for step, measured in zip(steps, seconds):
            measured.append(timings(step, run, warmup=5, first=first))
    frame_s, skin_s, skin_only_s = (np.concatenate(measured) for measured in seconds)
    return {
        "clip": clip.name, "frames": len(frame_s),
        "frame_ms_median": 1e3 * float(np.median(frame_s)), "frame_ms_p99": 1e3 * float(np.percentile(frame_s, 99)),
        "skinning_ms_median": 1e3 * float(np.median(skin_s)),
        "skinning_ms_p99": 1e3 * float(np.percentile(skin_s, 99)),
        "skin_only_ms_median": 1e3 * float(np.median(skin_only_s)),
        "ratio": float(np.median(frame_s) / np.median(skin_s)),
        "ratio_to_skin_only": float(np.median(frame_s) / np.median(skin_only_s)),
    }
