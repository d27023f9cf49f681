"""artprt: precomputed radiance transfer for skinned, animated characters.

The work lives in its sub-packages, laid out in the tree as they install:
``artprt.format`` (the .prt asset) and ``artprt.runtime`` (posing, skinning, shading), the
core install; ``artprt.exporter`` (offline: glTF import, bake, fit), ``artprt.preview`` and
``artprt.samples`` with the extras; ``artprt.three``, the npm package's files.
"""

__version__ = "0.1.0"
