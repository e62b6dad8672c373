"""The options of :func:`extender.robust.dk.musyn`: one frozen, validated dataclass.

What it is for: ``musyn`` had twenty keyword options, passed through by every caller
(the paper's design, the benches, a future ``extender musyn`` command) and listed again by
hand in the checkpoint's fingerprint. :class:`MusynOptions` holds them once: checked when
built (a bad value raises a ``ValueError`` naming the field, the value and what was
expected), hashed field by field into the checkpoint fingerprint
(:func:`extender.robust.dk_checkpoint.fingerprint`), and self-describing
(:meth:`MusynOptions.describe`: name, type, default, help text), so command-line options
can be generated from it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, NamedTuple, TypedDict, get_type_hints

import numpy as np

from .dfit import METHODS as DFIT_METHODS

__all__ = ["MusynKeywords", "MusynOptions", "OptionField"]


def _opt(default: Any, help: str, *, fingerprint: bool = True) -> Any:
    """A MusynOptions field: its default, its help text (units included) and whether it
    joins the checkpoint fingerprint (False: the option does not change a chain's path,
    so a checkpoint stays valid when it changes)."""
    return field(default=default, metadata={"help": help, "fingerprint": fingerprint})


def _integer(name: str, v: Any, lo: int, hi: int | None = None) -> int:
    """``v`` as an int in [lo, hi]; bools and floats refused (True is not 1 iteration)."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        ok = False
    else:
        ok = bool(lo <= v and (hi is None or v <= hi))
    if not ok:
        want = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
        raise ValueError(f"{name} is {v!r}; expected {want}")
    return int(v)


def _number(name: str, v: Any, lo: float, hi: float, what: str, *, lo_open: bool = True) -> float:
    """``v`` as a finite float in (lo, hi] (or [lo, hi]); bools refused."""
    ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
    if ok:
        x = float(v)
        ok = math.isfinite(x) and (lo < x if lo_open else lo <= x) and x <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ValueError(f"{name} is {v!r}; expected {what} in {left}{lo:g}, {hi:g}]")
    return float(v)


def _boolean(name: str, v: Any) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} is {v!r}; expected True or False")
    return bool(v)


def _omega(v: Any) -> tuple[float, ...] | None:
    """The grid as a tuple of floats (exact: float64 round-trips through Python floats),
    so the frozen options stay hashable and comparable."""
    if v is None:
        return None
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"omega is {v!r}; expected frequencies in rad/s") from None
    if arr.ndim != 1 or arr.size < 3 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(
            f"omega has shape {arr.shape}; expected at least 3 finite frequencies > 0 (rad/s)"
        )
    return tuple(float(x) for x in arr)


def _starts(v: Any) -> tuple[float, ...]:
    """The initial scalings, each finite and > 0, distinct."""
    try:
        vals = tuple(float(c) for c in v)
    except (TypeError, ValueError):
        raise ValueError(
            f"starts is {v!r}; expected a sequence of positive numbers (initial D scalings)"
        ) from None
    if not vals or any(not math.isfinite(c) or c <= 0 for c in vals):
        raise ValueError(
            f"starts is {v!r}; expected a non-empty sequence of finite numbers > 0 "
            "(initial D scalings of the uncertainty blocks; 1 is D = I)"
        )
    if len(set(vals)) != len(vals):
        raise ValueError(f"starts is {v!r}; expected distinct values")
    return vals


class OptionField(NamedTuple):
    """One option of :class:`MusynOptions` as :meth:`MusynOptions.describe` lists it."""

    name: str
    #: the resolved type hint, e.g. ``int``, ``float | None``, ``tuple[float, ...]``
    type: Any
    default: Any
    #: one paragraph: meaning and units
    help: str
    #: allowed values of a string option, else None
    choices: tuple[str, ...] | None
    #: whether it joins the checkpoint fingerprint
    fingerprint: bool


