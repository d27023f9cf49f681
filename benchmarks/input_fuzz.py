"""Seeded mutation fuzzing of the inputs beside glTF and .prt: light files (.hdr, .exr,
.json), bake cache entries and assets with int8 companions, each case under tracemalloc.

    python benchmarks/input_fuzz.py [--cases 3000] [--seed 0]

A case fails when it raises anything but the reader's own error (LightSourceError,
FormatError), when a changed cache entry is used, when a companion that does not decode
to finite float32 passes validate (or one that does is refused), or when it takes more
than 2 GB (tracemalloc's peak) or 10 s: the bound of any input under 1 MB. Prints one
JSON object (cases by kind and outcome, the largest peak and time, failures) and writes
it to benchmarks/results/input_fuzz.json.
"""

import random
import sys
import time
import traceback
import tracemalloc
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from common import fuzz_main  # benchmarks/ is on sys.path
from prt_assets import block_tensors, tiny_metadata, tiny_tensors  # noqa: E402

from artprt.exporter.bake_cache import BakeCache  # noqa: E402
from artprt.format import FormatError, asset_bytes, read_asset, validate_asset  # noqa: E402
from artprt.runtime.light_files import LightSourceError, load_lighting  # noqa: E402
from artprt.runtime.lighting import Lighting  # noqa: E402

KINDS = ("hdr", "exr", "exr_window", "json", "cache_entry", "companion")
PEAK_LIMIT, SECONDS_LIMIT = 2**31, 10.0
HUGE = (0, 1, 1023, 2047, 2**15, 2**16 - 1, 2**31 - 1, 2**31, 2**32 - 1, 10**6)
WINDOW = b"dataWindow\x00box2i\x00"
EDGES = (np.inf, -np.inf, np.nan, 3e38, -1e37, 2.6e36, 2.7e36, 1e-45, 0.0)  # around float32's decodable edge


def light_bases(folder):
    """Good light files: a small sky as RGBE and as ZIP-compressed EXR, and a JSON light."""
    import imagecodecs
    import OpenEXR

    image = np.full((16, 32, 3), [0.3, 0.4, 0.6], np.float32)
    image[3:5, 20:24] = 9.0
    exr = Path(folder) / "base.exr"
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"RGB": image}) as f:
        f.write(str(exr))
    return {"hdr": imagecodecs.rgbe_encode(image), "exr": exr.read_bytes(),
            "json": Lighting.preset("studio").to_json().encode()}


def mutate(rng, data):
    """Truncation, bit flips, a spliced chunk or an inflated number, one of them."""
    choice = rng.randrange(4)
    if choice == 0:
        return data[:rng.randrange(len(data))]
    out = bytearray(data)
    if choice == 1:
        for _ in range(rng.randint(1, 8)):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
        return bytes(out)
    if choice == 2:
        at = rng.randrange(len(out) + 1)
        return bytes(out[:at]) + rng.randbytes(rng.randint(1, 32)) + bytes(out[at:])
    digits = [i for i, b in enumerate(data) if 48 <= b <= 57]
    if not digits:
        return data
    at = rng.choice(digits)
    return data[:at] + str(rng.choice(HUGE) if rng.random() < 0.5 else 10**rng.randint(1, 400)).encode() + data[at + 1:]


def exr_window(rng, data):
    """The EXR with its dataWindow's four int32 set at random: a claim of any size."""
    at = data.find(WINDOW) + len(WINDOW) + 4
    box = np.array([rng.choice(HUGE) * rng.choice((-1, 1)) if rng.random() < 0.7 else rng.randrange(-2**31, 2**31)
                    for _ in range(4)], dtype=np.int64).clip(-2**31, 2**31 - 1).astype("<i4")
    return data[:at] + box.tobytes() + data[at + 16:]


def light_case(path, data):
    path.write_bytes(data)
    try:
        light = load_lighting(path, order=3)
    except LightSourceError as exc:
        assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc), str(exc)
        return "refused"
    assert np.isfinite(light.coefficients).all(), "a light of non-finite coefficients"
    return "loaded"


