"""Read-only for real: what makes a Character's data safe to share across threads.

:func:`freeze` walks a :class:`Frozen` object's attributes all the way down: arrays
are flagged read-only, lists become tuples, dicts read-only views (``MappingProxyType``)
and Frozen objects refuse to rebind an attribute. Its JSON document (the asset's
metadata) becomes :class:`ReadOnlyDict` and :class:`ReadOnlyList` instead, which stay a
``dict`` and a ``list`` to ``json`` and to ``isinstance``, so tools that dump or check
it keep working. A frozen Character can be read by any number of threads at once; what
changes per frame lives in ``Instances``.
"""

from types import MappingProxyType

import numpy as np


class Frozen:
    """A part of a Character's data: once :func:`freeze` has run on it, assigning or
    deleting an attribute raises AttributeError."""

    _frozen = False

    def __setattr__(self, name, value):
        if self._frozen:
            raise AttributeError(f"{type(self).__name__}.{name} cannot be rebound: a character's data is read-only")
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        if self._frozen:
            raise AttributeError(f"{type(self).__name__}.{name} cannot be deleted: a character's data is read-only")
        object.__delattr__(self, name)


def freeze(value):
    """``value`` read-only all the way down (Frozen objects and arrays in place); returns
    what to keep in its place (a tuple for a list, a read-only view for a dict)."""
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
        return value
    if isinstance(value, (ReadOnlyDict, ReadOnlyList)):
        return value
    if isinstance(value, Frozen):
        if not value._frozen:
            for name, item in vars(value).items():
                object.__setattr__(value, name, freeze(item))
            object.__setattr__(value, "_frozen", True)
        return value
    if isinstance(value, (list, tuple)):
        return tuple(freeze(item) for item in value)
    if isinstance(value, (dict, MappingProxyType)):
        return MappingProxyType({key: freeze(item) for key, item in value.items()})
    return value


def frozen_document(value):
    """A JSON document (dicts, lists, scalars) as :class:`ReadOnlyDict` and :class:`ReadOnlyList`."""
    if isinstance(value, dict):
        return ReadOnlyDict({key: frozen_document(item) for key, item in value.items()})
    if isinstance(value, list):
        return ReadOnlyList(frozen_document(item) for item in value)
    return value


def _refuse(self, *args, **kwargs):
    raise TypeError("a character's metadata is read-only (copy it to change it)")


class ReadOnlyDict(dict):
    """A dict that refuses to change: the asset's metadata, still a dict to ``json``."""

    __setitem__ = __delitem__ = __ior__ = clear = pop = popitem = setdefault = update = _refuse

    def __reduce__(self):  # copies and pickles are plain, writable dicts
        return dict, (dict(self),)

    def copy(self):
        return dict(self)


class ReadOnlyList(list):
    """A list that refuses to change (inside the metadata), still a list to ``json``."""

    __setitem__ = __delitem__ = __iadd__ = __imul__ = append = clear = extend = insert = pop = remove = \
        reverse = sort = _refuse

    def __reduce__(self):
        return list, (list(self),)

    def copy(self):
        return list(self)
