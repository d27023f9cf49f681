"""What is in a loaded asset, as ``artprt inspect`` reports it."""

import re

from .container import DTYPE_NAMES
from .schema import GROUPS, group_of


def asset_summary(asset):
    """A JSON-ready summary: version, sizes, every tensor, totals by group, metadata."""
    groups = asset.group_bytes()
    return {
        "file": asset.path,
        "schema_version": asset.schema_version,
        "bytes": asset.size,
        "header_bytes": asset.header_size,
        "model_bytes": asset.model_bytes,
        "groups": groups,
        "tensors": [
            {"name": name, "dtype": DTYPE_NAMES[a.dtype], "shape": list(a.shape), "bytes": a.nbytes,
             "known": name not in asset.unknown}
            for name, a in sorted(asset.tensors.items(), key=lambda item: _reading_order(item[0]))
        ],
        "metadata": asset.metadata,
    }


def _reading_order(name):
    """Groups in schema order, then names with their numbers compared as numbers."""
    group = group_of(name)
    rank = GROUPS.index(group) if group in GROUPS else len(GROUPS)
    return rank, [int(p) if p.isdigit() else p for p in re.split(r"([0-9]+)", name)]
