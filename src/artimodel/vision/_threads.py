"""One BLAS thread inside the vision pipeline.

The pipeline makes many small matrix products ((n, 3) x (3, 3), batched 3 x 3 eigen-problems).
OpenBLAS splits each over all cores; on a loaded 2-core machine a (300k, 3) x (3, 3) product took
120 ms multi-threaded and 2 ms on one thread. :func:`single_blas_thread` limits BLAS to one
thread for the duration of a call (threadpoolctl, a scikit-learn dependency; ~10 us per call) and
is a no-op without it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

_CONTROLLER = None
_DEPTH = 0


def _controller():
    global _CONTROLLER
    if _CONTROLLER is None:
        try:
            from threadpoolctl import ThreadpoolController

            _CONTROLLER = ThreadpoolController()
        except Exception:  # noqa: BLE001 - optional speed-up only
            _CONTROLLER = False
    return _CONTROLLER


def single_blas_thread(fn: F) -> F:
    """Decorator: run ``fn`` with BLAS limited to one thread (nested calls limit once)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        global _DEPTH
        ctl = _controller()
        if not ctl or _DEPTH:
            return fn(*args, **kwargs)
        _DEPTH += 1
        try:
            with ctl.limit(limits=1, user_api="blas"):
                return fn(*args, **kwargs)
        finally:
            _DEPTH -= 1

    return wrapper  # type: ignore[return-value]