@dataclass(frozen=True)
class MusynOptions:
    """What :func:`~extender.robust.dk.musyn` computes: every plain-data option, checked.

    Options against call arguments: an option is a plain value that decides the numbers
    of the run (so it can be hashed into the checkpoint, written to a file and given on a
    command line). Four things stay arguments of ``musyn`` itself: ``accept`` and
    ``score`` are Python callables (not data: neither hashable by content nor expressible
    as a command-line value; the fingerprint records only whether each is given), and
    ``progress`` and ``checkpoint`` say how one run is observed and where it is saved,
    not what it computes (the same options with another checkpoint path are the same
    problem).

    Every field is validated on construction: a bad value raises ``ValueError`` naming
    the field, the value and what was expected; booleans are refused where numbers are
    expected. ``omega`` and ``starts`` are stored as tuples of floats (exact copies of the
    given values), so options are hashable and compare by value; any sequence or 1-D
    array is accepted and converted (typed callers pass ``tuple(...)``). Change one option of
    existing ones with :func:`dataclasses.replace`. :meth:`describe` lists the fields with
    their types, defaults and help texts (for generating command-line options).

    Attributes
    ----------
    iterations : int
        D-K iterations after the initial H∞ design (>= 0).
    dscale_order : int
        Highest order of each rational D fit.
    omega : tuple of float or None
        μ frequency grid, rad/s; None: :func:`~extender.robust.dk.default_omega`.
    mixed : bool
        Keep real blocks real in the μ-step (D-G bound).
    gscales : bool
        With ``mixed``: D-G-K (G-scales in the K-step).
    fit_tol : float
        Relative tolerance of the D fits.
    stop_tol : float
        Relative improvement of the best μ that counts as progress.
    patience : int
        Iterations without progress before the run stops.
    gamma_tol : float
        Relative tolerance of each H∞ γ search.
    band_weight : float or None
        |w(0)| of the K-step's low-edge weight; None or 1: off.
    gamma_relax : float
        Smallest relative γ relaxation for a rejected controller.
    starts : tuple of float
        Initial scalings of the D-K chains.
    start_iterations : int
        D-K iterations of each start before the best chain is chosen.
    dfit_method : str
        The D fits' refinement, ``"batch"`` or ``"trf"``.
    slicot_fits : bool
        Also offer SLICOT SB10YD's fit of every D (complex poles and zeros) in each
        D-step; kept when its certified bound is the lowest.
    use_parallel : bool or None
        Run the start chains in worker processes (bit-identical to the serial run);
        None (default): in forked workers where that is safe, else serially.
    final_gamma_tol : float or None
        γ tolerance of the polish of the returned iterate's K-step; None: no polish.

    The help texts (:meth:`describe`) and :func:`~extender.robust.dk.musyn` say more.

    Examples
    --------
    >>> from dataclasses import replace
    >>> opts = MusynOptions(iterations=2, starts=(1.0,))
    >>> replace(opts, iterations=0).iterations, opts.starts
    (0, (1.0,))
    >>> MusynOptions(patience=True)
    Traceback (most recent call last):
    ...
    ValueError: patience is True; expected an integer >= 1
    >>> [f.name for f in MusynOptions.describe()][:3]
    ['iterations', 'dscale_order', 'omega']
    """

    iterations: int = _opt(
        4,
        "D-K iterations after the initial H∞ design (>= 0); the history has iterations + 1 "
        "entries. Not fingerprinted: a checkpoint resumes with more iterations.",
        fingerprint=False,
    )
    dscale_order: int = _opt(5, "Highest order of each rational D-scale fit (0-20).")
    omega: tuple[float, ...] | None = _opt(
        None,
        "μ frequency grid, rad/s (>= 3 finite values > 0); default "
        "default_omega(): 200 points log-spaced on [1e-2, 1e5].",
    )
    mixed: bool = _opt(
        False,
        "Keep real blocks real in the μ-step (D-G upper bound); otherwise they are "
        "analysed as complex.",
    )
    gscales: bool = _opt(
        True,
        "With mixed=True and a real block: D-G-K, the K-steps run on the G-scaled plant; "
        "False: D-K with the mixed bound's D only. Ignored otherwise.",
    )
    fit_tol: float = _opt(
        0.05, "Relative tolerance of the D fits, dimensionless in (0, 1] (0.05 = 5 %)."
    )
    stop_tol: float = _opt(
        1e-3,
        "An iteration improves when it lowers the best μ upper peak by at least this "
        "relative amount, in [0, 1].",
    )
    patience: int = _opt(
        2, "Stop after this many consecutive iterations without improvement (>= 1)."
    )
    gamma_tol: float = _opt(
        1e-3, "Relative tolerance of each H∞ γ search and its verification, in (0, 1]."
    )
    band_weight: float | None = _opt(
        0.9,
        "|w(0)| of the K-step's low-edge weight w(s) = (s + a ω_c)/(s + ω_c), "
        "ω_c = min(omega)/10, switched on once μ at min(omega) is within 1 % of its "
        "peak; in (0, 1]; None or 1 disables it.",
    )
    gamma_relax: float = _opt(
        0.01,
        "Smallest relative γ relaxation tried for a controller that accept() rejects "
        "(then 3× and 10× it), in (0, 0.1].",
    )
    starts: tuple[float, ...] = _opt(
        (1.0, 0.6, 1.7),
        "Initial scalings (distinct, finite, > 0): each runs its own D-K chain whose "
        "first K-step scales every uncertainty block by D = c (1: plain H∞); the best "
        "chain after start_iterations continues. Each chain's checkpoint fingerprint "
        "holds its own c.",
        fingerprint=False,
    )
    start_iterations: int = _opt(
        2,
        "D-K iterations each start runs before the best chain is chosen (>= 0). Not "
        "fingerprinted: it does not change any chain's path.",
        fingerprint=False,
    )
    dfit_method: str = _opt(
        "batch",
        "The D fits' refinement: 'batch' (all blocks' starts in one projected "
        "Levenberg-Marquardt batch, the default) or 'trf' (scipy trust-region, ~13× "
        "slower).",
    )

    slicot_fits: bool = _opt(
        True,
        "Each D-step also fits every block's D at dscale_order by SLICOT SB10YD "
        "(complex poles and zeros allowed, the fit of MATLAB's μ-Tools and dkpy) and "
        "keeps it when its scaled loop's certified H∞ bound is the lowest of the "
        "candidates (ties go to the real-corner fits). On dkpy's Mackenroth aircraft "
        "it took μ from 0.9851 to 0.9782 (dkpy: 0.9776); False: real-corner fits only.",
    )

    use_parallel: bool | None = _opt(
        None,
        "Run the start chains (starts) in worker processes, one per other usable CPU, "
        "each on one BLAS thread, this process taking its share; the numbers are the "
        "serial run's to the bit (which process steps a chain changes none of its "
        "arithmetic). None (default): forked workers where a fork is safe (two or more "
        "usable CPUs, this process runs no other thread and is not a daemon, accept and "
        "score picklable), else serially; on p325 the start phase takes the time of its "
        "longest pair of chains. True: forked where safe, else spawned (a spawned worker "
        "imports the toolbox, ~2 s of CPU); False: serially, as MATLAB's musynOptions "
        "UseParallel default. Not fingerprinted: it does not change the numbers.",
        fingerprint=False,
    )
    final_gamma_tol: float | None = _opt(
        1e-6,
        "Relative γ tolerance of the final polish: after the chain's best iterate is "
        "chosen, its K-step is solved again on the same D-scaled plant at this tolerance "
        "and the polished controller is returned when its closed loop is stable and its "
        "μ (the same μ-step sweep) is not higher (with score: nor its score), in (0, 1]; "
        "None, or a value >= gamma_tol, disables it. Why: a converged D-K loop's μ sits "
        "within rounding of its last γ, which gamma_tol (1e-3) leaves up to 0.1 % above "
        "γ_opt; gamma_tol 1e-4 in every K-step cost 1.25x on p325, the polish one K-step "
        "and one μ-step (MATLAB's musyn likewise refines its last step). On dkpy's "
        "Mackenroth aircraft it took μ from 0.978249 to 0.977593 (dkpy: 0.977601; 1e-4: "
        "0.977654, above dkpy's; 1e-5: 0.977595; 1e-7: 0.977592, so 1e-6 is where the gain "
        "ends). Full-order K-steps only (a fixed order or structure is not polished, nor "
        "a given init). Not fingerprinted: it does not change any chain's path.",
        fingerprint=False,
    )

    def __post_init__(self) -> None:
        # frozen: the normalised values are set through object.__setattr__
        checked: dict[str, Any] = {
            "iterations": _integer("iterations", self.iterations, 0),
            "dscale_order": _integer("dscale_order", self.dscale_order, 0, 20),
            "omega": _omega(self.omega),
            "mixed": _boolean("mixed", self.mixed),
            "gscales": _boolean("gscales", self.gscales),
            "fit_tol": _number("fit_tol", self.fit_tol, 0.0, 1.0, "a relative tolerance"),
            "stop_tol": _number(
                "stop_tol", self.stop_tol, 0.0, 1.0, "a relative improvement", lo_open=False
            ),
            "patience": _integer("patience", self.patience, 1),
            "gamma_tol": _number("gamma_tol", self.gamma_tol, 0.0, 1.0, "a relative tolerance"),
            "gamma_relax": _number("gamma_relax", self.gamma_relax, 0.0, 0.1, "a relative margin"),
            "starts": _starts(self.starts),
            "start_iterations": _integer("start_iterations", self.start_iterations, 0),
            "slicot_fits": _boolean("slicot_fits", self.slicot_fits),
            "use_parallel": (
                None if self.use_parallel is None else _boolean("use_parallel", self.use_parallel)
            ),
        }
        if self.band_weight is not None:
            checked["band_weight"] = _number(
                "band_weight", self.band_weight, 0.0, 1.0, "a number (or None)"
            )
        if self.final_gamma_tol is not None:
            checked["final_gamma_tol"] = _number(
                "final_gamma_tol", self.final_gamma_tol, 0.0, 1.0, "a relative tolerance (or None)"
            )
        if not isinstance(self.dfit_method, str) or self.dfit_method not in DFIT_METHODS:
            raise ValueError(f"dfit_method is {self.dfit_method!r}; expected one of {DFIT_METHODS}")
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @property
    def band_weight_dc(self) -> float:
        """|w(0)| of the low-edge weight, 1.0 when it is off (``band_weight`` None)."""
        return 1.0 if self.band_weight is None else float(self.band_weight)

    def fingerprint_fields(self) -> dict[str, Any]:
        """The fields that decide a D-K chain's numbers, as JSON values (what the
        checkpoint fingerprint hashes): every field whose metadata says so."""
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.metadata["fingerprint"]:
                v = getattr(self, f.name)
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def describe(cls) -> list[OptionField]:
        """Every option with its type hint, default, help text and allowed values, in
        declaration order (e.g. to generate ``argparse`` options)."""
        hints = get_type_hints(cls)
        out = []
        for f in fields(cls):
            default = None if f.default is MISSING else f.default
            choices = DFIT_METHODS if f.name == "dfit_method" else None
            out.append(
                OptionField(
                    name=f.name,
                    type=hints[f.name],
                    default=default,
                    help=str(f.metadata["help"]),
                    choices=choices,
                    fingerprint=bool(f.metadata["fingerprint"]),
                )
            )
        return out


class MusynKeywords(TypedDict, total=False):
    """The keyword form of :class:`MusynOptions` (``musyn(..., iterations=2)``), for type
    checkers; a test keeps its keys equal to the dataclass's fields."""

    iterations: int
    dscale_order: int
    omega: Any
    mixed: bool
    gscales: bool
    fit_tol: float
    stop_tol: float
    patience: int
    gamma_tol: float
    band_weight: float | None
    gamma_relax: float
    starts: Sequence[float]
    start_iterations: int
    dfit_method: str
    slicot_fits: bool
    use_parallel: bool | None
    final_gamma_tol: float | None
