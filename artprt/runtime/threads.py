"""The runtime's BLAS thread policy: its frame stages run with one BLAS thread, whatever
the caller's environment, and give the caller's count back when they return.

A frame's matrix products are small (a crowd's largest is tens of MFLOP): a second
BLAS thread costs more to wake than it saves, and on a busy machine each product waits
for it to be scheduled, milliseconds for a product one thread does in tens of
microseconds (docs/RUNTIME.md, "Threads"). An engine spreads instances over its own job
threads instead.

Every public stage that multiplies matrices runs inside :func:`runtime_threads`. The count is set when the first
stage in any thread starts and restored when the last one ends, so stages running at
once in several threads never restore each other's setting. threadpoolctl finds the
BLAS that numpy loaded (OpenBLAS, MKL, BLIS, …) among the process's libraries; its
controller is made once and its libraries' counts are set directly (about a
microsecond each, where entering ``threadpool_limits`` costs hundreds).

``set_blas_threads(None)`` leaves BLAS as the caller set it (an engine that manages
threads itself); ``set_blas_threads(n)`` runs stages with n threads.
"""

import threading
from contextlib import contextmanager
from functools import wraps

from threadpoolctl import ThreadpoolController

DEFAULT_BLAS_THREADS = 1

_lock = threading.Lock()
_policy = {"threads": DEFAULT_BLAS_THREADS}
_state = {"depth": 0, "saved": None, "applied": None, "libraries": None}


def set_blas_threads(count):
    """The BLAS thread count the runtime's stages run with: a positive integer (default
    1), or None to leave BLAS alone. Returns the previous setting."""
    if count is not None and (not isinstance(count, int) or isinstance(count, bool) or count < 1):
        raise ValueError(f"blas threads must be a positive integer or None, got {count!r}")
    with _lock:
        previous, _policy["threads"] = _policy["threads"], count
    return previous


def blas_threads():
    """The runtime's setting (see :func:`set_blas_threads`)."""
    return _policy["threads"]


def blas_libraries():
    """The BLAS libraries the policy sets, as threadpoolctl describes them (for records)."""
    return [library.info() for library in _libraries()]


def _libraries():
    if _state["libraries"] is None:
        _state["libraries"] = tuple(ThreadpoolController().select(user_api="blas").lib_controllers)
    return _state["libraries"]


@contextmanager
def runtime_threads():
    """Run the body under the runtime's BLAS thread count (re-entrant, thread-safe)."""
    _enter()
    try:
        yield
    finally:
        _exit()


def _enter():
    with _lock:
        _state["depth"] += 1
        threads = _policy["threads"]
        if _state["depth"] == 1 and threads is not None:
            libraries = _libraries()
            saved = [library.get_num_threads() for library in libraries]
            for library, count in zip(libraries, saved):
                if count != threads:
                    library.set_num_threads(threads)
            _state["saved"], _state["applied"] = saved, threads


def _exit():
    with _lock:
        _state["depth"] -= 1
        saved = _state["saved"]
        if _state["depth"] == 0 and saved is not None:
            for library, count in zip(_libraries(), saved):
                if count != _state["applied"]:
                    library.set_num_threads(count)
            _state["saved"] = None


def staged(method):
    """A stage of the runtime: ``method`` run under :func:`runtime_threads`."""
    @wraps(method)
    def run(*args, **kwargs):
        _enter()
        try:
            return method(*args, **kwargs)
        finally:
            _exit()

    return run
