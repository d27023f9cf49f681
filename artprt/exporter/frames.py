"""Which frames of which clips a command works on.

A clip is named as ``NAME`` (the whole clip), ``NAME@START:END`` (seconds) or
``NAME@START%:END%`` (percent of the clip); a list is comma-separated. In a name, a
backslash makes the ``@``, ``,`` or ``\\`` after it part of the name (``Run\\@Fast``,
``Hit\\,Heavy@0:1``); any other backslash is kept as it is, and the span starts at
the last ``@`` that is not escaped, so ``a@b@0:1`` still names the clip ``a@b``.

A clip of duration d is sampled at t = k / fps for k = 0 … ⌊fps·d⌋ and a span keeps
the frames with START ≤ t < END, where an END at the clip's end keeps t = d
(EVALUATION.md). Comparisons allow a relative 10⁻⁶, because glTF stores times as
float32: a 100-frame clip lasts 3.33333325 s, and its frame 100 must still count.
Frames are counted before any is made, so a clip with a key at 10⁷ s costs nothing
under ``max_frames``, and a selection of more than ``MAX_SAMPLES`` is refused. Frames
before a clip's first key, which all repeat its pose, are dropped but the last
(:func:`after_lead_in`).
"""

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..format.errors import ArtprtError
from ..runtime import blend_poses
from ..runtime.transforms import quat_slerp
from .gltf_document import shown
from .options import OptionError

_TOLERANCE = 1e-6
MAX_FPS = 1000.0
MAX_SAMPLES = 100_000  # frames one selection may hold: 55 minutes of clips at 30 fps
ESCAPE = re.compile(r"\\([\\@,])")  # in a clip name: \@ \, and \\ stand for @ , and \


class SpanError(ArtprtError):
    """A clip span or frame option that cannot be what the user meant."""


@dataclass(frozen=True)
class ClipSpan:
    """A clip name and an optional time span, as the user wrote it."""

    name: str
    start: float = 0.0
    end: float = None  # None: the clip's end
    percent: bool = False

    def __str__(self):
        """As the user would write it, escaped so that it parses back to this span."""
        name = self.name.replace("\\", "\\\\").replace(",", "\\,")
        if self.start == 0.0 and self.end is None:
            return name.replace("@", "\\@")
        unit = "%" if self.percent else ""
        end = "" if self.end is None else f"{self.end:g}{unit}"
        return f"{name}@{self.start:g}{unit}:{end}"

    def bounds(self, duration):
        """(start, end) in seconds for a clip of ``duration`` seconds."""
        scale = duration / 100.0 if self.percent else 1.0
        end = duration if self.end is None else self.end * scale
        return self.start * scale, end

    def frame_range(self, duration, fps):
        """``range`` of the frame numbers k (t = k / fps) the span keeps, counted, not
        listed; an error if it holds no frame."""
        if not 0 <= fps * duration < 2**53:  # frame numbers stay exact in float64 (and NaN fails)
            raise SpanError(f"clip {shown(str(self))} lasts {duration:g} s: too many frames to count at {fps:g} fps")
        eps = _TOLERANCE * max(1.0, duration)
        start, end = self.bounds(duration)
        if end > duration + eps:
            raise SpanError(f"clip {shown(str(self))}: END {end:g} s is past the clip's end "
                            f"({duration:g} s); leave END out to mean the end")
        last = math.floor(fps * (duration + eps))
        first = _first_at_or_after(start - eps, fps)
        stop = last + 1 if end >= duration - eps else min(last + 1, _first_at_or_after(end - eps, fps))
        if stop <= first:
            raise SpanError(f"clip {shown(str(self))} holds no frame at {fps:g} fps "
                            f"(the clip is {duration:g} s long)")
        return range(first, stop)

    def times(self, duration, fps):
        """The sample times of the span, in seconds; an error if it holds no frame."""
        return np.array(self.frame_range(duration, fps)) / fps


def _first_at_or_after(t, fps):
    """The first frame number k ≥ 0 with k / fps ≥ t, as the frame times compare."""
    k = max(0, math.ceil(t * fps))
    while k > 0 and (k - 1) / fps >= t:
        k -= 1
    while k / fps < t:
        k += 1
    return k


def parse_clip_span(text):
    """``NAME``, ``NAME@START:END`` or ``NAME@START%:END%`` as a :class:`ClipSpan`."""
    text = text.strip()
    ats = _unescaped(text, "@")
    if not ats:
        return ClipSpan(_unescape(text))
    name, span = _unescape(text[:ats[-1]].strip()), text[ats[-1] + 1:]
    start_text, colon, end_text = span.partition(":")
    if not name or not colon:
        raise SpanError(f"clip {text!r}: write NAME, NAME@START:END or NAME@START%:END% "
                        "(a \\ before @ or , makes it part of NAME)")
    percent = {s.strip().endswith("%") for s in (start_text, end_text) if s.strip()}
    if len(percent) > 1:
        raise SpanError(f"clip {text!r}: START and END must both be seconds or both percent")
    percent = percent == {True}
    start = _number(start_text, text, 0.0)
    end = _number(end_text, text, None)
    if start < 0 or (end is not None and end <= start):
        raise SpanError(f"clip {text!r}: the span must have 0 <= START < END")
    if percent and (start >= 100 or (end or 0) > 100):
        raise SpanError(f"clip {text!r}: percentages must have START < 100% and END <= 100%")
    return ClipSpan(name, start, end, percent)


