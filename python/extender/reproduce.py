"""Reproduce the paper end to end: design → identification → 1 kHz experiments → claims.

:func:`reproduce` runs every stage and writes, under ``out``: the design
(``design/``: both controllers, design.json, Figs. 13-17), the identification
(Table 1, Figs. 9 and 11), the spring and wire experiments (Figs. 19-22), a
robustness sweep beyond the paper, a run of the ``extender-rt`` binary, and
``claims.md`` / ``summary.json`` putting the paper's numbers beside ours.

It is resumable: a finished design is reused unless ``fresh=True``, and an
interrupted D-K iteration resumes from its checkpoint.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np

from .export import load_controller
from .models import ExtenderProblem

__all__ = ["ReproduceConfig", "reproduce", "find_runtime_binary", "QUICK", "FULL"]


@dataclass(frozen=True)
class ReproduceConfig:
    """Sizes of a reproduction run.

    Attributes
    ----------
    iterations : int
        D-K iterations after the initial H∞ design (the paper: 4).
    omega_points : int
        μ grid points over [omega_min, omega_max] rad/s.
    omega_min, omega_max : float
        μ grid range, rad/s.
    order : int
        Reduced controller order (the paper: 12).
    duration : float
        Length of each experiment, s.
    random_samples : int
        Monte Carlo samples of the robustness sweep.
    robust_duration : float
        Length of each robustness simulation, s.
    chirp_T : float
        Length of the identification record, s.
    rt_seconds : float
        Length of the real-time ``extender-rt`` run, s (0: skip).
    """

    iterations: int = 4
    omega_points: int = 200
    omega_min: float = 1e-2
    omega_max: float = 1e5
    order: int = 12
    duration: float = 12.0
    random_samples: int = 40
    robust_duration: float = 8.0
    chirp_T: float = 20.0
    rt_seconds: float = 5.0


FULL = ReproduceConfig()
#: A shortened run for CI: fewer frequencies and iterations, short experiments.
QUICK = ReproduceConfig(
    iterations=1,
    omega_points=40,
    duration=8.0,
    random_samples=4,
    robust_duration=5.0,
    chirp_T=10.0,
    rt_seconds=1.0,
)


def find_runtime_binary() -> Path | None:
    """The ``extender-rt`` binary: ``$EXTENDER_RT``, this checkout's ``target/release``, or PATH.

    None if there is none (then the reproduction skips its real-time run and says so).

    Examples
    --------
    >>> import os
    >>> saved = os.environ.get("EXTENDER_RT")
    >>> os.environ["EXTENDER_RT"] = "/opt/bin/extender-rt"
    >>> str(find_runtime_binary())
    '/opt/bin/extender-rt'
    >>> _ = os.environ.pop("EXTENDER_RT") if saved is None else os.environ.update(EXTENDER_RT=saved)
    """
    env = os.environ.get("EXTENDER_RT")
    if env:
        return Path(env)
    root = Path(__file__).resolve().parents[2]
    for cand in (root / "target" / "release" / "extender-rt",):
        if cand.exists():
            return cand
    which = shutil.which("extender-rt")
    return Path(which) if which else None


def _say(msg: str) -> None:
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


#: The two designs: the paper's Fig. 12 as read in INTERCONNECTION.md (d on the
#: actuator), and the same with d as the human's intentional force (see
#: ExtenderProblem.generalized_plant for why both are run).
DESIGNS = {"design": "actuator", "design_human": "human"}


def _suffix(key: str) -> str:
    """Suffix of a design's summary keys and figures: "" for the paper's, "_human"."""
    return "" if key == "design" else "_" + DESIGNS[key]


#: Frequency of the human's intention in the experiments, rad/s (inside W_pf's band).
INTENTION_OMEGA = 2.0


def _design_stage(
    out: Path, cfg: ReproduceConfig, fresh: bool, progress: bool, key: str = "design"
) -> dict[str, Any]:
    from .design import design, write_design

    disturbance = DESIGNS[key]
    ddir = out / key
    summary_path = ddir / "design.json"
    reduced = ddir / "controller_reduced.json"
    if not fresh and summary_path.exists() and reduced.exists():
        summary = json.loads(summary_path.read_text())
        same = (
            len(summary.get("omega", [])) == cfg.omega_points
            and len(summary.get("history", [])) >= 1
            and summary.get("order_reduced") == cfg.order
            and summary.get("iterations_requested") == cfg.iterations
            and summary.get("disturbance", "actuator") == disturbance
        )
        if same:
            _say(f"design: reusing {ddir} (pass --fresh to redo)")
            return summary
    ddir.mkdir(parents=True, exist_ok=True)
    ckpt = ddir / "musyn_checkpoint.json"
    if fresh and ckpt.exists():
        ckpt.unlink()
    omega = np.logspace(math.log10(cfg.omega_min), math.log10(cfg.omega_max), cfg.omega_points)
    _say(
        f"{key}: D-K iteration, d on the {disturbance} ({cfg.iterations} iterations, "
        f"{cfg.omega_points} frequencies)"
    )
    t0 = time.perf_counter()
    result = design(
        ExtenderProblem(),
        iterations=cfg.iterations,
        order=cfg.order,
        omega=omega,
        progress=progress,
        checkpoint=ckpt,
        disturbance=disturbance,
    )
    write_design(result, ddir)
    summary = json.loads(summary_path.read_text())
    summary["iterations_requested"] = cfg.iterations
    summary["disturbance"] = disturbance
    summary["design_seconds"] = time.perf_counter() - t0
    summary_path.write_text(json.dumps(summary, indent=1))
    return summary


def _ident_stage(out: Path, cfg: ReproduceConfig) -> dict[str, Any]:
    from . import ident, plots_ident

    _say("identification: chirp experiment, Potter RLS (Table 1)")
    table = ident.reproduce_table1(T=cfg.chirp_T)
    plots_ident.plot_fig9(out / "fig09_identification_input.png", T=cfg.chirp_T)
    plots_ident.plot_fig11(out / "fig11_force_estimation.png")
    ours = table.identified
    return {
        "paper": dict(table.paper),
        "truth": dict(table.truth),
        "identified": {k: float(getattr(ours, k)) for k in ("J", "D", "Mg", "C")},
        "relative_error": {k: float(v) for k, v in table.relative_errors.items()},
        "markdown": table.to_markdown(),
    }


def _experiment_stage(
    out: Path,
    cfg: ReproduceConfig,
    controller: Any,
    suffix: str = "",
    K: control.StateSpace | None = None,
) -> dict[str, Any]:
    from . import plots_experiments as pe
    from .experiments import EXPERIMENTS, linear_error, run_experiment, static_error

    res: dict[str, Any] = {}
    figs = {"spring": (19, 20), "wire": (21, 22)}
    for name in ("spring", "wire"):
        _say(f"experiment{suffix}: {name}, alpha = 0.1, {cfg.duration:g} s at 1 kHz")
        r = run_experiment(controller, name, duration=cfg.duration, omega=INTENTION_OMEGA)
        a, b = figs[name]
        pe.plot_human_vs_estimated(r, out / f"fig{a}_human_vs_estimated_{name}{suffix}.png", fig=a)
        pe.plot_estimated_vs_true(r, out / f"fig{b}_estimated_vs_true_{name}{suffix}.png", fig=b)
        res[name] = {
            "error": r.error,
            "estimation_rms": r.estimation_rms,
            "stable": r.stable,
            "peak_f_h": r.peak_f_h,
            "peak_f_e": r.peak_f_e,
            "events": r.sim.events,
        }
        if K is not None:
            # What the linear loop alone predicts (no friction, gravity, dead zones):
            # the gap to the simulation is what the nonlinear link adds.
            spec = EXPERIMENTS[name]
            res[name]["linear_error"] = linear_error(
                K, INTENTION_OMEGA, spec["stiffness"], one_sided=spec["one_sided"]
            )
    if K is not None:
        k0 = complex(np.squeeze(K(1e-9j)))
        res["K0"] = k0.real
        res["static_error"] = static_error(k0)
    return res


def _robustness_stage(
    out: Path,
    cfg: ReproduceConfig,
    controller: Any,
    K: control.StateSpace | None,
    progress: bool,
    suffix: str = "",
    disturbance: str = "actuator",
) -> dict[str, Any]:
    from . import plots_experiments as pe
    from .experiments import robustness

    _say(f"robustness: corners and {cfg.random_samples} Monte Carlo samples")
    rob = robustness(
        controller,
        K,
        random_samples=cfg.random_samples,
        duration=cfg.robust_duration,
        progress=progress,
    )
    pe.plot_robustness(rob, out / "robustness_error_vs_stiffness.png")
    return {
        "samples": len(rob.samples),
        "all_stable": rob.all_stable,
        "worst_error": rob.worst_error,
        "marginal": sum(1 for s in rob.samples if s["marginal"]),
        "unstable": [s for s in rob.samples if not (s["linear_stable"] and s["sim_stable"])],
    }


def _runtime_stage(out: Path, cfg: ReproduceConfig, controller_path: Path) -> dict[str, Any]:
    binary = find_runtime_binary()
    if cfg.rt_seconds <= 0:
        return {"skipped": "rt_seconds = 0"}
    if binary is None:
        return {"skipped": "extender-rt not built (cargo build --release --bin extender-rt)"}
    _say(f"runtime: {binary.name} run --realtime for {cfg.rt_seconds:g} s (spring, 1 kHz)")
    cmd = [
        str(binary),
        "run",
        "--controller",
        str(controller_path),
        "--plant",
        "sim",
        "--env",
        "spring:4000",
        "--alpha",
        "0.1",
        "--duration",
        str(cfg.rt_seconds),
        "--realtime",
        "--log",
        str(out / "rt_spring.csv"),
        "--json",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120 + 2 * cfg.rt_seconds)
    if proc.returncode != 0:
        return {"failed": proc.stderr.strip()[-2000:], "command": " ".join(cmd)}
    last = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("{")]
    stats = json.loads(last[-1]) if last else {"stdout": proc.stdout[-2000:]}
    stats["command"] = " ".join(cmd)
    return stats


def _row(claim: str, paper: str, ours: str, ok: bool | None, cmd: str) -> str:
    status = "info" if ok is None else ("pass" if ok else "**FAIL**")
    return f"| {claim} | {paper} | {ours} | {status} | `{cmd}` |"


def _claims(summary: dict[str, Any], cfg: ReproduceConfig) -> tuple[str, dict[str, Any]]:
    omega = f"[{cfg.omega_min:g}, {cfg.omega_max:g}] rad/s"
    checks: dict[str, Any] = {}
    rows = [
        "| claim | paper | ours | status | regenerate |",
        "|---|---|---|---|---|",
    ]
    labels = {"design": "d on the actuator (INTERCONNECTION.md)", "design_human": "d = human"}
    for key, disturbance in DESIGNS.items():
        d = summary[key]
        full, red = d["mu_full"], d["mu_reduced"]
        tag = _suffix(key)
        cmd = (
            f"extender design --disturbance {disturbance} --iterations {cfg.iterations} "
            f"--order {cfg.order} --omega {cfg.omega_min:g} {cfg.omega_max:g} "
            f"{cfg.omega_points} --out out/{key}"
        )
        label = labels[key]
        checks[f"mu_full_below_1{tag}"] = full["upper_peak"] < 1
        rows.append(
            _row(
                f"[{label}] μ < 1 after {cfg.iterations} D-K iterations (complex μ, {omega})",
                "μ < 1 (Fig. 15)",
                f"upper {full['upper_peak']:.4f}, lower {full['lower_peak']:.4f} at "
                f"{full['omega_peak']:.3g} rad/s",
                checks[f"mu_full_below_1{tag}"],
                cmd,
            )
        )
        rows.append(
            _row(f"[{label}] order of the full controller", "53", str(d["order_full"]), None, cmd)
        )
        # Stable means what runs: the continuous loop and the 1 kHz sampled loop (ZOH
        # plant, Tustin controller); a fast controller pole can pass one and fail the other.
        rho = float(d.get("sampled_rho_reduced", math.nan))
        checks[f"reduced_stable{tag}"] = bool(d["stable_reduced"]) and rho < 1
        checks[f"mu_reduced_below_1{tag}"] = red["upper_peak"] < 1
        rows.append(
            _row(
                f"[{label}] {d['order_reduced']}th-order balanced truncation: stable "
                "(continuous and sampled at 1 kHz), μ < 1",
                "stable, μ < 1 (Fig. 17)",
                f"{'stable' if d['stable_reduced'] else 'UNSTABLE'} continuous, sampled-loop "
                f"spectral radius {rho:.6f} ({'stable' if rho < 1 else 'UNSTABLE'}), upper "
                f"{red['upper_peak']:.4f}, lower {red['lower_peak']:.4f}",
                checks[f"reduced_stable{tag}"] and checks[f"mu_reduced_below_1{tag}"],
                f"extender analyze out/{key}/controller_reduced.json",
            )
        )
    ident = summary["identification"]
    for k, tol in (("J", 0.02), ("D", 0.02), ("Mg", 0.02), ("C", 0.05)):
        err = ident["relative_error"][k]
        checks[f"table1_{k}"] = abs(err) <= tol
        rows.append(
            _row(
                f"Table 1: {k} identified within {100 * tol:.0f} % (simulated chirp, Potter RLS)",
                f"{ident['paper'][k]:g}",
                f"{ident['identified'][k]:.4g} ({100 * err:+.2f} %)",
                checks[f"table1_{k}"],
                "extender identify --simulate",
            )
        )
    for key in DESIGNS:
        tag = _suffix(key)
        label = labels[key]
        for name, env in (("spring", "spring ≈ 4,000 N/m"), ("wire", "wire ≈ 20,000 N/m")):
            e = summary["experiments" + tag][name]
            checks[f"{name}_error_below_10pct{tag}"] = bool(e["stable"] and e["error"] < 0.1)
            lin = (
                f" (linear loop alone: {100 * e['linear_error']:.1f} %)"
                if "linear_error" in e
                else ""
            )
            rows.append(
                _row(
                    f"[{label}] {env}, α = 0.1: max\\|f_h − α f̂_e\\| / max\\|f_h\\| < 10 %, stable",
                    "< 10 % (Figs. 19, 21)",
                    f"{100 * e['error']:.1f} %{lin}, {'stable' if e['stable'] else 'UNSTABLE'}",
                    checks[f"{name}_error_below_10pct{tag}"],
                    "extender reproduce --out out",
                )
            )
        rob = summary["robustness" + tag]
        checks[f"robust_all_stable{tag}"] = bool(rob["all_stable"])
        rows.append(
            _row(
                f"[{label}] beyond the paper: {rob['samples']} corners/Monte Carlo samples "
                "(human ±20/30/30 %, k_e 0-25 kN/m) stable",
                "-",
                f"{'all stable' if rob['all_stable'] else 'NOT all stable'} "
                f"({rob['marginal']} marginal: free space, a pole at s = 0), worst error "
                f"{100 * rob['worst_error']:.1f} %",
                checks[f"robust_all_stable{tag}"],
                "extender reproduce --out out",
            )
        )
    text = "\n".join(
        [
            "# Claims of the paper, reproduced",
            "",
            "Error metric: max over t ≥ 2 s of |f_h(t) − α f̂_e(t)| divided by max |f_h(t)|,",
            "with f_h the force-sensor reading after its 50 rad/s Butterworth filter (what the",
            "controller sees) and f̂_e the environment force estimated from motor voltage and",
            "encoder angle (Eqs. 5-8); the reduced controller runs at 1 kHz through the Rust",
            "runtime against the simulated extender (friction, gravity, encoder, sensor noise),",
            "the human's intention a 20 N sinusoid at 2 rad/s (one-sided for the wire).",
            "μ is the complex-μ upper bound (real human parameters analysed as complex) over",
            f"{cfg.omega_points} frequencies in {omega}; at DC μ → 1 structurally",
            "(shared/design/INTERCONNECTION.md), so a μ claim holds only on a stated range.",
            "",
            "Two designs are run. The first reads Fig. 12 as INTERCONNECTION.md does (the",
            "performance input d is an external force on the actuator). Its performance",
            "specification is nearly met by the environment's own stiffness, so its μ designs",
            "do not have to follow the human, and on the experiments they do not. The second",
            "makes d the human's intentional force of Fig. 1, which is what the experiments",
            "exercise.",
            "",
            "Why the error claim fails (closed form, `extender.experiments.static_error`):",
            "at rest the link's torque balance (Eq. 2) gives the error ratio",
            "(1 − α)/|1 + α E K(0)|, so < 10 % needs |1 + α E K(0)| ≥ 9, i.e.",
            "K(0) ≥ 0.68 V/N (or ≤ −0.85 V/N). Our reduced controllers:",
            *_static_lines(summary),
            "The 'linear loop alone' figures are `extender.experiments.linear_error` (the",
            "linear link, human and spring with an exact estimator, tested against the",
            "frictionless simulation); the rest of the simulated error is friction and the",
            "estimator's dead zones, bounded by α F_s^max / max |f_h| (Eqs. 7-8) =",
            f"{_friction_floor():.1f} % with the 20 N intention.",
            "",
            *rows,
            "",
            "Table 1 (simulated chirp with the paper's values as truth):",
            "",
            ident["markdown"],
            "",
        ]
    )
    return text, checks


def _static_lines(summary: dict[str, Any]) -> list[str]:
    labels = {"design": "d on the actuator", "design_human": "d = human"}
    lines = []
    for key in DESIGNS:
        e = summary.get("experiments" + _suffix(key), {})
        if "K0" in e:
            lines.append(
                f"- {labels[key]}: K(0) = {e['K0']:+.3f} V/N, error at rest "
                f"{100 * e['static_error']:.1f} %"
            )
    return lines + [""]


def _friction_floor() -> float:
    """α F_s^max / peak intention, in %: the estimator's static-friction error (Eq. 7)."""
    from .experiments import EXPERIMENTS
    from .simulate import TABLE1_LINK

    alpha = float(ExtenderProblem().alpha)
    return 100 * alpha * TABLE1_LINK[5] / float(EXPERIMENTS["spring"]["amplitude"])


