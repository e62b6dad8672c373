"""Point functions that are not the paper's, for tests/test_sweep.py: the engine alone.

Importable as ``sweep_points`` from the tests (pytest puts ``tests/`` on ``sys.path``,
and the local Dask cluster's worker processes start with the same path).
"""

from __future__ import annotations

import json
from typing import Any

from extender.fileio import refuse_unknown
from extender.sweeps import SweepHooks

#: Not callable: a sweep file naming ``sweep_points:NOT_CALLABLE`` is refused.
NOT_CALLABLE = 3


def power(params: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """``y = x ** p`` and ``label``: a row, one file, a detail; raises for x < 0."""
    x, p = params["x"], options["power"]["p"]
    if x < 0:
        raise ValueError(f"x = {x!r}: expected x >= 0")
    y = x**p
    row = {"y": y, "label": params.get("label", "")}
    return {"row": row, "files": {"y.json": json.dumps({"y": y})}, "detail": {"p": p}}


def copy(params: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The same parameters and options as :func:`power`, another function (another key)."""
    return power(params, options)


def _validate(
    base: dict[str, Any], axes: dict[str, list[Any]], options: dict[str, Any], source: str
) -> tuple[dict[str, Any], dict[str, list[Any]], dict[str, Any]]:
    table = options.get("power", {})
    refuse_unknown(f"{source}: [power]", table, ("p",))
    p = table.get("p", 2)
    if not isinstance(p, int) or p < 1:
        raise ValueError(f"{source}: [power] p = {p!r}: expected an integer >= 1")
    return base, axes, {"power": {"p": p}}


def _params(values: dict[str, Any], where: str) -> dict[str, Any]:
    if "x" not in values:
        raise ValueError("x is not set; expected x in [base] or [axes]")
    return values


SWEEP_HOOKS = SweepHooks(tables=("power",), validate=_validate, params=_params)
