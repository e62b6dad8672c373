"""One sweep point, computed on a worker: a design (grid) or a bisection of designs (frontier).

:func:`evaluate_point` is what the Dask workers run. It takes plain data (the point's
problem as a dict and the options) and returns plain data: the row of results and the
text of the point's controller files, which the client writes under
``DIR/points/<key>/``. Workers therefore need no shared filesystem with the client, as
on a cluster whose nodes each have their own disk. It never raises: a failure is a row
with ``status = "failed"`` and the reason.

Deterministic: BLAS is pinned to one thread (threadpoolctl, whatever the worker's
environment says), the D-K iteration's only random draws are seeded (robust.mu), and no
state survives between points, so a point gives the same numbers on any worker.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["evaluate_point", "grid_metrics", "performance_bound", "scaled_problem"]

#: Controller files stored per point (what ``write_design`` writes, without figures).
POINT_FILES = ("controller_full.json", "controller_reduced.json", "design.json")


def _worker_identity() -> tuple[str, str]:
    """(name, address) of the Dask worker running this, or the process for a local call."""
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.name), str(w.address)
    except (ImportError, ValueError):
        return f"local-{os.getpid()}", f"pid://{socket.gethostname()}/{os.getpid()}"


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
    from ..paper.design import design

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
    from ..paper.design import write_design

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

    from ..paper.experiments import EXPERIMENTS, linear_error, run_experiment, static_error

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
        from ..export import load_controller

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


def evaluate_point(task: dict[str, Any]) -> dict[str, Any]:
    """Compute one point; never raises.

    Parameters
    ----------
    task : dict
        ``key``; ``problem`` (ExtenderProblem fields); ``design``, ``evaluate`` and
        ``frontier`` (None for a grid point) option dicts, as in
        :meth:`~extender.sweeps.spec.SweepSpec.options`.

    Returns
    -------
    dict
        ``row`` (status, reason, seconds, cpu_seconds, worker, host and the results),
        ``files``
        (controller file name → text; empty on failure) and ``detail`` (the frontier's
        bisection steps).
    """
    from threadpoolctl import threadpool_limits

    from ..paper.models import ExtenderProblem

    t0, c0 = time.perf_counter(), time.process_time()
    name, address = _worker_identity()
    row: dict[str, Any] = {"key": task["key"], "worker": name, "worker_address": address}
    row["host"] = socket.gethostname()
    files: dict[str, str] = {}
    detail: dict[str, Any] = {}
    try:
        # small matrices: one BLAS thread is faster and makes every worker compute alike
        with threadpool_limits(limits=1, user_api="blas"):
            problem = ExtenderProblem(**task["problem"])
            if task["frontier"] is None:
                result = _design(problem, task["design"])
            else:
                result, detail = _frontier(problem, task["design"], task["frontier"])
                row.update(detail["summary"])
            files, metrics = _files_and_metrics(result, task["evaluate"])
            row.update(metrics)
        row["status"], row["reason"] = "ok", ""
    except Exception as err:  # noqa: BLE001 - a failed point is recorded, never fatal
        files = {}
        row["status"] = "failed"
        row["reason"] = f"{type(err).__name__}: {err}".replace("\n", " ")[:500]
        detail["traceback"] = traceback.format_exc()
    row["seconds"] = time.perf_counter() - t0
    # CPU seconds of this process: against ``seconds`` it shows how much of the wall
    # time the point waited for a core (a shared machine), not computed
    row["cpu_seconds"] = time.process_time() - c0
    return {"row": row, "files": files, "detail": detail}
