"""Parameter sweeps on Dask: one point function, a grid of parameters, resumable.

:func:`sweep` runs a point function at every point of a grid (``[axes]`` of a TOML
file, over the shared ``[base]``) as Dask tasks: a local cluster by default, or any
cluster by its scheduler's address. Each point is keyed by a hash of the function's
name, its parameters, the options and the package version, and stored under
``DIR/points/<key>/``, so a re-run computes only what is missing; the rows become
``results.csv`` (and ``results.parquet``). See ``docs/sweep.md``.

The engine knows nothing of what a point computes. The file names the function,
``point = "module:function"``; the function takes plain data (the point's parameters
and the file's option tables) and returns plain data (a row, files as text, a detail
dict). Its module may declare its own tables and their checks
(:class:`~extender.sweeps.spec.SweepHooks`). The paper's design sweep (the trade-off of
Sec. 4.3: grid and frontier) is one such function, :mod:`extender.paper.sweep`, and the
default of a file that names none.

Modules: :mod:`~extender.sweeps.spec` (the TOML, points and keys),
:mod:`~extender.sweeps.point` (one point, on a worker), :mod:`~extender.sweeps.runner`
(Dask, progress, resuming), :mod:`~extender.sweeps.output` (tables).
Dask is imported only when a sweep runs (the ``sweep`` extra).
"""

from __future__ import annotations

from .runner import BLAS_ENV, SweepResult, sweep
from .spec import DEFAULT_POINT, Point, SweepHooks, SweepSpec, load_spec

__all__ = [
    "BLAS_ENV",
    "DEFAULT_POINT",
    "Point",
    "SweepHooks",
    "SweepResult",
    "SweepSpec",
    "load_spec",
    "sweep",
]


#: The paper's option tables, at their 0.1 path for one release (now extender.paper.sweep).
_MOVED = ("DesignOptions", "EvaluateOptions", "FrontierOptions")


def __getattr__(name: str) -> object:
    """The paper's sweep options at their old path, with a DeprecationWarning."""
    if name in _MOVED:
        from .._moved import moved_attribute

        return moved_attribute(__name__, name, "extender.paper.sweep")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
