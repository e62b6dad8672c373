"""The paper's trade-off of Sec. 4.3 as a map: design sweeps (grid and frontier).

The paper: "we had to compromise either performance or maximum stiffness of the
environment". :func:`evaluate_point` designs a controller at a point of a grid of
problem values (``[axes]`` of a sweep file, e.g. α and the stiffness range k_e_max) and,
in the frontier mode, finds per point the best performance scale s (W_pf → s·W_pf) that
D-K still brings to μ < 1. It is a point function of the generic engine
(:mod:`extender.sweeps`), and the default of a sweep file that names none::

    point = "extender.paper.sweep:evaluate_point"

:data:`SWEEP_HOOKS` tells the engine the paper's tables (``[design]``, ``[evaluate]``,
``[frontier]``), how ``[base]``/``[axes]`` are checked (ExtenderProblem keys and
``k_e_max``), the ``mode`` column and the ``frontier.png`` figure. See ``docs/sweep.md``.

Modules: :mod:`~extender.paper.sweep.options` (the tables), :mod:`~extender.paper.sweep.point`
(one point: design, metrics, frontier bisection), :mod:`~extender.paper.sweep.figure`
(frontier.png).
"""

from __future__ import annotations

from ...sweeps import SweepHooks
from .figure import write_frontier_png, write_outputs
from .options import (
    AXIS_EXTRAS,
    TABLES,
    DesignOptions,
    EvaluateOptions,
    FrontierOptions,
    columns,
    mode,
    params,
    validate,
)
from .point import POINT_FILES, evaluate_point, grid_metrics, performance_bound, scaled_problem

__all__ = [
    "AXIS_EXTRAS",
    "POINT_FILES",
    "SWEEP_HOOKS",
    "DesignOptions",
    "EvaluateOptions",
    "FrontierOptions",
    "evaluate_point",
    "grid_metrics",
    "mode",
    "performance_bound",
    "scaled_problem",
    "write_frontier_png",
]

#: The engine's hooks for the paper's sweep files (:class:`extender.sweeps.SweepHooks`).
SWEEP_HOOKS = SweepHooks(
    tables=TABLES, validate=validate, params=params, columns=columns, outputs=write_outputs
)
