"""Where a crowd's instances stand, and a camera that keeps them in view."""

from dataclasses import dataclass

import numpy as np

from ..runtime.render import look_at, perspective
from . import PreviewError

MAX_CROWD = 1024  # instances of a crowd: their buffers are instances × vertices


@dataclass
class CrowdLayout:
    """Where a crowd's instances stand and what they play: ``placements`` ``(N, 4, 4)``,
    each instance's clip, and how many seconds it runs ahead of the crowd's clock."""

    placements: np.ndarray
    clips: list
    offsets: np.ndarray

    @classmethod
    def single(cls, clip):
        """One instance where the file puts it, playing ``clip``."""
        return cls(np.eye(4)[None], [clip], np.zeros(1))

    def clip_times(self, t):
        """Each instance's clip time ``(N,)`` at crowd time ``t`` seconds, every clip
        looping once past its end."""
        durations = np.array([clip.duration for clip in self.clips])
        ahead = t + self.offsets
        return np.where(ahead > durations, np.mod(ahead, np.maximum(durations, 1e-9)), ahead)

    def new_instances(self, character):
        """The crowd's instances, placed."""
        instances = character.new_instances(len(self.clips))
        instances.placements[...] = self.placements
        return instances


def crowd_layout(character, count, clips=None):
    """``count`` instances on a square grid in the ground plane, a little more than one
    character apart, each on ``clips`` (default: all the asset's) in turn at its own
    phase: the crowd of ``artprt play --crowd`` and ``benchmarks/crowd.py``."""
    clips = list(character.clips.values()) if clips is None else list(clips)
    if not clips:
        raise PreviewError(f"{character.name}: has no clips for a crowd to play")
    rest = character.new_instances()
    character.joint_matrices(rest)
    character.skin(rest)
    extent = np.ptp(rest.positions[0], axis=0)
    spacing = 1.3 * max(extent[0], extent[2], 1e-3)
    columns = int(np.ceil(np.sqrt(count)))
    row, column = np.divmod(np.arange(count), columns)
    placements = np.repeat(np.eye(4)[None], count, axis=0)
    placements[:, 0, 3] = (column - (columns - 1) / 2) * spacing
    placements[:, 2, 3] = (row - (row.max() / 2)) * spacing
    chosen = [clips[i % len(clips)] for i in range(count)]
    phases = np.mod(np.arange(count) * 0.6180339887, 1.0)  # golden-ratio steps: no two in step
    return CrowdLayout(placements, chosen, phases * np.array([clip.duration for clip in chosen]))


@dataclass
class Camera:
    """A perspective camera that keeps the whole clip in view, orbiting about +y."""

    target: np.ndarray
    distance: float
    height: float
    projection: np.ndarray

    @classmethod
    def framing(cls, character, layout, times, size, fov_y=np.radians(35.0)):
        """A camera that keeps a :class:`CrowdLayout` in view at up to 16 of ``times``
        (looking down on a crowd of more than one)."""
        instances, points = layout.new_instances(character), []
        for t in times[np.linspace(0, len(times) - 1, min(len(times), 16)).astype(int)]:
            character.sample(instances, layout.clips, layout.clip_times(t))
            character.joint_matrices(instances)
            points.append(character.skin(instances)[0].reshape(-1, 3).copy())
        return cls.around(np.concatenate(points), size, fov_y, np.radians(25.0) if len(layout.clips) > 1 else None)

    @classmethod
    def around(cls, points, size, fov_y=np.radians(35.0), elevation=None):
        """A camera that keeps every one of the scene-space ``points`` ``(…, 3)`` in view,
        from a little above them, or looking down by ``elevation`` (radians) on a crowd."""
        points = np.asarray(points).reshape(-1, 3)
        low, high = points.min(axis=0), points.max(axis=0)
        target, radius = (low + high) / 2, max(np.linalg.norm(high - low) / 2, 1e-6)
        across = max(np.hypot(high[0] - low[0], high[2] - low[2]) / 2, 1e-6)  # any turn about +y
        up = max((high[1] - low[1]) / 2, 1e-6)
        aspect = size[0] / size[1]
        tan_y = np.tan(fov_y / 2)
        if elevation is None:  # in view at any turn about +y
            distance = across + 1.1 * max(across / (tan_y * aspect), up / tan_y)
            height = 0.15 * radius
        else:  # from the front, the ground's depth seen foreshortened
            width, depth = (high[0] - low[0]) / 2, (high[2] - low[2]) / 2
            seen_up = up * np.cos(elevation) + depth * np.sin(elevation)
            distance = depth + 1.1 * max(width / (tan_y * aspect), seen_up / tan_y)
            height = distance * np.tan(elevation)
        return cls(target, distance, height, perspective(fov_y, aspect, distance / 100, distance + 4 * radius))

    def view_projection(self, angle):
        """Looking at the clip from +z (the glTF front) turned by ``angle`` about +y."""
        eye = self.target + np.array([self.distance * np.sin(angle), self.height, self.distance * np.cos(angle)])
        return self.projection @ look_at(eye, self.target)