def _unescaped(text, separator):
    """Where ``separator`` (``@`` or ``,``) stands in ``text`` without a backslash before it."""
    found = re.finditer(rf"{ESCAPE.pattern}|{separator}", text)
    return [m.start() for m in found if m.group() == separator]


def _unescape(text):
    return ESCAPE.sub(r"\1", text)


def _number(text, whole, default):
    text = text.strip().rstrip("%").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        raise SpanError(f"clip {whole!r}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SpanError(f"clip {whole!r}: {text!r} is not a finite number")
    return value


def parse_clip_list(text):
    """A comma-separated list of clip spans."""
    cuts = _unescaped(text, ",")
    parts = [text[a + 1:b] for a, b in zip([-1] + cuts, cuts + [len(text)])]
    spans = [parse_clip_span(part) for part in parts if part.strip()]
    if not spans:
        raise SpanError("no clips given")
    return spans


@dataclass(frozen=True)
class PoseSample:
    """One pose to work on (a "frame" of a bake): a clip (by name) at a time in seconds, or a pose of its own
    that no clip holds (``clip`` then names where it came from, ``time`` numbers it)."""

    clip: str
    time: float
    pose: object = field(default=None, compare=False, repr=False)
    label: str = None  # what a pose of its own is


DYNAMIC = "dynamic"  # the clip name of poses made by dynamic_samples


def fold_group(frame):
    """A training frame's cross-validation group: its clip's name, or None for a pose of
    its own (the augmenter's), which no fold holds out (``fit.held_out_sets``)."""
    return frame.clip if frame.pose is None else None
WALKS = "walks"  # the clip name of poses made by walk_samples
WALK_STEP = 0.15  # of each axis's observed range, per step of a walk
WALK_STEPS = 12  # steps between two poses of a walk: far enough apart to be poses of their own


def pose_of(character, sample, out):
    """The pose of ``sample`` in ``out``: its own, or its clip's at its time."""
    if sample.pose is None:
        return character.clip(sample.clip).sample(sample.time, out=out)
    out.assign(sample.pose)
    return out


def select_samples(character, spans, fps=30.0, stride=1, max_frames=None):
    """The frames of ``spans`` (all clips when None) at ``fps``, in order.

    ``stride`` keeps every stride-th frame of each span, counted from its first, so a
    clip's frames do not depend on the clips before it; ``max_frames`` then keeps that
    many, evenly spread over the list. Only the frames kept are made; more than
    ``MAX_SAMPLES`` of them is a :class:`SpanError`. An unknown clip raises the
    importer's error, which lists the clips there are.
    """
    check_frame_options(fps, stride, max_frames)
    spans = [ClipSpan(name) for name in character.clips] if spans is None else spans
    clips = [character.clip(span.name) for span in spans]
    grids = [after_lead_in(span.frame_range(clip.duration, fps), clip, fps)[::stride]
             for span, clip in zip(spans, clips)]
    counts = [len(grid) for grid in grids]
    _check_frame_count(spans, counts, fps, max_frames)
    starts = np.cumsum([0] + counts)
    kept = evenly_spread(int(starts[-1]), max_frames)
    which = np.searchsorted(starts, kept, side="right") - 1
    return [PoseSample(clips[c].name, grids[c][i - starts[c]] / fps) for c, i in zip(which.tolist(), kept.tolist())]


def after_lead_in(frames, clip, fps):
    """The frame numbers ``frames`` (a range) less the lead-in of ``clip``: before its
    first key a clip holds the pose of that key (glTF clamps), so of the frames before
    it only the last is kept, and a clip keyed from 10⁶ s bakes its keyed seconds, not
    10⁶ s of one pose. Times stay the clip's own, as a span names them and three.js's
    mixer plays them."""
    first_key = min((float(g.start_time.min()) for g in getattr(clip, "groups", ())), default=0.0)
    first = _first_at_or_after(first_key, fps) - 1  # before the key, so exactly its pose
    return range(first, frames.stop) if frames.start < first < frames.stop - 1 else frames


def _check_frame_count(spans, counts, fps, max_frames):
    """Refuse a selection of more than MAX_SAMPLES frames before any is made."""
    total = sum(counts)
    if min(total, max_frames or total) > MAX_SAMPLES:
        longest = max(range(len(counts)), key=counts.__getitem__)
        raise SpanError(f"the clips give {total:,} frames at {fps:g} fps, more than the {MAX_SAMPLES:,} one run "
                        f"takes (clip {shown(str(spans[longest]))}: {counts[longest]:,}); choose fewer with a span "
                        "NAME@START:END, a lower fps, --stride or --max-frames")


def evenly_spread(count, most):
    """Indices of at most ``most`` of ``count`` items, evenly spread, first and last kept
    (all of them when ``most`` is None)."""
    if most is None or count <= most:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, most)).astype(int))


