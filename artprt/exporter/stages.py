"""Where a long job's time goes: seconds per named stage, for the export report.

Stages nest (the block search fits models inside it), so each stage is charged only
its own time: a stage entered inside another is taken out of the outer one, and the
stages add up to the time they cover. A stage entered again adds to its total.
"""

import time
from contextlib import contextmanager


class StageTimes:
    """``with times("bake"): ...`` adds the block's own seconds to ``times.seconds["bake"]``."""

    def __init__(self):
        self.seconds = {}
        self._inner = [0.0]  # per open stage: seconds of the stages inside it so far

    @contextmanager
    def __call__(self, name):
        start = time.perf_counter()
        self._inner.append(0.0)
        try:
            yield
        finally:
            elapsed = time.perf_counter() - start
            inner = self._inner.pop()
            self.seconds[name] = self.seconds.get(name, 0.0) + elapsed - inner
            self._inner[-1] += elapsed

    def rounded(self, digits=3):
        return {name: round(seconds, digits) for name, seconds in self.seconds.items()}


@contextmanager
def untimed(name):
    """What a stage is when no one times it."""
    yield


def stage_clock(times):
    """``times`` itself, or :func:`untimed` for None: a function's optional ``times=``."""
    return untimed if times is None else times
