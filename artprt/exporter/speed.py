"""CPU time of a runtime frame against skinning alone (EVALUATION.md, speed).

Shared by ``artprt evaluate`` and the runtime benchmarks (``runtime.py``, ``crowd.py``,
``frame_stages.py``), so that they time frames alike: a frame (sample the pose, skin, evaluate transfer, shade:
``Character.evaluate`` on one instance) over the frames of the character's longest clip
under a turning sky, and skinning (sample, joint matrices and skin) in the same run.
"""

import time

import numpy as np

from ..runtime.lighting import Lighting


def timings(step, count, warmup=50, first=0):
    """Seconds of ``step(k)`` for ``count`` frames after ``warmup``, k counting from ``first``,
    in the caller's environment: the runtime's stages set their own BLAS threads
    (``runtime/threads.py``), as they do in an engine, so nothing is set here."""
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


def turning_skies(order, instances, count=64):
    """``(count, instances, n², 3)``: at step k, each instance's own turn of the sky (instance
    i is i steps ahead), a light per instance that moves every frame."""
    turning = np.stack([light.coefficients for light in turning_sky(order, count)])
    return turning[(np.arange(count)[:, None] + np.arange(instances)) % count]


def median_ms(seconds):
    """``{name: median milliseconds}`` of :func:`alternating_timings`' seconds."""
    return {name: 1e3 * float(np.median(s)) for name, s in seconds.items()}


def alternating_timings(steps, frames, rounds=10, warmup=50, rewarm=5):
    """Seconds ``{name: (frames,)}`` of each ``steps[name](k)``, the steps taking turns in
    ``rounds`` runs of frames/rounds each (``warmup`` frames before the first run,
    ``rewarm`` before each later one), so that a machine whose speed drifts over seconds
    slows them alike and their ratios hold; each run keeps its own cache behaviour, as a
    run of frames in an engine would. Together the runs measure k = warmup … warmup +
    frames − 1 once each, so ``steps`` must accept k up to that."""
    rounds = max(min(rounds, frames), 1)
    run = max(frames // rounds, 1)
    seconds = {name: [timings(step, run, warmup=warmup)] for name, step in steps.items()}
    for first in range(warmup - rewarm + run, warmup - rewarm + run * rounds, run):  # warmed on the rewarm before
        for name, step in steps.items():
            seconds[name].append(timings(step, run, warmup=rewarm, first=first))
    return {name: np.concatenate(measured) for name, measured in seconds.items()}


def frame_timings(character, frames=500, rounds=10):
    """Median and 99th-percentile milliseconds of a frame and of skinning on one
    instance, and their ratio, taking turns (:func:`alternating_timings`)."""
    clip = max(character.clips.values(), key=lambda c: c.duration)
    times = np.linspace(0.0, clip.duration, frames + 50)
    lights = turning_sky(character.sh_order)
    shaded, skinned = character.new_instances(), character.new_instances()

    def full(k):
        clip.sample(times[k], out=shaded.poses[0])
        character.evaluate(shaded, lights[k % len(lights)])

    def skinning(k):
        clip.sample(times[k], out=skinned.poses[0])
        skin_only(k)

    def skin_only(k):
        character.joint_matrices(skinned)
        character.skin(skinned)

    seconds = alternating_timings({"frame": full, "skinning": skinning, "skin_only": skin_only}, frames, rounds)
    frame_s, skin_s, skin_only_s = seconds["frame"], seconds["skinning"], seconds["skin_only"]
    return {
        "clip": clip.name, "frames": len(frame_s),
        "frame_ms_median": 1e3 * float(np.median(frame_s)), "frame_ms_p99": 1e3 * float(np.percentile(frame_s, 99)),
        "skinning_ms_median": 1e3 * float(np.median(skin_s)),
        "skinning_ms_p99": 1e3 * float(np.percentile(skin_s, 99)),
        "skin_only_ms_median": 1e3 * float(np.median(skin_only_s)),
        "ratio": float(np.median(frame_s) / np.median(skin_s)),
        "ratio_to_skin_only": float(np.median(frame_s) / np.median(skin_only_s)),
    }
