"""Corruptions of .prt bytes for the fuzz test and benchmarks/format_fuzz.py, and the
probe that says whether the reader survived one."""

import re

from artprt.format import FormatError, read_asset, validate_asset

CLASSES = ("truncate", "bit_flip", "header_flip", "inflate_number", "header_length", "splice", "random_bytes")
HUGE = (2**31, 2**32, 2**53, 2**63, 2**64 - 1, 2**64, 10**30, 10**400)
DIGITS = re.compile(rb"[0-9]+")


def header_span(data):
    """``(start, end)`` of the JSON header as the length prefix claims it, clipped to the file."""
    if len(data) < 8:
        return 0, len(data)
    return 8, min(len(data), 8 + int.from_bytes(data[:8], "little"))


def truncate(data, at):
    return data[:at]


def flip(data, bits):
    out = bytearray(data)
    for bit in bits:
        out[(bit // 8) % len(out)] ^= 1 << (bit % 8)
    return bytes(out)


def numbers(data):
    """Digit runs of the header: sizes, shapes, offsets (and digits inside strings)."""
    start, end = header_span(data)
    return [(m.start() + start, m.end() + start) for m in DIGITS.finditer(data, start, end)]


def inflate_number(data, which, value, fix_length=True):
    """Replace one header number by ``value``; with ``fix_length`` the prefix is updated
    so the corruption reaches the checks behind it."""
    spans = numbers(data)
    if not spans:
        return data
    a, b = spans[which % len(spans)]
    out = data[:a] + str(value).encode() + data[b:]
    if fix_length and len(data) >= 8:
        length = int.from_bytes(data[:8], "little") + len(out) - len(data)
        out = max(length, 0).to_bytes(8, "little") + out[8:]
    return out


def set_header_length(data, value):
    return value.to_bytes(8, "little") + data[8:]


def splice(data, at, chunk):
    at %= len(data) + 1
    return data[:at] + chunk + data[at + len(chunk) // 2:]


def probe(path, data):
    """Write ``data`` to ``path``, validate and read it: ``"refused"`` (the reader raised
    FormatError), ``"flagged"`` (it loaded, validate listed problems) or ``"clean"``.
    Any exception other than :class:`FormatError` propagates: that is a failure."""
    path.write_bytes(data)
    problems = validate_asset(path)
    assert isinstance(problems, list) and all(isinstance(p, str) and "\n" not in p for p in problems)
    try:
        read_asset(path)
    except FormatError:
        assert problems, "read refused a file validate passed"
        return "refused"
    return "flagged" if problems else "clean"
