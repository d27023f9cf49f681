"""Animation clips sampled by the glTF 2.0 rules, vectorized over channels.

All channels of one target path (translation, rotation, scale) live in flat key arrays,
so one ``searchsorted`` finds the key interval of every channel at once: each channel's
times are shifted into a range of their own, which keeps the concatenation sorted.
Interpolation is STEP, LINEAR (rotations by slerp) or CUBICSPLINE (Hermite, tangents
scaled by the key interval, rotations renormalized). Time is clamped to each channel's
keys, so a clip holds its first and last values outside its keys; :func:`wrap_times`
first maps a time onto the clip as a player wants it (clamp, loop, ping-pong), one
mode per instance.
"""

from dataclasses import dataclass

import numpy as np

from ..format.codec import clip_arrays
from .frozen import Frozen
from .transforms import quat_normalize, quat_slerp

STEP, LINEAR, CUBICSPLINE = 0, 1, 2
INTERPOLATIONS = {"STEP": STEP, "LINEAR": LINEAR, "CUBICSPLINE": CUBICSPLINE}
PATHS = ("translation", "rotation", "scale")
WRAP_MODES = {"clamp": 0, "loop": 1, "ping-pong": 2}  # what a time past a clip's end means
_CLAMP, _LOOP, _PING_PONG = WRAP_MODES.values()


def wrap_times(times, durations, modes, out=None):
    """Times ``(I,)`` in clips of ``durations`` ``(I,)`` mapped by wrap ``modes`` (a
    ``WRAP_MODES`` value, or one per time): clamp keeps t (sampling holds the first and
    last keys), loop takes t mod d, so t = d is the first pose again, and ping-pong runs
    forwards then backwards, d − |(t mod 2d) − d|. A clip of duration 0 is one pose."""
    out = np.empty(np.shape(times)) if out is None else out
    modes = np.broadcast_to(modes, np.shape(times))
    period = np.where(modes == _PING_PONG, 2.0 * durations, durations)
    phase = np.mod(times, np.where(period > 0.0, period, 1.0))
    bounced = durations - np.abs(phase - durations)
    np.copyto(out, np.where(modes == _LOOP, phase, np.where(modes == _PING_PONG, bounced, times)))
    out[(modes != _CLAMP) & (period <= 0.0)] = 0.0
    return out


@dataclass
class Channel(Frozen):
    """One animated property of one node, as read from a file.

    ``values`` is ``(K, D)``; for CUBICSPLINE ``in_tangents`` and ``out_tangents`` are
    ``(K, D)`` too, otherwise None.
    """

    node: int
    path: str
    interpolation: int
    times: np.ndarray
    values: np.ndarray
    in_tangents: np.ndarray = None
    out_tangents: np.ndarray = None


class ChannelGroup(Frozen):
    """The channels of one path of one clip, packed into flat arrays."""

    def __init__(self, path, channels):
        self.path = path
        self.nodes = np.array([c.node for c in channels], dtype=np.int64)
        self.interpolation = np.array([c.interpolation for c in channels], dtype=np.int64)
        counts = np.array([len(c.times) for c in channels], dtype=np.int64)
        self.first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.last = self.first + counts - 1
        self.times = np.concatenate([c.times for c in channels]).astype(np.float64)
        self.values = np.concatenate([c.values for c in channels]).astype(np.float64)
        zeros = [np.zeros_like(c.values) for c in channels]
        self.in_tangents = np.concatenate(
            [z if c.in_tangents is None else c.in_tangents for c, z in zip(channels, zeros)]
        ).astype(np.float64)
        self.out_tangents = np.concatenate(
            [z if c.out_tangents is None else c.out_tangents for c, z in zip(channels, zeros)]
        ).astype(np.float64)
        self.start_time = self.times[self.first]
        self.end_time = self.times[self.last]
        span = float(self.times.max() - self.times.min()) + 1.0
        self.shift = np.arange(len(channels), dtype=np.float64) * span
        self.shifted_times = self.times + np.repeat(self.shift, counts)
        self.is_step = self.interpolation == STEP
        self.is_cubic = self.interpolation == CUBICSPLINE
        self.any_cubic = bool(self.is_cubic.any())

        self._all = np.arange(len(channels))

    def sample(self, times):
        """Values ``(M, C, D)`` of every channel at each of ``times`` ``(M,)``."""
        count = len(self._all)
        return self.sample_at(np.repeat(times, count), np.tile(self._all, len(times))).reshape(len(times), count, -1)

    def sample_at(self, times, channels):
        """Values ``(M, D)`` of channel ``channels[m]`` at ``times[m]``, for any pairs."""
        first, last = self.first[channels], self.last[channels]
        local_t = np.clip(times, self.start_time[channels], self.end_time[channels])
        k0 = np.searchsorted(self.shifted_times, local_t + self.shift[channels], side="right") - 1
        k0 = np.clip(k0, first, np.maximum(last - 1, first))
        k1 = np.minimum(k0 + 1, last)
        t0, t1 = self.times[k0], self.times[k1]
        dt = t1 - t0
        alpha = np.divide(local_t - t0, dt, out=np.zeros_like(dt), where=dt > 0)
        step = self.is_step[channels]
        alpha[step] = np.floor(alpha[step])
        v0, v1 = self.values[k0], self.values[k1]
        if self.path == "rotation":
            result = quat_slerp(v0, v1, alpha)
        else:
            result = v0 + (v1 - v0) * alpha[..., None]
        if self.any_cubic:
            cubic = self.is_cubic[channels]
            span = dt[cubic, None]
            result[cubic] = _hermite(v0[cubic], self.out_tangents[k0[cubic]] * span,
                                     v1[cubic], self.in_tangents[k1[cubic]] * span, alpha[cubic])
            if self.path == "rotation":
                result[cubic] = quat_normalize(result[cubic])
        return result


