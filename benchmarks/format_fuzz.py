"""Seeded mutation fuzzing of the .prt reader and validator, longer than the test suite's.

    python benchmarks/format_fuzz.py [--cases 100000] [--seed 0]

Each case corrupts a good file (the tiny all-fields asset of the tests, or the sample
character with a placeholder model) by one class of mutation, then reads and validates
it: any exception but FormatError is a failure, as is a changed file that validate
passes, or a case slower than a second. Prints one JSON object (cases by class and outcome, failures) and writes it to
benchmarks/results/format_fuzz.json.
"""

import random
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

from common import fuzz_main  # benchmarks/ is on sys.path
from prt_assets import model_arrays, tiny_metadata, tiny_tensors  # noqa: E402
from prt_mutations import (CLASSES, HUGE, flip, header_span, inflate_number, probe,  # noqa: E402
                           set_header_length, splice, truncate)

from artprt.exporter import load_character  # noqa: E402
from artprt.exporter.asset_content import character_metadata, character_tensors  # noqa: E402
from artprt.format import asset_bytes  # noqa: E402
from artprt.samples.sample_character import SAMPLE_PATH  # noqa: E402

SLOW_S = 1.0


def bases():
    """The good files mutated: tiny (most cases) and the sample character with a model."""
    tiny = asset_bytes(tiny_tensors(), {**tiny_metadata(), "schema_version": "1.0"})
    character = load_character(SAMPLE_PATH)
    tensors = character_tensors(character)
    tensors.update(model_arrays(np.random.default_rng(0), character.mesh.vertex_count, 48, 8, 22, 16,
                                {"model/vertex_basis": "I8"}))
    doc = {**character_metadata(character, 4), "generator": "fuzz", "schema_version": "1.0"}
    return {"tiny": tiny, "sample": asset_bytes(tensors, doc)}


def mutate(rng, data, kind):
    """One seeded corruption of ``data`` of class ``kind``."""
    header_end = header_span(data)[1]
    if kind == "truncate":
        return truncate(data, rng.randrange(len(data)))
    if kind == "bit_flip":
        return flip(data, [rng.randrange(8 * len(data)) for _ in range(rng.randint(1, 8))])
    if kind == "header_flip":
        return flip(data, [rng.randrange(8 * header_end) for _ in range(rng.randint(1, 4))])
    if kind == "inflate_number":
        value = rng.choice(HUGE) if rng.random() < 0.5 else rng.randrange(2**rng.randint(1, 70))
        return inflate_number(data, rng.randrange(10**6), value, rng.random() < 0.7)
    if kind == "header_length":
        return set_header_length(data, rng.choice(HUGE[:5]) if rng.random() < 0.3 else rng.randrange(2**64))
    if kind == "splice":
        return splice(data, rng.randrange(header_end + 64), rng.randbytes(rng.randint(1, 64)))
    return rng.randbytes(rng.randint(0, 1024))


def run(cases, seed, folder):
    rng = random.Random(seed)
    files = bases()
    target = Path(folder) / "case.prt"
    by_class = {kind: Counter() for kind in CLASSES}
    failures = []
    for case in range(cases):
        kind = CLASSES[case % len(CLASSES)]
        base = "sample" if rng.random() < 0.05 else "tiny"
        data = mutate(rng, files[base], kind)
        start = time.perf_counter()
        try:
            outcome = probe(target, data)
        except Exception:  # noqa: BLE001 - any other exception is what we hunt
            outcome = "failure"
            failures.append({"case": case, "class": kind, "base": base,
                             "error": traceback.format_exc().splitlines()[-1]})
        if outcome == "clean" and data != files[base]:
            outcome = "failure"
            failures.append({"case": case, "class": kind, "base": base, "error": "corruption passed validate"})
        if time.perf_counter() - start > SLOW_S:
            outcome = "failure"
            failures.append({"case": case, "class": kind, "base": base, "error": "slower than 1 s"})
        by_class[kind][outcome] += 1
    return {"cases": cases, "seed": seed, "by_class": {k: dict(v) for k, v in by_class.items()},
            "failures": len(failures), "first_failures": failures[:10]}


if __name__ == "__main__":
    sys.exit(fuzz_main("format_fuzz", run, 100000, __doc__.splitlines()[0]))
