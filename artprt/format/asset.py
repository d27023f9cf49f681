"""Reading, writing and validating .prt assets.

``read_asset`` maps the file and returns zero-copy, read-only arrays after every
container, schema and index check; ``read_asset(path, verify=True)`` adds the value
scans and the checksum, so it refuses whatever ``validate_asset`` flags (the runtime
loads so); ``validate_asset`` does everything and lists every problem; ``write_asset``
runs the same checks on the tensors first, then writes atomically and deterministically.
"""

import hashlib
from itertools import chain
from dataclasses import dataclass, field

import numpy as np

from .atomic import write_atomic
from .container import container_bytes, map_file, parse
from .errors import FormatError
from .metadata import (CHECKSUM_KEY, DOCUMENT_KEY, GENERATOR, HEX64, SCHEMA_VERSION, check_counts,
                       check_document, dumps, parse_document, version_problem)
from .quantize import decoded
from .schema import GROUPS, MODEL_GROUPS, check_indices, check_tensors, check_values, clip_scopes, group_of, known

PLACEHOLDER = "0" * 64


@dataclass
class Asset:
    """A loaded .prt: ``tensors`` (name -> read-only array viewing the file, unknown
    names included), the parsed ``metadata`` document and the file's ``size``."""

    path: str
    metadata: dict
    tensors: dict
    size: int
    header_size: int
    unknown: list = field(default_factory=list)

    @property
    def schema_version(self):
        return self.metadata["schema_version"]

    def __getitem__(self, name):
        return self.tensors[name]

    def __contains__(self, name):
        return name in self.tensors

    def float32(self, name):
        """A model tensor decoded to float32, whatever its stored encoding."""
        return decoded(self.tensors, name)

    @property
    def model_bytes(self):
        """Data bytes of the transfer model, whichever its layout (``model``, ``blocks`` or ``joint_blocks``)."""
        groups = self.group_bytes()
        return sum(groups[g] for g in MODEL_GROUPS)

    def group_bytes(self):
        """Data bytes per group (``GROUPS`` and ``other``)."""
        totals = dict.fromkeys(GROUPS + ("other",), 0)
        for name, a in self.tensors.items():
            totals[group_of(name)] += a.nbytes
        return totals


def read_asset(path, verify=False):
    """Load a .prt file memory-mapped; raises :class:`FormatError` naming the first
    problem (container, version, metadata, dtype, shape or index). ``verify`` also scans
    the values and hashes the file, as ``validate_asset`` does: a loader that draws or
    evaluates the asset must not take NaNs or a corrupt file (benchmarks/format_load.py
    measures the cost)."""
    buffer = map_file(path)
    container = parse(buffer, path)
    doc = _document(container, path)
    problems = _structure_problems(container.tensors, doc, validate=verify)
    if verify:
        problems = chain(problems, _checksum_problems(buffer, container))
    first = next(problems, None)
    if first:
        raise FormatError(path, *first)
    unknown = sorted(n for n in container.tensors if not known(n))
    return Asset(str(path), doc, container.tensors, len(buffer), container.data_start, unknown)


def validate_asset(path):
    """Every problem of a .prt file as ``FILE: FIELD: problem`` strings (empty: valid).
    A broken container or an unreadable version stops the list early."""
    try:
        buffer = map_file(path)
        container = parse(buffer, path)
        doc = _document(container, path)
    except FormatError as exc:
        return [str(exc)]
    problems = list(_structure_problems(container.tensors, doc, validate=True))
    problems += _checksum_problems(buffer, container)
    return [str(FormatError(path, f, m)) for f, m in problems]


def write_asset(path, tensors, metadata):
    """Check ``tensors`` (name -> array) and ``metadata`` (the document, without
    ``schema_version``, which is set here) against the schema, then write the file
    atomically. Same inputs, same bytes; a failing check leaves ``path`` untouched."""
    doc = {"generator": GENERATOR, **metadata, "schema_version": SCHEMA_VERSION}
    tensors = {name: np.asarray(a) for name, a in tensors.items()}
    first = next(_structure_problems(tensors, doc, validate=True), None)
    if first:
        raise FormatError(path, *first)
    write_atomic(path, asset_bytes(tensors, doc))


def asset_bytes(tensors, doc):
    """The file's bytes, checksum included (see FORMAT.md: the SHA-256 of the whole
    file with the 64 checksum digits set to ``0``)."""
    data = container_bytes(tensors, {DOCUMENT_KEY: dumps(doc), CHECKSUM_KEY: PLACEHOLDER})
    key = f'"{CHECKSUM_KEY}":"'.encode()
    at = data.index(key + PLACEHOLDER.encode()) + len(key)
    digest = hashlib.sha256(data).hexdigest().encode()
    return data[:at] + digest + data[at + 64:]


def _document(container, path):
    """The metadata document, refusing files of another major version."""
    text = container.metadata.get(DOCUMENT_KEY)
    if text is None:
        raise FormatError(path, f"__metadata__.{DOCUMENT_KEY}", "is missing: not an artprt asset")
    doc = parse_document(text)
    if isinstance(doc, str):
        raise FormatError(path, f"__metadata__.{DOCUMENT_KEY}", doc)
    problem = version_problem(doc)
    if problem:
        raise FormatError(path, "metadata.schema_version", problem)
    return doc


def _structure_problems(tensors, doc, validate=False):
    """Metadata, schema and index problems, in that order; value scans when validating."""
    yield from check_document(doc)
    models = {group_of(n) for n in tensors} & set(MODEL_GROUPS)
    if len(models) > 1:
        yield sorted(models)[0], f"an asset holds one transfer model, got {', '.join(g + '/' for g in sorted(models))}"
    sh = doc.get("sh") if isinstance(doc.get("sh"), dict) else {}
    order = sh.get("order") if type(sh.get("order")) is int and 0 < sh.get("order") <= 16 else None
    bad, schema = set(), check_tensors(tensors, order)
    while True:
        try:
            name, problem = next(schema)
        except StopIteration as done:
            dims = done.value
            break
        bad.add(name)
        yield name, problem
    clean = {n: a for n, a in tensors.items() if n not in bad}
    yield from check_indices(clean, dims)
    clips = {int(scope.split("/")[1]) for scope in clip_scopes(tensors)}
    yield from check_counts(doc, dims, clips, bool(models))
    if validate:
        yield from check_values(clean, dims)


def _checksum_problems(buffer, container):
    digest = container.metadata.get(CHECKSUM_KEY)
    if not isinstance(digest, str) or not HEX64.fullmatch(digest):
        return [(f"__metadata__.{CHECKSUM_KEY}", "is missing or not 64 lowercase hex digits")]
    at = container.header.find(digest.encode())
    if at < 0:
        return [(f"__metadata__.{CHECKSUM_KEY}", "is not stored literally in the header")]
    at += 8
    view = memoryview(buffer)
    h = hashlib.sha256(view[:at])
    h.update(PLACEHOLDER.encode())
    h.update(view[at + 64:])
    actual = h.hexdigest()
    if actual != digest:
        return [("checksum", f"mismatch: the file hashes to {actual[:16]}..., the header says {digest[:16]}...")]
    return []


