"""The metadata document: one JSON object stored in ``__metadata__["artprt"]``.

Known keys are type-checked; unknown keys are kept and ignored, so a newer minor
version can add keys that an older reader passes over.
"""

import json
import math
import re
from importlib.metadata import PackageNotFoundError, version

SCHEMA_VERSION = "1.5"
MAJOR = 1
DOCUMENT_KEY = "artprt"
CHECKSUM_KEY = "artprt_sha256"
SH_CONVENTION = "real orthonormal, no Condon-Shortley phase, k = l*l + l + m"
POSE_FEATURE_KINDS = ("matrix", "quaternion", "euler")  # FORMAT.md §3.4
VERSION = re.compile(r"(0|[1-9][0-9]{0,5})\.(0|[1-9][0-9]{0,5})")
HEX64 = re.compile(r"[0-9a-f]{64}")


def _generator():
    """What writes the files: this package and its installed version (the format package
    imports nothing of the rest of artprt)."""
    try:
        return f"artprt {version('artprt')}"
    except PackageNotFoundError:
        return "artprt"


GENERATOR = _generator()


def parse_document(text):
    """The document as a dict, or a problem string. Strict JSON under every key, known
    or not, as a browser's JSON.parse reads it and more: no NaN or Infinity, and no
    number that a float64 cannot hold (1e400, 10**400), which JSON.parse would make
    infinite."""
    try:
        doc = json.loads(text, parse_constant=_no_constant, parse_float=_finite_float, parse_int=_float_sized_int)
    except (ValueError, RecursionError) as exc:
        return f"is not valid JSON ({str(exc)[:80]})"
    return doc if isinstance(doc, dict) else "must be a JSON object"


def _no_constant(name):
    raise ValueError(f"{name} is not allowed")


def _finite_float(text):
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:24]} is beyond float64's range")
    return value


def _float_sized_int(text):
    value = int(text)
    try:
        float(value)
    except OverflowError:
        raise ValueError(f"integer {text[:24]}... is beyond float64's range") from None
    return value


def version_problem(doc):
    """Why this reader cannot read a document of its version, or None."""
    version = doc.get("schema_version")
    if not isinstance(version, str) or not VERSION.fullmatch(version):
        return f"schema_version must be a string MAJOR.MINOR, got {str(version)[:40]!r}"
    if int(version.split(".")[0]) != MAJOR:
        return (f"file has schema version {version}; this reader reads version {SCHEMA_VERSION} "
                f"(major {MAJOR}.x) only")
    return None


def dumps(doc):
    """Deterministic text: sorted keys, no spaces, ASCII, no NaN."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _is_str(v):
    return isinstance(v, str)


def _is_count(v):
    return type(v) is int and v >= 0


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float("inf")


def _is_strings(v):
    return isinstance(v, list) and all(isinstance(s, str) for s in v)


def _is_object(v):
    return isinstance(v, dict)


# key path -> (required, test, what it must be)
KEYS = {
    "generator": (True, _is_str, "a string"),
    "source": (False, _is_object, "an object"),
    "source.file": (False, _is_str, "a string"),
    "source.sha256": (False, lambda v: isinstance(v, str) and HEX64.fullmatch(v), "64 lowercase hex digits"),
    "sh": (False, _is_object, "an object"),
    "sh.order": (True, lambda v: type(v) is int and 1 <= v <= 16, "an integer 1 .. 16"),
    "sh.convention": (True, lambda v: v == SH_CONVENTION, repr(SH_CONVENTION)),
    "character_frame": (False, _is_object, "an object"),
    "character_frame.definition": (False, _is_str, "a string"),
    "character_frame.root_node": (False, _is_count, "a node index"),
    "pose_features": (False, _is_object, "an object"),
    "pose_features.kind": (True, lambda v: v in POSE_FEATURE_KINDS, f"one of {', '.join(POSE_FEATURE_KINDS)}"),
    "pose_features.count": (False, _is_count, "a non-negative integer"),
    "fit": (False, _is_object, "an object"),
    "bake": (False, _is_object, "an object"),
    "prior": (False, _is_object, "an object"),
    "bake.order": (False, lambda v: type(v) is int and 1 <= v <= 16, "an integer 1 .. 16"),
    "bake.rays": (False, lambda v: type(v) is int and 1 <= v <= 2**16, "an integer 1 .. 65536"),
    "bake.seed": (False, _is_count, "a non-negative integer"),
    "bake.directions": (False, lambda v: v in ("rotated", "shared"), "rotated or shared"),
    "bake.offset": (False, lambda v: _is_number(v) and 0 <= v < 0.01, "a number in [0, 0.01)"),
    "bake.fps": (False, lambda v: _is_number(v) and 0 < v <= 1000, "a number above 0 and at most 1000"),
    "bake.augment": (False, _is_count, "a non-negative integer"),
    "bake.augment_seed": (False, _is_count, "a non-negative integer"),
    "errors": (False, _is_object, "an object"),
    "training_clips": (False, _is_strings, "a list of strings"),
    "validation_clips": (False, _is_strings, "a list of strings"),
    "skeleton": (True, _is_object, "an object"),
    "skeleton.names": (True, _is_strings, "a list of strings"),
    "animation": (False, lambda v: isinstance(v, list) and all(
        isinstance(c, dict) and _is_str(c.get("name")) and _is_number(c.get("duration")) for c in v),
        "a list of {name, duration}"),
    "materials": (False, lambda v: isinstance(v, list) and all(
        isinstance(m, dict) and _is_str(m.get("name")) for m in v), "a list of {name, ...}"),
}


def check_document(doc):
    """Yields ``(metadata.KEY, problem)`` for known keys of the wrong type; a nested key
    is required only when its parent is there."""
    for key, (required, test, what) in KEYS.items():
        parent, _, leaf = key.rpartition(".")
        holder = doc.get(parent) if parent else doc
        if not isinstance(holder, dict):
            continue
        if leaf not in holder:
            if required:
                yield f"metadata.{key}", "is required but missing"
        elif not test(holder[leaf]):
            yield f"metadata.{key}", f"must be {what}"


def check_counts(doc, dims, clip_indices, has_model):
    """Metadata lists that must agree with tensor shapes."""
    names = doc.get("skeleton", {}).get("names") if isinstance(doc.get("skeleton"), dict) else None
    n = dims.get("N")
    if isinstance(names, list) and n is not None and len(names) != n:
        yield "metadata.skeleton.names", f"has {len(names)} names for {n} skeleton nodes"
    clips = doc.get("animation", [])
    count = len(clips) if isinstance(clips, list) else 0
    beyond = sorted(i for i in clip_indices if i >= count)
    if beyond:
        yield "metadata.animation", f"names {count} clips, but there are tensors of clip {beyond[0]}"
    materials, m = doc.get("materials"), dims.get("M")
    if isinstance(materials, list) and m is not None and len(materials) != m:
        yield "metadata.materials", f"has {len(materials)} materials, mesh/base_color_factor has {m}"
    if has_model and not isinstance(doc.get("sh"), dict):
        yield "metadata.sh", "is required with a model"
    if has_model and not isinstance(doc.get("pose_features"), dict):
        yield "metadata.pose_features", "is required with a model"
    features = doc.get("pose_features")
    f = dims.get("F")
    if isinstance(features, dict) and _is_count(features.get("count")) and f is not None and features["count"] != f:
        yield "metadata.pose_features.count", f"is {features['count']}, the model has F = {f}"
