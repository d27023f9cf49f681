"""The .prt asset: schema, versions, writing, reading and validation (numpy only).

The container is safetensors; the schema on top of it is in ``schema.py`` and, in
prose, in ``FORMAT.md``.
"""

from .asset import Asset, asset_bytes, read_asset, validate_asset, write_asset
from .errors import ArtprtError, FormatError
from .metadata import SCHEMA_VERSION, SH_CONVENTION
from .quantize import decode, encode

__all__ = ["ArtprtError", "Asset", "FormatError", "SCHEMA_VERSION", "SH_CONVENTION", "asset_bytes", "decode",
           "encode", "read_asset", "validate_asset", "write_asset"]