def reproduce(
    out: str | os.PathLike[str],
    config: ReproduceConfig = FULL,
    *,
    fresh: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the whole pipeline and write figures, ``claims.md`` and ``summary.json``.

    Parameters
    ----------
    out : path
        Output directory.
    config : ReproduceConfig
        Sizes (:data:`FULL` by default; :data:`QUICK` for CI).
    fresh : bool
        Redo the design even if a finished one is in ``out/design``.
    progress : bool
        Progress bars.

    Returns
    -------
    dict
        The content of ``summary.json``.

    Examples
    --------
    The shortened run CI makes (about a minute on 2 cores):

    >>> summary = reproduce("out-quick", QUICK, progress=False)  # doctest: +SKIP
    >>> summary["claims"]["table1_J"]  # doctest: +SKIP
    True
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    summary: dict[str, Any] = {"config": config.__dict__}
    for key in DESIGNS:
        summary[key] = _trim(_design_stage(out, config, fresh, progress, key))
    summary["identification"] = _ident_stage(out, config)
    for key, disturbance in DESIGNS.items():
        suffix = _suffix(key)
        path = out / key / "controller_reduced.json"
        ctrl = load_controller(path)
        K = control.ss(*ctrl.continuous) if ctrl.continuous is not None else None
        summary["experiments" + suffix] = _experiment_stage(out, config, ctrl, suffix, K)
        summary["robustness" + suffix] = _robustness_stage(
            out, config, ctrl, K, progress, suffix, disturbance
        )
    reduced_path = out / "design" / "controller_reduced.json"
    summary["runtime"] = _runtime_stage(out, config, reduced_path)
    text, checks = _claims(summary, config)
    summary["claims"] = checks
    summary["seconds"] = time.perf_counter() - t0
    (out / "claims.md").write_text(text)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_default))
    _say(f"done in {summary['seconds']:.0f} s: {out / 'claims.md'}, {out / 'summary.json'}")
    return summary


def _trim(design: dict[str, Any]) -> dict[str, Any]:
    """design.json without its per-frequency arrays (they stay in design.json)."""
    big = {"omega", "iteration_upper", "iteration_lower", "hsv", "problem"}
    out = {k: v for k, v in design.items() if k not in big}
    for key in ("mu_full", "mu_reduced"):
        out[key] = {k: v for k, v in design[key].items() if k not in ("upper", "lower")}
    return out


def _default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
