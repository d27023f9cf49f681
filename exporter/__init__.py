"""The offline side of artprt: glTF import, baking, fitting and export."""

from .gltf_document import GltfError
from .gltf_import import Character, load_character

__all__ = ["Character", "GltfError", "load_character"]
