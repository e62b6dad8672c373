"""One BLAS thread inside every numerical entry point of the toolbox, whatever the caller's
environment says.

Why: the matrices here are small (at most a few hundred states), where OpenBLAS's threads
buy nothing and cost two things. Speed: on a loaded 2-core machine its spin-waiting made
one SB10AD call on a 3-state plant take 130 ms instead of 5 ms, and ``hinfsyn`` 7-50 s
instead of 0.4-1.2 s. Determinism: a threaded BLAS splits sums differently with the
number of threads, and D-K turns such last-bit differences into different decisions
(which iterate is best, which D order a fit keeps); the same input must give the same
numbers on a busy machine and an idle one, with any ``OPENBLAS_NUM_THREADS``.

:func:`single_threaded` wraps a function so that BLAS runs on one thread while it runs
(threadpoolctl, which also reaches the OpenBLAS that slycot and scipy bring with them);
nested calls (``musyn`` calling ``hinfsyn`` calling ``hinfnorm``) enter the limit once.
The caller's own setting is restored on return.
"""

from __future__ import annotations

import functools
import threading
import types
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["single_threaded"]

F = TypeVar("F", bound=Callable[..., Any])

_state = threading.local()
_controller: Any = None
_lock = threading.Lock()


def _limit() -> Any:
    """threadpoolctl's limit to one BLAS thread, on a controller made once.

    The controller lists the BLAS libraries loaded when it is made; it is made at the
    first call, after the toolbox's modules (and so slycot's and scipy's libraries) are
    imported. Making one per call would cost a scan of every loaded library each time.
    """
    global _controller
    with _lock:
        if _controller is None:
            from threadpoolctl import ThreadpoolController

            _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


def single_threaded(fn: F) -> F:
    """Run ``fn`` with BLAS on one thread (see the module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> from threadpoolctl import threadpool_info
    >>> @single_threaded
    ... def blas_threads():
    ...     return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}
    >>> blas_threads()
    {1}
    """

    state, limit = _state, _limit  # closure cells: the wrapper reads no global (below)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if getattr(state, "depth", 0):
            return fn(*args, **kwargs)
        with limit():
            state.depth = 1
            try:
                return fn(*args, **kwargs)
            finally:
                state.depth = 0

    # The wrapper is rebuilt with the wrapped function's module globals, so that doctest
    # (which takes a function for its module's only when their globals are the same
    # dict) still finds and runs the examples in the docstring of every wrapped function.
    out = types.FunctionType(
        wrapper.__code__, fn.__globals__, fn.__name__, None, wrapper.__closure__
    )
    return functools.update_wrapper(out, fn)  # type: ignore[return-value]
