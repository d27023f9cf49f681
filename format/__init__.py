"""The .prt asset: schema, versions, writing, reading and validation (numpy only)."""
