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
import sys
import threading
import types
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["single_threaded"]

F = TypeVar("F", bound=Callable[..., Any])

# Per thread: each thread sets the limit on its first call in and restores it on its last
# call out, so two threads never interleave one save/restore pair. (The scipy-openblas
# builds here apply a count set from the main thread and ignore one set from another
# thread: the limit is certain on the main thread, where the toolbox's callers run it.)
_local = threading.local()
_lock = threading.Lock()
_controller: Any = None
_modules_seen = -1


def _controller_now() -> Any:
    """The threadpoolctl controller, made again only when Python has imported something.

    It lists the BLAS libraries loaded when it is made (~2 ms: a scan of every loaded
    library), so it is made once and again only after an import (a new extension module
    may bring its own BLAS).
    """
    global _controller, _modules_seen
    with _lock:
        if _controller is None or len(sys.modules) != _modules_seen:
            from threadpoolctl import ThreadpoolController

            _controller = ThreadpoolController()
            _modules_seen = len(sys.modules)
        return _controller


def _enter() -> None:
    """Count a call in on this thread; the first one limits BLAS to one thread."""
    depth = getattr(_local, "depth", 0)
    if depth == 0:
        _local.limiter = _controller_now().limit(limits=1, user_api="blas")
    _local.depth = depth + 1


def _leave() -> None:
    """Count a call out on this thread; the last one restores the caller's setting."""
    _local.depth -= 1
    if _local.depth == 0:
        _local.limiter.restore_original_limits()
        _local.limiter = None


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

    enter, leave = _enter, _leave  # closure cells: the wrapper reads no global (below)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        enter()
        try:
            return fn(*args, **kwargs)
        finally:
            leave()

    # The wrapper is rebuilt with the wrapped function's module globals, so that doctest
    # (which takes a function for its module's only when their globals are the same
    # dict) still finds and runs the examples in the docstring of every wrapped function.
    out = types.FunctionType(
        wrapper.__code__, fn.__globals__, fn.__name__, None, wrapper.__closure__
    )
    return functools.update_wrapper(out, fn)  # type: ignore[return-value]
