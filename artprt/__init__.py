"""artprt: precomputed radiance transfer for skinned, animated characters.

The work lives in three sub-packages, installed from the repository's top-level folders:
``artprt.exporter`` (offline: glTF import, bake, fit), ``artprt.format`` (the .prt asset)
and ``artprt.runtime`` (posing, skinning, shading).
"""

__version__ = "0.1.0"