def _hermite(p0, m0, p1, m1, s):
    s = s[..., None]
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0
        + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
    )


class Clip(Frozen):
    """A named animation over a skeleton: ``sample(t, out=pose)``.

    Nodes no channel targets keep their rest transform, so a clip can be sampled into
    any pose buffer, whatever was there before.
    """

    def __init__(self, name, channels, rest):
        self.name = name
        self.rest = rest
        self.channels = list(channels)
        self.groups = []
        for path in PATHS:
            chosen = [c for c in channels if c.path == path]
            if chosen:
                self.groups.append(ChannelGroup(path, chosen))
        self.duration = max((float(g.end_time.max()) for g in self.groups), default=0.0)

    def sample(self, t, out=None, wrap="clamp"):
        """The pose at time ``t`` seconds: past the clip's end held (``wrap="clamp"``),
        looped (``"loop"``) or played backwards (``"ping-pong"``), see :func:`wrap_times`."""
        if wrap not in WRAP_MODES:
            raise ValueError(f"wrap: must be one of {', '.join(WRAP_MODES)}, got {wrap!r}")
        out = self.rest.copy() if out is None else out
        out.assign(self.rest)
        times = wrap_times(np.array([float(t)]), np.array([self.duration]), WRAP_MODES[wrap])
        for group in self.groups:
            getattr(out, group.path)[group.nodes] = group.sample(times)[0]
        return out

    def __repr__(self):
        return f"Clip({self.name!r}, duration={self.duration:.3f}s)"


class ClipSet(Frozen):
    """A character's clips, sampled together: each path's channels of every clip in one
    :class:`ChannelGroup`, so that a crowd whose instances play different clips at
    different times costs the same few numpy calls per frame whatever the clips."""

    def __init__(self, clips, rest):
        self.clips, self.rest = list(clips), rest
        self.durations = np.array([clip.duration for clip in self.clips], dtype=np.float64)
        self._index = {id(clip): i for i, clip in enumerate(self.clips)}
        self.groups, self._first, self._counts = [], [], []
        for path in PATHS:
            per_clip = [[c for c in clip.channels if c.path == path] for clip in self.clips]
            counts = np.array([len(channels) for channels in per_clip], dtype=np.intp)
            flat = [c for channels in per_clip for c in channels]
            self.groups.append(ChannelGroup(path, flat) if flat else None)
            self._counts.append(counts)
            self._first.append(np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp))

    def find(self, clip):
        """The index of one of these clips, or None for any other."""
        return self._index.get(id(clip))

    def clip_index(self, clip):
        """The index of one of these clips (a ValueError for any other)."""
        index = self.find(clip)
        if index is None:
            raise ValueError(f"clip {getattr(clip, 'name', clip)!r} is not one of this character's clips")
        return index

    def plan(self, clip_ids):
        """Per path, the (instance, channel, node) rows that instances playing clips
        ``clip_ids`` ``(N,)`` sample: worked out once for a crowd's clips, reused every frame."""
        plans = []
        for group, first, counts in zip(self.groups, self._first, self._counts):
            taken = counts[clip_ids]
            instances = np.repeat(np.arange(len(clip_ids)), taken)
            starts = np.concatenate([[0], np.cumsum(taken)[:-1]]).astype(np.intp)
            channels = first[clip_ids][instances] + np.arange(len(instances)) - starts[instances]
            plans.append(None if group is None or not len(instances) else
                         (instances, channels, group.nodes[channels]))
        return plans

    def sample(self, plan, times, poses):
        """Stacked ``poses`` of the instances of ``plan`` at their ``times`` ``(N,)``;
        nodes no channel of an instance's clip targets keep their rest transform."""
        for path in PATHS:
            getattr(poses, path)[...] = getattr(self.rest, path)
        for path, group, rows in zip(PATHS, self.groups, plan):
            if rows is not None:
                instances, channels, nodes = rows
                getattr(poses, path)[instances, nodes] = group.sample_at(times[instances], channels)
        return poses


def clips_from_tensors(tensors, metadata, rest):
    """The clips an asset stores (``clips/`` tensors, named by the metadata's animation
    list; a listed clip whose tensors were left out is not one)."""
    clips = []
    for index, entry in enumerate(metadata.get("animation", [])):
        paths = clip_arrays(tensors, index)
        if paths:
            clips.append(Clip(entry["name"], [channel for path, arrays in paths.items()
                                              for channel in _channels(path, arrays)], rest))
    return clips


def _channels(path, arrays):
    """The channels of one path's flat key arrays (``codec.clip_arrays``)."""
    offsets, tangents = arrays["key_offsets"], "in_tangents" in arrays
    for c, (node, kind) in enumerate(zip(arrays["nodes"], arrays["interpolation"])):
        keys = slice(int(offsets[c]), int(offsets[c + 1]))
        cubic = tangents and kind == CUBICSPLINE
        yield Channel(int(node), path, int(kind), arrays["times"][keys], arrays["values"][keys],
                      arrays["in_tangents"][keys] if cubic else None,
                      arrays["out_tangents"][keys] if cubic else None)
