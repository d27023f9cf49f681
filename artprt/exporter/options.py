"""Options that check themselves: every options dataclass checks its fields when it is
made, raising :class:`OptionError` naming the field, so a caller of the API and the
command line get the same one-line message (the CLI spells the field as its flag)."""

import numbers
from math import isfinite

from ..format.errors import ArtprtError


class OptionError(ArtprtError):
    """An option out of range: ``field`` (the dataclass field) and what is wrong with it."""

    def __init__(self, field, problem):
        self.field, self.problem = field, problem
        super().__init__(f"{field} {problem}")


def is_whole(value):
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def whole(field, value, low, high=None, optional=False):
    """``value`` as an int from ``low`` to ``high`` (None allowed with ``optional``)."""
    if value is None and optional:
        return None
    if not is_whole(value) or value < low or (high is not None and value > high):
        span = f"from {low} to {high}" if high is not None else f"at least {low}"
        raise OptionError(field, f"must be an integer {span}, got {value!r}")
    return int(value)


def positive(field, value, high=None, optional=True):
    """``value`` as a float above 0 (and at most ``high``), finite; None allowed with ``optional``."""
    if value is None and optional:
        return None
    if (isinstance(value, bool) or not isinstance(value, numbers.Real) or not isfinite(value) or value <= 0
            or (high is not None and value > high)):
        span = f"above 0 and at most {high:g}" if high is not None else "above 0, finite"
        raise OptionError(field, f"must be a number {span}, got {value!r}")
    return float(value)


def one_of(field, value, choices):
    if value not in choices:
        raise OptionError(field, f"must be one of {', '.join(map(str, choices))}, got {value!r}")
    return value


def some_of(field, values, choices):
    """A tuple of names, each one of ``choices``."""
    values = tuple(values)
    unknown = [v for v in values if v not in choices]
    if unknown:
        raise OptionError(field, f"must be some of {', '.join(choices)}, got {unknown[0]!r}")
    return values
