"""The paper's sweep tables: ``[base]``/``[axes]`` of problem values, ``[design]``,
``[evaluate]`` and ``[frontier]``, checked by name (the engine's ``validate`` and
``params`` hooks, :class:`extender.sweeps.SweepHooks`).

``[base]`` takes any :class:`~extender.paper.models.ExtenderProblem` key, ``[axes]``
lists of values of those keys or of ``k_e_max`` (:data:`AXIS_EXTRAS`); ``[design]`` the
options of :func:`extender.paper.design.design`, ``[evaluate]`` what is measured on each
design, and ``[frontier]`` turns on the frontier mode (bisection on the performance
scale s, W_pf → s·W_pf). Unknown keys are refused by name, as
:meth:`ExtenderProblem.from_toml` refuses unknown problem keys.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ...fileio import refuse_unknown
from ..models import DISTURBANCES, ExtenderProblem

__all__ = [
    "AXIS_EXTRAS",
    "TABLES",
    "DesignOptions",
    "EvaluateOptions",
    "FrontierOptions",
    "columns",
    "mode",
    "params",
    "validate",
]

#: Axis (and base) keys beyond ExtenderProblem's fields. ``k_e_max``: the environment's
#: stiffness range [0, k_e_max], N/m, i.e. k_n = k_e_max/2 and k_percent = 100
#: (Sec. 4.2.3: the paper's 0 … 25 000 N/m is k_n = 12 500 N/m ± 100 %).
AXIS_EXTRAS = ("k_e_max",)

#: The option tables of the paper's sweep files (beyond the engine's [base] and [axes]).
TABLES = ("design", "evaluate", "frontier")

_PROBLEM_KEYS = tuple(f.name for f in dataclasses.fields(ExtenderProblem))


def _where(source: str, table: str, key: str | None = None) -> str:
    return f"{source}: [{table}]" + (f" {key}" if key is not None else "")


def _number(where: str, v: object, *, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{where} = {v!r}: expected {'an integer' if integer else 'a number'}")
    if integer and (not float(v).is_integer()):
        raise ValueError(f"{where} = {v!r}: expected an integer")
    if not math.isfinite(float(v)):
        raise ValueError(f"{where} = {v!r}: expected a finite number")
    return float(v)


@dataclass(frozen=True)
class DesignOptions:
    """Options of :func:`extender.paper.design.design` for every point (``[design]``).

    The defaults are ``design()``'s (and ``extender design``'s), so a sweep without a
    ``[design]`` table designs like the paper: 4 iterations, 200 frequencies, order 12.

    Attributes
    ----------
    iterations : int
        D-K iterations after the initial H∞ design (>= 0).
    omega : (float, float, int) or None
        μ grid ``[lo, hi, n]``: lo … hi rad/s, n log-spaced points; None: design()'s
        default (200 points from OMEGA_MIN to 1e5 rad/s).
    mixed : bool
        Real parameters kept real (D-G-K, mixed μ).
    order : int
        States of the reduced controller.
    disturbance : {"actuator", "human"}
        Where the performance input enters.
    measurement : {"one", "two"}
        Measurement set.
    dscale_order : int
        Highest D-scale fit order.
    """

    iterations: int = 4
    omega: tuple[float, float, int] | None = None
    mixed: bool = False
    order: int = 12
    disturbance: str = "actuator"
    measurement: str = "one"
    dscale_order: int = 5

    @classmethod
    def from_table(cls, data: Mapping[str, Any], source: str) -> DesignOptions:
        """Validated options from the ``[design]`` table (errors name the key)."""
        names = tuple(f.name for f in dataclasses.fields(cls))
        refuse_unknown(_where(source, "design"), data, names)
        kw: dict[str, Any] = {}
        for name in ("iterations", "order", "dscale_order"):
            if name in data:
                v = _number(_where(source, "design", name), data[name], integer=True)
                low = 0 if name == "iterations" else 1
                if v < low:
                    raise ValueError(
                        f"{_where(source, 'design', name)} = {data[name]!r}: expected an "
                        f"integer >= {low}"
                    )
                kw[name] = int(v)
        if "omega" in data:
            w = data["omega"]
            where = _where(source, "design", "omega")
            if not (isinstance(w, list) and len(w) == 3):
                raise ValueError(f"{where} = {w!r}: expected [lo, hi, n] (rad/s, rad/s, points)")
            lo, hi = _number(where, w[0]), _number(where, w[1])
            n = _number(where, w[2], integer=True)
            if not (0 < lo < hi and n >= 3):
                raise ValueError(f"{where} = {w!r}: expected 0 < lo < hi and n >= 3")
            kw["omega"] = (lo, hi, int(n))
        if "mixed" in data:
            if not isinstance(data["mixed"], bool):
                raise ValueError(
                    f"{_where(source, 'design', 'mixed')} = {data['mixed']!r}: expected "
                    "true or false"
                )
            kw["mixed"] = data["mixed"]
        for name, choices in (("disturbance", DISTURBANCES), ("measurement", ("one", "two"))):
            if name in data:
                if data[name] not in choices:
                    raise ValueError(
                        f"{_where(source, 'design', name)} = {data[name]!r}: expected one of "
                        f"{list(choices)}"
                    )
                kw[name] = data[name]
        return cls(**kw)


@dataclass(frozen=True)
class EvaluateOptions:
    """What is measured on each design (``[evaluate]``).

    Attributes
    ----------
    intention_omega : float
        Frequency of the human's intention for the spring and wire errors, rad/s (the
        reproduction's 0.5).
    simulate : bool
        Also run both experiments at 1 kHz on the Rust simulator (with friction); the
        linear closed form (:func:`extender.paper.experiments.linear_error`) is always given.
    duration : float or None
        Length of each simulated experiment, s; None: one intention period to settle
        plus two measured (as ``extender reproduce``'s intention sweep).
    """

    intention_omega: float = 0.5
    simulate: bool = False
    duration: float | None = None

    @classmethod
    def from_table(cls, data: Mapping[str, Any], source: str) -> EvaluateOptions:
        """Validated options from the ``[evaluate]`` table (errors name the key)."""
        names = tuple(f.name for f in dataclasses.fields(cls))
        refuse_unknown(_where(source, "evaluate"), data, names)
        kw: dict[str, Any] = {}
        for name in ("intention_omega", "duration"):
            if name in data:
                v = _number(_where(source, "evaluate", name), data[name])
                if not v > 0:
                    raise ValueError(
                        f"{_where(source, 'evaluate', name)} = {data[name]!r}: expected a "
                        f"number > 0 ({'rad/s' if name == 'intention_omega' else 's'})"
                    )
                kw[name] = v
        if "simulate" in data:
            if not isinstance(data["simulate"], bool):
                raise ValueError(
                    f"{_where(source, 'evaluate', 'simulate')} = {data['simulate']!r}: "
                    "expected true or false"
                )
            kw["simulate"] = data["simulate"]
        out = cls(**kw)
        settle = max(2.0, 2 * math.pi / out.intention_omega)
        if out.duration is not None and out.duration <= settle:
            raise ValueError(
                f"{_where(source, 'evaluate', 'duration')} = {out.duration!r}: expected more "
                f"than one intention period ({settle:.3g} s at {out.intention_omega:g} rad/s)"
            )
        return out


@dataclass(frozen=True)
class FrontierOptions:
    """Bisection on the performance scale s, W_pf → s·W_pf (``[frontier]``).

    Per point the largest s whose design reaches μ < 1 (the full controller's upper
    bound, closed loop stable) is bracketed by doubling or halving from ``s_start``
    within [s_min, s_max], then bisected geometrically until s_fail/s_best ≤
    1 + ``tolerance``. s = 1 is the problem's own W_pf (the paper's: 10 % at DC).

    Attributes
    ----------
    s_start, s_min, s_max : float
        First scale tried and the range searched (dimensionless, > 0).
    tolerance : float
        Relative width of the final bracket (dimensionless, > 0).
    """

    s_start: float = 1.0
    s_min: float = 1.0 / 16
    s_max: float = 16.0
    tolerance: float = 0.05

    @classmethod
    def from_table(cls, data: Mapping[str, Any], source: str) -> FrontierOptions:
        """Validated options from the ``[frontier]`` table (errors name the key)."""
        names = tuple(f.name for f in dataclasses.fields(cls))
        refuse_unknown(_where(source, "frontier"), data, names)
        kw = {}
        for name in names:
            if name in data:
                v = _number(_where(source, "frontier", name), data[name])
                if not v > 0:
                    raise ValueError(
                        f"{_where(source, 'frontier', name)} = {data[name]!r}: expected a "
                        "number > 0"
                    )
                kw[name] = v
        out = cls(**kw)
        if not out.s_min <= out.s_start <= out.s_max:
            raise ValueError(
                f"{_where(source, 'frontier')}: s_min, s_start, s_max = {out.s_min!r}, "
                f"{out.s_start!r}, {out.s_max!r}; expected s_min <= s_start <= s_max"
            )
        return out


def _env_range(values: dict[str, Any]) -> dict[str, Any]:
    """Replace ``k_e_max`` by k_n = k_e_max/2, k_percent = 100 (Sec. 4.2.3)."""
    if "k_e_max" not in values:
        return values
    clash = sorted({"k_n", "k_percent"} & set(values))
    if clash:
        raise ValueError(
            f"k_e_max and {clash} both set; expected k_e_max alone (it sets "
            "k_n = k_e_max/2 and k_percent = 100)"
        )
    out = dict(values)
    k = out.pop("k_e_max")
    if not (isinstance(k, float) and k > 0):
        raise ValueError(f"k_e_max = {k!r}: expected a stiffness > 0 N/m")
    out["k_n"], out["k_percent"] = k / 2, 100.0
    return out


def _normalise(where: str, name: str, v: object) -> Any:
    """An axis or base value in its canonical JSON-stable form (floats, tuples of floats).

    ExtenderProblem's own per-field conversion (:meth:`ExtenderProblem.field_value`); the
    checks across fields (ranges, properness) run on each point's whole problem.
    """
    if name == "k_e_max":
        return _number(f"{where} {name}", v)
    try:
        return ExtenderProblem.field_value(name, v)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def params(values: dict[str, Any], where: str) -> dict[str, Any]:
    """One point's problem (``[base]`` with its axis values) as ExtenderProblem fields.

    The engine's ``params`` hook: ``k_e_max`` becomes k_n = k_e_max/2, k_percent = 100,
    and the whole problem is validated (the engine prefixes ``where``, the point).

    Examples
    --------
    >>> p = params({"alpha": 0.2, "k_e_max": 25000.0}, "s.toml: point")
    >>> p["alpha"], p["k_n"], p["k_percent"]
    (0.2, 12500.0, 100.0)
    """
    return dataclasses.asdict(ExtenderProblem(**_env_range(values)))


def mode(options: Mapping[str, Any]) -> str:
    """``"frontier"`` when the options have a ``[frontier]`` table, else ``"grid"``."""
    return "grid" if options.get("frontier") is None else "frontier"


def columns(options: Mapping[str, Any]) -> dict[str, Any]:
    """The engine's ``columns`` hook: every row's ``mode`` (grid or frontier)."""
    return {"mode": options["mode"]}


def validate(
    base: dict[str, Any], axes: dict[str, list[Any]], options: dict[str, Any], source: str
) -> tuple[dict[str, Any], dict[str, list[Any]], dict[str, Any]]:
    """The engine's ``validate`` hook: problem keys in ``[base]``/``[axes]``, the tables.

    Parameters
    ----------
    base, axes : dict
        ``[base]`` and ``[axes]`` as the file gives them (the engine has checked that
        each axis is a non-empty list and not also in ``[base]``).
    options : dict
        The ``[design]``, ``[evaluate]`` and ``[frontier]`` tables the file gives.
    source : str
        The file, for messages.

    Returns
    -------
    base, axes, options
        The values normalised (floats, tuples of floats), and the options as the points
        receive them: ``mode`` and the ``design``, ``evaluate`` and ``frontier`` (None in
        a grid) option dicts.

    Raises
    ------
    ValueError
        An unknown key, a bad value, ``k_e_max`` with ``k_n`` or ``k_percent``, or a base
        problem that fails validation; the message names the file, table and key.
    """
    known = _PROBLEM_KEYS + AXIS_EXTRAS
    refuse_unknown(_where(source, "base"), base, known)
    base = {k: _normalise(_where(source, "base"), k, v) for k, v in base.items()}
    refuse_unknown(_where(source, "axes"), axes, known)
    axes = {
        name: [_normalise(_where(source, "axes"), name, v) for v in values]
        for name, values in axes.items()
    }
    try:  # the base problem alone (each point's is checked by the engine)
        params(base, "")
    except ValueError as err:
        raise ValueError(f"{_where(source, 'base')}: {err}") from None
    frontier = options.get("frontier")
    return (
        base,
        axes,
        {
            "mode": "grid" if frontier is None else "frontier",
            "design": dataclasses.asdict(
                DesignOptions.from_table(options.get("design", {}), source)
            ),
            "evaluate": dataclasses.asdict(
                EvaluateOptions.from_table(options.get("evaluate", {}), source)
            ),
            "frontier": (
                None
                if frontier is None
                else dataclasses.asdict(FrontierOptions.from_table(frontier, source))
            ),
        },
    )