def cache_case(rng, cache, key, values):
    cache.store(key, values)
    path = cache.folder / f"{key}.bake"
    good = path.read_bytes()
    data = mutate(rng, good)
    path.write_bytes(data)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        loaded = cache.load(key, values.shape)
    if data == good:
        assert loaded is not None and loaded.tobytes() == values.tobytes(), "a sound entry was refused"
        return "loaded"
    assert loaded is None, "a changed entry was used"
    return "refused"


def companion_case(rng, path):
    tensors = tiny_tensors() if rng.random() < 0.5 else block_tensors()
    name = "model/vertex_basis" if "model/vertex_basis" in tensors else "blocks/basis"
    for suffix in (".scale", ".offset"):
        companion = tensors[name + suffix].copy()
        flat = companion.reshape(-1)
        for _ in range(rng.randint(0, 2)):
            flat[rng.randrange(flat.size)] = (rng.choice(EDGES) if rng.random() < 0.5
                                              else np.frombuffer(rng.randbytes(4), "<f4")[0])
        tensors[name + suffix] = companion
    version = "1.0" if name.startswith("model") else "1.1"
    path.write_bytes(asset_bytes(tensors, {**tiny_metadata(), "schema_version": version}))
    with np.errstate(invalid="ignore", over="ignore"):  # random bytes make signalling NaNs too
        scale, offset = (tensors[name + s].astype(np.float64) for s in (".scale", ".offset"))
        sound = bool(np.isfinite(scale).all() and np.isfinite(offset).all()
                     and (np.abs(offset) + 127 * np.abs(scale)).max() <= np.finfo(np.float32).max)
    assert (validate_asset(path) == []) == sound, "validate disagrees with the companions' values"
    try:
        read_asset(path, verify=True)
    except FormatError:
        assert not sound, "a sound asset was refused"
        return "refused"
    assert sound, "an unsound asset loaded"
    return "loaded"


def run(cases, seed, folder):
    rng = random.Random(seed)
    folder = Path(folder)
    bases = light_bases(folder)
    cache = BakeCache(folder / "cache")
    values = np.random.default_rng(seed).normal(size=(64, 16)).astype(np.float32)
    by_kind = {kind: Counter() for kind in KINDS}
    failures, largest_peak, slowest = [], 0, 0.0
    for case in range(cases):
        kind = KINDS[case % len(KINDS)]
        tracemalloc.start()
        start = time.perf_counter()
        try:
            if kind in ("hdr", "exr", "json"):
                outcome = light_case(folder / f"case.{kind}", mutate(rng, bases[kind]))
            elif kind == "exr_window":
                outcome = light_case(folder / "case.exr", exr_window(rng, bases["exr"]))
            elif kind == "cache_entry":
                outcome = cache_case(rng, cache, f"{case:064x}", values)
            else:
                outcome = companion_case(rng, folder / "case.prt")
        except Exception:  # noqa: BLE001 - any other exception is what we hunt
            outcome = "failure"
            failures.append({"case": case, "kind": kind, "error": traceback.format_exc().splitlines()[-1]})
        seconds = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        largest_peak, slowest = max(largest_peak, peak), max(slowest, seconds)
        if peak > PEAK_LIMIT or seconds > SECONDS_LIMIT:
            outcome = "failure"
            failures.append({"case": case, "kind": kind, "error": f"{peak} bytes, {seconds:.1f} s"})
        by_kind[kind][outcome] += 1
    return {"cases": cases, "seed": seed, "by_kind": {k: dict(v) for k, v in by_kind.items()},
            "largest_peak_bytes": largest_peak, "slowest_case_seconds": round(slowest, 3),
            "failures": len(failures), "first_failures": failures[:10]}


if __name__ == "__main__":
    sys.exit(fuzz_main("input_fuzz", run, 3000, __doc__.splitlines()[0]))
