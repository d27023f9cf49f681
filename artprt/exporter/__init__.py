"""The offline side of artprt: glTF import, baking, fitting and export."""

from .gltf_document import GltfError
from .gltf_import import ImportedCharacter, load_character

__all__ = ["GltfError", "ImportedCharacter", "load_character"]
