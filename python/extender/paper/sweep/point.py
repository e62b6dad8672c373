"""One point of the paper's sweep: a design (grid) or a bisection of designs (frontier).

:func:`evaluate_point` is the point function (``point =
"extender.paper.sweep:evaluate_point"``, the default of a sweep file that names none).
It takes plain data (the point's problem as ExtenderProblem fields and the options of
:func:`~extender.paper.sweep.options.validate`) and returns plain data: the row of
results and the text of the point's controller files. It never raises: a failure is a
row with ``status = "failed"`` and the reason.

Deterministic: the D-K iteration's only random draws are seeded (robust.mu) and no state
survives between points; the engine pins BLAS to one thread around the call, so a point
gives the same numbers on any worker.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from ..models import ExtenderProblem

__all__ = ["POINT_FILES", "evaluate_point", "grid_metrics", "performance_bound", "scaled_problem"]

#: Controller files stored per point (what ``write_design`` writes, without figures).
POINT_FILES = ("controller_full.json", "controller_reduced.json", "design.json")


def scaled_problem(problem: Any, s: float) -> Any:
    """The problem with W_pf scaled by s (Eq. 12: W_pf → s·W_pf), the frontier's knob.

    Examples
    --------
    >>> from extender.paper.models import ExtenderProblem
    >>> scaled_problem(ExtenderProblem(), 0.5).Wpf_num
    (180.0,)
    """
    return dataclasses.replace(problem, Wpf_num=tuple(s * c for c in problem.Wpf_num))


def performance_bound(problem: Any, s: float) -> float:
    """What μ < 1 at scale s guarantees at DC: |f_h − α f_e|/|d| < 1/|s W_pf(0)| (ratio).

    Examples
    --------
    >>> from extender.paper.models import ExtenderProblem
    >>> round(performance_bound(ExtenderProblem(), 1.0), 6)   # the paper's 10 %
    0.1
    """
    w0 = abs(complex(np.squeeze(problem.tf("Wpf")(0))))
    return 1.0 / (s * w0) if s > 0 and w0 > 0 else math.inf


def _design(problem: Any, opts: dict[str, Any]) -> Any:
    from ..design import design

    w = opts["omega"]
    omega = None if w is None else np.logspace(math.log10(w[0]), math.log10(w[1]), int(w[2]))
    return design(
        problem,
        measurement=opts["measurement"],
        iterations=opts["iterations"],
        order=opts["order"],
        omega=omega,
        dscale_order=opts["dscale_order"],
        mixed=opts["mixed"],
        progress=False,
        disturbance=opts["disturbance"],
    )


def _files_and_metrics(
    result: Any, evaluate: dict[str, Any]
) -> tuple[dict[str, str], dict[str, Any]]:
    """The design's controller files as text, and its metrics (:func:`grid_metrics`).

    The files are written to a private temporary directory (the worker's own disk) and
    returned as text: the client stores them.
    """
    from ..design import write_design

    with tempfile.TemporaryDirectory(prefix="extender-point-") as tmp:
        write_design(result, tmp, figures=False)
        files = {name: (Path(tmp) / name).read_text() for name in POINT_FILES}
        return files, grid_metrics(result, Path(tmp), evaluate)


def grid_metrics(result: Any, directory: Path, evaluate: dict[str, Any]) -> dict[str, Any]:
    """The row's results for one design: μ, orders, K(0), spring and wire errors.

    Spring and wire errors are the paper's two experiments (4 000 and 20 000 N/m, 20 N
    intention at ``evaluate["intention_omega"]`` rad/s) from the linear closed form
    (:func:`~extender.paper.experiments.linear_error`) of the reduced controller, the one the
    runtime runs; with ``evaluate["simulate"]`` also at 1 kHz on the simulator, with the
    exported controller in ``directory`` (what ``write_design`` wrote).
    """
    import json

    from ..experiments import EXPERIMENTS, linear_error, run_experiment, static_error

    K = result.K_reduced
    problem = result.problem
    k0 = complex(np.squeeze(K(1e-9j)))  # as reproduce: DC, or just above an integrator
    design_json = json.loads((directory / "design.json").read_text())
    row: dict[str, Any] = {
        "mu_upper": float(result.mu_full.peak_upper),
        "mu_lower": float(result.mu_full.peak_lower),
        "mu_omega_peak": float(result.mu_full.omega_peak),
        "order_full": int(result.K_full.nstates),
        "mu_reduced_upper": float(result.mu_reduced.peak_upper),
        "mu_reduced_lower": float(result.mu_reduced.peak_lower),
        "order_reduced": int(K.nstates),
        "stable_full": bool(result.stable_full),
        "stable_reduced": bool(result.stable_reduced),
        "sampled_rho_reduced": float(design_json["sampled_rho_reduced"]),
        "K0": k0.real,
        "static_error": static_error(k0, alpha=problem.alpha),
        "dk_stopped": result.synthesis.stopped,
    }
    om = float(evaluate["intention_omega"])
    for name in ("spring", "wire"):
        spec = EXPERIMENTS[name]
        row[f"{name}_error_linear"] = linear_error(
            K, om, spec["stiffness"], one_sided=spec["one_sided"], problem=problem
        )
    if evaluate["simulate"]:
        from ...export import load_controller

        ctrl = load_controller(directory / "controller_reduced.json")
        settle = max(2.0, 2 * math.pi / om)
        duration = evaluate["duration"] or settle + 2 * 2 * math.pi / om
        for name in ("spring", "wire"):
            r = run_experiment(
                ctrl, name, alpha=problem.alpha, duration=duration, omega=om, settle=settle
            )
            row[f"{name}_error_sim"] = r.error
            row[f"{name}_stable_sim"] = r.stable
    bad = [k for k, v in row.items() if isinstance(v, float) and math.isnan(v)]
    if bad:
        raise ArithmeticError(f"results {bad} are NaN; expected finite values")
    return row


def _feasible(result: Any) -> bool:
    """μ < 1 (full controller's upper bound) with a stable closed loop."""
    return bool(result.stable_full and result.mu_full.peak_upper < 1.0)


def _frontier(problem: Any, design: dict[str, Any], fr: dict[str, Any]) -> tuple[Any, dict]:
    """Largest s with μ < 1: bracket by ×2 / ÷2 from s_start, then geometric bisection.

    Returns the design at s_best (or at the smallest s tried when none is feasible) and
    the search's summary. D-K is a local method, so μ(s) need not be monotone; the
    bracket is what was measured: feasible at s_best, infeasible at s_fail.
    """
    steps: list[dict[str, Any]] = []
    designs: dict[float, Any] = {}

    def trial(s: float) -> bool:
        t0 = time.perf_counter()
        res = _design(scaled_problem(problem, s), design)
        designs[s] = res
        ok = _feasible(res)
        steps.append({
            "s": s, "mu_upper": float(res.mu_full.peak_upper),
            "mu_lower": float(res.mu_full.peak_lower), "stable": bool(res.stable_full),
            "feasible": ok, "seconds": time.perf_counter() - t0,
        })  # fmt: skip
        return ok

    lo: float | None = None  # largest feasible s
    hi: float | None = None  # smallest infeasible s
    s = fr["s_start"]
    while True:  # bracket
        if trial(s):
            lo = s
            if hi is not None or s >= fr["s_max"]:
                break
            s = min(2 * s, fr["s_max"])
        else:
            hi = s
            if lo is not None or s <= fr["s_min"]:
                break
            s = max(s / 2, fr["s_min"])
    while lo is not None and hi is not None and hi / lo > 1 + fr["tolerance"]:
        s = math.sqrt(lo * hi)  # bisection in log s: the scale is a ratio
        if trial(s):
            lo = s
        else:
            hi = s
    at = lo if lo is not None else min(designs)
    summary = {
        "s_best": math.nan if lo is None else lo,
        "s_fail": math.nan if hi is None else hi,
        "performance_bound": math.nan if lo is None else performance_bound(problem, lo),
        "at_s": at,
        "designs": len(steps),
    }
    return designs[at], {"summary": summary, "steps": steps}


def evaluate_point(params: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """Compute one point of the paper's sweep (grid or frontier); never raises.

    Parameters
    ----------
    params : dict
        The point's problem: ExtenderProblem fields (the ``params`` hook's).
    options : dict
        ``mode``; ``design``, ``evaluate`` and ``frontier`` (None for a grid point)
        option dicts, as :func:`~extender.paper.sweep.options.validate` returns them.

    Returns
    -------
    dict
        ``row`` (the frontier's summary, the results of :func:`grid_metrics`, status and
        reason), ``files`` (controller file name → text; empty on failure) and
        ``detail`` (the frontier's bisection steps; the traceback on failure).
    """
    row: dict[str, Any] = {}
    files: dict[str, str] = {}
    detail: dict[str, Any] = {}
    try:
        problem = ExtenderProblem(**params)
        if options["frontier"] is None:
            result = _design(problem, options["design"])
        else:
            result, detail = _frontier(problem, options["design"], options["frontier"])
            row.update(detail["summary"])
        files, metrics = _files_and_metrics(result, options["evaluate"])
        row.update(metrics)
        row["status"], row["reason"] = "ok", ""
    except Exception as err:  # noqa: BLE001 - a failed point is recorded, never fatal
        files = {}
        row["status"] = "failed"
        row["reason"] = f"{type(err).__name__}: {err}".replace("\n", " ")[:500]
        detail["traceback"] = traceback.format_exc()
    return {"row": row, "files": files, "detail": detail}
