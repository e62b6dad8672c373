"""The sweep's TOML: its tables, their validation, the points and their keys.

A sweep file has ``[base]`` (any :class:`~extender.paper.models.ExtenderProblem` key),
``[axes]`` (lists of values of those keys, or ``k_e_max``), ``[design]`` (the options
of :func:`extender.paper.design.design`), and optionally ``[evaluate]`` (what is measured on
each design) and ``[frontier]`` (turns on the frontier mode: bisection on the
performance scale s, W_pf → s·W_pf). Unknown tables and keys are refused by name, as
:meth:`ExtenderProblem.from_toml` refuses unknown problem keys.

Every point is keyed by a hash of the base problem, its axis values, the design,
evaluation and frontier options and the package version (:func:`point_key`), so a
re-run finds the points already done and a changed option or a new version never
reuses a stale result.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..paper.models import DISTURBANCES, ExtenderProblem

__all__ = [
    "AXIS_EXTRAS",
    "DesignOptions",
    "EvaluateOptions",
    "FrontierOptions",
    "Point",
    "SweepSpec",
    "load_spec",
    "point_key",
]

#: Axis (and base) keys beyond ExtenderProblem's fields. ``k_e_max``: the environment's
#: stiffness range [0, k_e_max], N/m, i.e. k_n = k_e_max/2 and k_percent = 100
#: (Sec. 4.2.3: the paper's 0 … 25 000 N/m is k_n = 12 500 N/m ± 100 %).
AXIS_EXTRAS = ("k_e_max",)

_TABLES = ("base", "axes", "design", "evaluate", "frontier")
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


def _refuse_unknown(where: str, data: Mapping[str, Any], known: tuple[str, ...]) -> None:
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; expected some of {sorted(known)}")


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
        _refuse_unknown(_where(source, "design"), data, names)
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
        _refuse_unknown(_where(source, "evaluate"), data, names)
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
        _refuse_unknown(_where(source, "frontier"), data, names)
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


@dataclass(frozen=True)
class Point:
    """One point of the sweep.

    Attributes
    ----------
    index : int
        Position in the grid (axes varied last-fastest, in the file's order).
    key : str
        :func:`point_key`: the directory name under ``DIR/points/``.
    axes : dict
        This point's axis values (numbers, or tuples for coefficient keys).
    problem : ExtenderProblem
        The base problem with the axis values applied.
    """

    index: int
    key: str
    axes: dict[str, Any]
    problem: ExtenderProblem


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep file (see the module docstring for its tables)."""

    base: dict[str, Any]
    axes: dict[str, list[Any]]
    design: DesignOptions = field(default_factory=DesignOptions)
    evaluate: EvaluateOptions = field(default_factory=EvaluateOptions)
    frontier: FrontierOptions | None = None
    source: str = "<sweep>"

    @property
    def mode(self) -> str:
        """``"frontier"`` when a ``[frontier]`` table is given, else ``"grid"``."""
        return "grid" if self.frontier is None else "frontier"

    def base_problem(self) -> ExtenderProblem:
        """The base problem alone (validated)."""
        return _problem(self.base, {}, self.source)

    def points(self) -> list[Point]:
        """Every point: the Cartesian product of the axes, keyed (see :func:`point_key`)."""
        base = dataclasses.asdict(self.base_problem())
        names = list(self.axes)
        out = []
        for i, values in enumerate(itertools.product(*(self.axes[n] for n in names))):
            axes = dict(zip(names, values, strict=True))
            problem = _problem(self.base, axes, self.source)
            key = point_key(base, axes, self.options(), _version())
            out.append(Point(index=i, key=key, axes=axes, problem=problem))
        return out

    def options(self) -> dict[str, Any]:
        """Design, evaluation and frontier options as one JSON-able dict (hashed)."""
        return {
            "mode": self.mode,
            "design": dataclasses.asdict(self.design),
            "evaluate": dataclasses.asdict(self.evaluate),
            "frontier": None if self.frontier is None else dataclasses.asdict(self.frontier),
        }


def _version() -> str:
    from .._version import __version__

    return __version__


def point_key(
    base: Mapping[str, Any], axes: Mapping[str, Any], options: Mapping[str, Any], version: str
) -> str:
    """The point's key: 16 hex digits of SHA-256 over its canonical JSON description.

    Canonical: sorted keys, floats in ``repr`` (round-trip exact), tuples as lists, so
    the same point gives the same key in any process and on any machine.

    Examples
    --------
    >>> a = point_key({"alpha": 0.1}, {"k_e_max": 25000.0}, {"mode": "grid"}, "0.1.0")
    >>> a == point_key({"alpha": 0.1}, {"k_e_max": 25000.0}, {"mode": "grid"}, "0.1.0")
    True
    >>> a == point_key({"alpha": 0.1}, {"k_e_max": 25000.0}, {"mode": "grid"}, "0.2.0")
    False
    >>> len(a)
    16
    """
    doc = {"base": base, "axes": axes, "options": options, "version": version}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _env_range(values: dict[str, Any], where: str) -> dict[str, Any]:
    """Replace ``k_e_max`` by k_n = k_e_max/2, k_percent = 100 (Sec. 4.2.3)."""
    if "k_e_max" not in values:
        return values
    clash = sorted({"k_n", "k_percent"} & set(values))
    if clash:
        raise ValueError(
            f"{where}: k_e_max and {clash} both set; expected k_e_max alone (it sets "
            "k_n = k_e_max/2 and k_percent = 100)"
        )
    out = dict(values)
    k = out.pop("k_e_max")
    if not (isinstance(k, float) and k > 0):
        raise ValueError(f"{where}: k_e_max = {k!r}: expected a stiffness > 0 N/m")
    out["k_n"], out["k_percent"] = k / 2, 100.0
    return out


def _problem(base: dict[str, Any], axes: dict[str, Any], source: str) -> ExtenderProblem:
    where = f"{source}: point {axes}" if axes else _where(source, "base")
    values = _env_range(base | axes, where)
    try:
        return ExtenderProblem(**values)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def _normalise(where: str, name: str, v: object) -> Any:
    """An axis or base value in its canonical JSON-stable form (floats, tuples of floats).

    ExtenderProblem's own per-field conversion (bool, number, coefficient list); the
    checks across fields (ranges, properness) run on each point's whole problem.
    """
    if name == "k_e_max":
        return _number(f"{where} {name}", v)
    default = ExtenderProblem.__dataclass_fields__[name].default
    try:
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise ValueError(f"ExtenderProblem.{name} = {v!r}: expected true or false")
            return v
        if name.endswith(("_num", "_den")):
            return ExtenderProblem._coeffs(name, v)
        return ExtenderProblem._number(name, v)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def spec_from_dict(data: Mapping[str, Any], source: str = "<sweep>") -> SweepSpec:
    """A :class:`SweepSpec` from the parsed TOML tables (validated; errors name the key)."""
    _refuse_unknown(source, data, _TABLES)
    for table in _TABLES:
        if table in data and not isinstance(data[table], dict):
            raise ValueError(f"{source}: {table} = {data[table]!r}: expected a [{table}] table")
    known = _PROBLEM_KEYS + AXIS_EXTRAS
    base_in = data.get("base", {})
    _refuse_unknown(_where(source, "base"), base_in, known)
    base = {k: _normalise(_where(source, "base"), k, v) for k, v in base_in.items()}
    axes_in = data.get("axes", {})
    _refuse_unknown(_where(source, "axes"), axes_in, known)
    axes: dict[str, list[Any]] = {}
    for name, values in axes_in.items():
        where = _where(source, "axes", name)
        if not (isinstance(values, list) and values):
            raise ValueError(f"{where} = {values!r}: expected a non-empty list of values")
        if name in base:
            raise ValueError(f"{where}: also set in [base]; expected each key in one table")
        axes[name] = [_normalise(_where(source, "axes"), name, v) for v in values]
        if len(set(map(repr, axes[name]))) != len(axes[name]):
            raise ValueError(f"{where} = {values!r}: expected distinct values")
    spec = SweepSpec(
        base=base,
        axes=axes,
        design=DesignOptions.from_table(data.get("design", {}), source),
        evaluate=EvaluateOptions.from_table(data.get("evaluate", {}), source),
        frontier=(
            FrontierOptions.from_table(data["frontier"], source) if "frontier" in data else None
        ),
        source=source,
    )
    spec.points()  # every point's problem is valid (the error names the point and field)
    return spec


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep TOML file.

    Raises
    ------
    ValueError
        Not valid TOML, an unknown table or key, or a value that fails validation; the
        message names the file, the table, the key and what was expected.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
    >>> _ = p.write_text("[axes]\\nalpha = [0.1, 0.2]\\nk_e_max = [1e4, 2.5e4]\\n")
    >>> spec = load_spec(p)
    >>> spec.mode, [pt.problem.k_n for pt in spec.points()]
    ('grid', [5000.0, 12500.0, 5000.0, 12500.0])
    >>> _ = p.write_text("[axes]\\nalpah = [0.1]\\n")
    >>> load_spec(p)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: ...s.toml: [axes]: unknown key(s) ['alpah']; expected some of [...]
    """
    import tomllib

    path = Path(path)
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
    return spec_from_dict(data, str(path))