def check_frame_options(fps, stride, max_frames):
    """Raise :class:`options.OptionError` naming the option that is out of range, as every
    other option does."""
    if not (isinstance(fps, (int, float)) and 0 < fps <= MAX_FPS):
        raise OptionError("fps", f"must be a number above 0 and at most {MAX_FPS:g}, got {fps!r}")
    if not (isinstance(stride, int) and stride >= 1):
        raise OptionError("stride", f"must be a whole number of frames, at least 1, got {stride!r}")
    if max_frames is not None and not (isinstance(max_frames, int) and max_frames >= 1):
        raise OptionError("max_frames", f"must be at least 1, got {max_frames!r}")


def dynamic_samples(character, frames, count, seed=0):
    """``count`` poses no clip holds, seeded, made from ``frames`` (clip ``"dynamic"``):
    even ones blend two frames of different clips (a random weight in [0.25, 0.75]);
    odd ones move every joint of a frame's pose on its own, a random part of the way to
    where that joint is in another random frame (so each joint stays within its
    observed range), as IK, ragdolls and blending move joints."""
    rng = np.random.default_rng(seed)
    poses = [pose_of(character, f, character.skeleton.rest_pose()) for f in frames]
    clips = np.array([f.clip for f in frames])
    out = []
    for k in range(count):
        base = int(rng.integers(len(frames)))
        pose = poses[base].copy()
        if k % 2 == 0:
            others = np.flatnonzero(clips != clips[base])
            other = int(rng.choice(others)) if len(others) else int(rng.integers(len(frames)))
            blend_poses(pose, poses[other], rng.uniform(0.25, 0.75), out=pose)
            out.append(PoseSample(DYNAMIC, float(k), pose=pose, label=f"blend of {clips[base]} and {clips[other]}"))
        else:
            donors = rng.integers(len(frames), size=len(pose.rotation))
            targets = np.array([poses[d].rotation[j] for j, d in enumerate(donors)])
            quat_slerp(poses[base].rotation, targets, rng.uniform(0.0, 1.0, len(targets)), out=pose.rotation)
            out.append(PoseSample(DYNAMIC, float(k), pose=pose, label=f"joints of {clips[base]} moved apart"))
    return out


def walk_samples(character, frames, count, seed=0):
    """``count`` poses of a family other than :func:`dynamic_samples`' (clip ``"walks"``),
    to score a model trained on those: every joint walks on its own, at random, within the
    box of rotations it takes in ``frames`` (rotation vectors about its mean rotation,
    axis by axis; steps of ``WALK_STEP`` of each axis's range, reflected at its ends).
    The walks start at one random frame's pose (which also gives the root's translation
    and scale) and a pose is kept every ``WALK_STEPS`` steps, so the joints' combinations are ones no
    frame and no blend of frames holds."""
    from scipy.spatial.transform import Rotation

    if count == 0:
        return []
    rng = np.random.default_rng(seed)
    poses = [pose_of(character, f, character.skeleton.rest_pose()) for f in frames]
    rotations = np.stack([p.rotation for p in poses], axis=1)  # (joints, frames, 4)
    means = [Rotation.from_quat(r).mean() for r in rotations]
    vectors = np.stack([(mean.inv() * Rotation.from_quat(r)).as_rotvec() for mean, r in zip(means, rotations)])
    low, high = vectors.min(axis=1), vectors.max(axis=1)  # (joints, 3): each joint's observed box
    first = int(rng.integers(len(poses)))
    start, walk = poses[first], vectors[:, first].copy()
    out = []
    for k in range(count):
        for _ in range(WALK_STEPS):
            walk = _reflected(walk + rng.normal(0.0, WALK_STEP, walk.shape) * (high - low), low, high)
        pose = start.copy()
        for joint, mean in enumerate(means):
            pose.rotation[joint] = (mean * Rotation.from_rotvec(walk[joint])).as_quat()
        out.append(PoseSample(WALKS, float(k), pose=pose, label=f"joints on random walks ({(k + 1) * WALK_STEPS} steps)"))
    return out


def _reflected(values, low, high):
    """``values`` folded back into [low, high] at both ends (a point interval stays put)."""
    span = high - low
    safe = np.where(span > 0, span, 1.0)
    folded = np.mod(values - low, 2 * safe)
    return np.where(span > 0, low + np.where(folded > safe, 2 * safe - folded, folded), low)
