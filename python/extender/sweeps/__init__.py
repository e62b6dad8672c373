"""The trade-off of Sec. 4.3 as a map: design sweeps (grid and frontier) on Dask.

The paper: "we had to compromise either performance or maximum stiffness of the
environment". :func:`sweep` designs a controller at every point of a grid of problem
values (``[axes]`` of a TOML file, e.g. α and the stiffness range k_e_max) and, in the
frontier mode, finds per point the best performance scale s (W_pf → s·W_pf) that D-K
still brings to μ < 1. Points run as Dask tasks: a local cluster by default, or any
cluster by its scheduler's address. See ``docs/sweep.md``.

Modules: :mod:`~extender.sweeps.spec` (the TOML, points and keys),
:mod:`~extender.sweeps.point` (one point, on a worker), :mod:`~extender.sweeps.runner`
(Dask, progress, resuming), :mod:`~extender.sweeps.output` (tables and the figure).
Dask is imported only when a sweep runs (the ``sweep`` extra).
"""

from __future__ import annotations

from .runner import BLAS_ENV, SweepResult, sweep
from .spec import DesignOptions, EvaluateOptions, FrontierOptions, Point, SweepSpec, load_spec

__all__ = [
    "BLAS_ENV",
    "DesignOptions",
    "EvaluateOptions",
    "FrontierOptions",
    "Point",
    "SweepResult",
    "SweepSpec",
    "load_spec",
    "sweep",
]
