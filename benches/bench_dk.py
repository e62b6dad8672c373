"""Benchmark: the D-K design of the extender (issue 4's targets) and dkpy on a textbook case.

Part 1, the paper's problem (one measurement, complex μ, 200 frequencies in [0.01, 1e5]
rad/s, ``--iterations`` D-K steps, default 4): wall time of every K-step (H∞ synthesis
on the D-scaled plant), μ-step (μ sweep) and D-fit, μ upper/lower peaks per iteration,
the whole ``design()`` (D-K + balanced truncation to 12 states + μ re-verification of both
loops) against the targets ≤ 15 s with the D fits ≤ 30 % of it, μ ≤ 1.05, lower within
3 % of upper, reduced μ ≤ 1.06 and stable.

Part 2, Skogestad & Postlethwaite (2nd ed., p. 325; the distillation column with input
uncertainty, plant shipped by ``dkpy``): 3 iterations, order-4 fits, 61 frequencies in
[1e-3, 1e3] rad/s, with ``extender.robust.musyn`` and with ``dkpy`` (SLICOT H∞, LMI μ
bisection, SLICOT D fits: its ``DkIterFixedOrder`` example) in the same run, printing μ,
controller order, closed-loop stability, time and the time ratio (target ≥ 10× faster
at no worse μ), for musyn's default starts (1, 0.6, 1.7) and for D = I alone. μ of both
controllers is recomputed with ``mu_sweep`` on the same grid, so the comparison does not
depend on either tool's own μ report.

Part 0, the field's standard D-K benchmark (Skogestad & Postlethwaite 1st ed. §8.12.4,
``extender.robust.textbook.distillation_dk``: 61 frequencies, 4th-order fits,
``--distillation-iterations`` D-K steps, default 6): per iteration MATLAB musyn's
breakdown (γ of the K-step, μ with the exact per-frequency D, μ with the fitted D on the
grid and its continuous-frequency bound, the fit's loss), against S&P's own script and
the book, and issue 13's targets (≤ 1.021 after 2 D-fits, ≤ 1.000 within 6).

Parts 0-2 run with both D-fit refinements, ``dfit_method="batch"`` (the default: all
starts of every block refined together) and ``"trf"`` (scipy's trust-region method, one
start at a time: the fits of earlier releases), and print the ratios of the two in the
same run (``robust.dk``'s docstring, "Where the time goes").

Part 3 (``--mixed-band LO``): D-G-K against D-K with the mixed bound's D only, one
measurement, on [LO, 1e5] rad/s, both re-measured as mixed μ of the analysis loop.

Run: ``.venv/bin/python benches/bench_dk.py [--iterations 4] [--skip-dkpy] [--mixed-band 0.2]
[--distillation-iterations 6] [--skip-distillation]``.
"""

from __future__ import annotations

import argparse
import time

import control
import numpy as np

from extender.paper.design import design
from extender.robust import mu_sweep
from extender.robust.dk import musyn
from extender.robust.systems import lft as _lft

#: μ after k D-fits: S&P's own script (issue 13's table) and the book (1st ed.)
_SP_SCRIPT = (1.1798, 1.0275, 1.0207, 1.0130, 0.9998)
_SP_BOOK = (1.1818, 1.0238, 1.019)


def part0(iterations: int, method: str = "batch") -> float:
    """S&P's distillation DK benchmark with the per-iteration breakdown; returns its time."""
    from extender.robust.textbook import distillation_dk

    P, blk, ny, nu, w = distillation_dk()
    print(
        f"== S&P distillation (§8.12.4): {iterations} iterations, order-4 fits, 61 w, "
        f"dfit_method={method!r} =="
    )
    t0 = time.perf_counter()
    r = musyn(
        P,
        blk,
        ny,
        nu,
        iterations=iterations,
        dscale_order=4,
        omega=w,
        progress=False,
        stop_tol=0.0,
        patience=max(iterations, 1),
        dfit_method=method,
    )
    dt = time.perf_counter() - t0

    def ref(tab: tuple[float, ...], k: int) -> str:
        return f"{tab[k]:.4f}" if k < len(tab) else "-"

    print(
        f"{'it':>2} {'gamma':>7} {'mu':>7} {'mu fitD':>7} {'fit Hinf':>8} {'loss %':>6} "
        f"{'orders':>8} {'S&P':>6} {'book':>6} {'K s':>5} {'mu s':>5} {'fit s':>5}"
    )
    for x in r.history:
        mf = "-" if x.mu_fit_peak is None else f"{x.mu_fit_peak:.4f}"
        fb = "-" if x.fit_bound is None else f"{x.fit_bound:.4f}"
        fl = "-" if x.fit_loss is None else f"{100 * x.fit_loss:.2f}"
        print(
            f"{x.index:>2} {x.gamma:>7.4f} {x.mu_upper_peak:>7.4f} {mf:>7} {fb:>8} {fl:>6} "
            f"{str(x.fit_orders[:-1]):>8} {ref(_SP_SCRIPT, x.index):>6} "
            f"{ref(_SP_BOOK, x.index):>6} {x.time_k:>5.2f} {x.time_mu:>5.2f} {x.time_fit:>5.2f}"
        )
    starts = ", ".join(f"c={c:g}: {m:.4f}" for c, m in r.starts)
    print(f"starts (mu after the start phase): {starts}; chosen c={r.start:g}")
    mu = [x.mu_upper_peak for x in r.history]
    after2 = mu[2] if len(mu) > 2 else float("nan")
    print(
        f"distillation: {dt:.1f} s; after 2 D-fits {after2:.4f} (target <= 1.021: "
        f"{'met' if after2 <= 1.021 else 'NOT met'}); best within {len(mu) - 1} "
        f"{min(mu):.4f} (target <= 1.000: {'met' if min(mu) <= 1.0 else 'NOT met'}; "
        f"goal 0.985)"
    )
    return dt


def part1(iterations: int, method: str = "batch") -> tuple[float, float]:
    """The paper's design, timed per step; returns the whole time and the D fits' (s)."""
    print(
        f"== extender, one measurement, complex mu, {iterations} D-K iterations, 200 w, "
        f"dfit_method={method!r} =="
    )
    t0 = time.perf_counter()
    res = design(iterations=iterations, progress=False, dfit_method=method)
    total = time.perf_counter() - t0
    h = res.synthesis.history
    print(
        f"{'it':>2} {'gamma':>9} {'mu up':>8} {'mu lo':>8} {'w pk':>7} {'nK':>3} "
        f"{'fit orders':>16} {'K s':>6} {'mu s':>6} {'fit s':>6}"
    )
    for x in h:
        print(
            f"{x.index:>2} {x.gamma:>9.4f} {x.mu_upper_peak:>8.4f} {x.mu_lower_peak:>8.4f} "
            f"{x.omega_peak:>7.3g} {x.controller_order:>3} {str(x.fit_orders[:-1]):>16} "
            f"{x.time_k:>6.2f} {x.time_mu:>6.2f} {x.time_fit:>6.2f}"
        )
    tk = sum(x.time_k for x in h)
    tm = sum(x.time_mu for x in h)
    tf = sum(x.time_fit for x in h)
    print(
        f"steps: K {tk:.1f} s, mu {tm:.1f} s, D-fit {tf:.1f} s ({100 * tf / total:.0f} % of "
        f"the whole); whole design() {total:.1f} s (issue 13's target <= 15 s: "
        f"{'met' if total <= 15 else 'NOT met'}, D fits <= 30 %: "
        f"{'met' if tf <= 0.3 * total else 'NOT met'})"
    )
    mf, mr = res.mu_full, res.mu_reduced
    gap = 1 - mf.peak_lower / mf.peak_upper
    print(
        f"full K order {res.K_full.nstates}: mu {mf.peak_upper:.4f} (lower {mf.peak_lower:.4f},"
        f" gap {100 * gap:.2f} %) at {mf.omega_peak:.3g} rad/s on [0.01, 1e5], "
        f"stable {res.stable_full}; target mu <= 1.05: "
        f"{'met' if mf.peak_upper <= 1.05 else 'NOT met'}, gap <= 3 %: "
        f"{'met' if gap <= 0.03 else 'NOT met'}"
    )
    print(
        f"reduced K order {res.K_reduced.nstates}: mu {mr.peak_upper:.4f} (lower "
        f"{mr.peak_lower:.4f}), stable {res.stable_reduced}; target mu <= 1.06 and stable: "
        f"{'met' if mr.peak_upper <= 1.06 and res.stable_reduced else 'NOT met'}"
    )
    return total, tf


def _stable(P: control.StateSpace, K: control.StateSpace, ny: int, nu: int) -> bool:
    CL = P.lft(K, nu=nu, ny=ny)
    return bool(np.max(CL.poles().real) < 0)


def part2(skip_dkpy: bool) -> None:
    """Skogestad & Postlethwaite p. 325 against dkpy."""
    import dkpy

    eg = dkpy.example_skogestad2006_p325()
    P, ny, nu = eg["P"], eg["n_y"], eg["n_u"]
    P = control.ss(P.A, P.B, P.C, P.D)  # plain StateSpace (no interconnect signal names)
    omega = np.logspace(-3, 3, 61)
    blk = np.array([[1, 1], [1, 1], [2, 2]])
    print("== Skogestad & Postlethwaite p. 325: 3 iterations, order-4 fits, 61 w ==")
    runs = {}
    for label, starts, method in (
        ("default starts", (1.0, 0.6, 1.7), "batch"),
        ("D = I only", (1.0,), "batch"),
        ("default starts, trf fits", (1.0, 0.6, 1.7), "trf"),
        ("D = I only, trf fits", (1.0,), "trf"),
    ):
        t0 = time.perf_counter()
        r = musyn(
            P, blk, ny, nu, iterations=3, dscale_order=4, omega=omega, progress=False,
            stop_tol=0.0, patience=3, starts=starts, dfit_method=method,
        )  # fmt: skip
        t_run = time.perf_counter() - t0
        mu_run = mu_sweep(_lft(P, r.K, ny, nu), blk, omega).peak_upper
        runs[label] = (mu_run, t_run)
        print(
            f"extender musyn, {label} {starts}: mu {mu_run:.4f} (history "
            f"{[round(x.mu_upper_peak, 4) for x in r.history]}, chosen c={r.start:g}), "
            f"order {r.K.nstates}, stable {_stable(P, r.K, ny, nu)}, {t_run:.2f} s"
        )
    mu_ext, t_ext = runs["default starts"]
    if skip_dkpy:
        return
    dk_iter = dkpy.DkIterFixedOrder(
        controller_synthesis=dkpy.HinfSynSlicot(),
        structured_singular_value=dkpy.SsvLmiBisection(),
        d_scale_fit=dkpy.DScaleFitSlicot(),
        n_iterations=3,
        fit_order=4,
    )
    t0 = time.perf_counter()
    K, _N, mu_dk_own, _iters, _info = dk_iter.synthesize(P, ny, nu, omega, blk)
    t_dk = time.perf_counter() - t0
    K = control.ss(K.A, K.B, K.C, K.D)
    # dkpy's controllers use u = K y as well (SLICOT convention), so the same LFT applies
    mu_dk = mu_sweep(_lft(P, K, ny, nu), blk, omega).peak_upper
    print(
        f"dkpy:           mu {mu_dk:.4f} (its own report {float(mu_dk_own):.4f}), order "
        f"{K.nstates}, stable {_stable(P, K, ny, nu)}, {t_dk:.2f} s"
    )
    for label, (mu_run, t_run) in runs.items():
        ok = "met" if t_dk / t_run >= 10 else "NOT met"
        print(
            f"{label}: speed-up {t_dk / t_run:.1f}x (target >= 10x: {ok}); "
            f"mu ratio extender/dkpy {mu_run / mu_dk:.4f} (target <= 1: "
            f"{'met' if mu_run <= mu_dk * (1 + 1e-3) else 'NOT met'}); mu <= 1.02: "
            f"{'met' if mu_run <= 1.02 else 'NOT met'}"
        )


def part3(iterations: int, lo: float) -> None:
    """D-G-K (mixed=True, G-scales) against mixed-D-only D-K on [lo, 1e5], same run.

    Both designs' mixed μ is re-measured on the analysis loop (no noise inputs) on 300
    points of the band, so the comparison is the honest closed-loop figure.
    """
    from extender.paper.design import analyze_controller
    from extender.paper.models import ExtenderProblem

    print(f"== extender, one measurement, MIXED mu, {iterations} iterations, [{lo:g}, 1e5] ==")
    prob = ExtenderProblem()
    P, blk, nm, nc = prob.generalized_plant(measurement="one", noise=True)
    om = np.logspace(np.log10(lo), 5, 200)
    band = np.logspace(np.log10(lo), 5, 300)
    for label, gs in (("D-G-K (G-scales)", True), ("D-K, mixed D only", False)):
        t0 = time.perf_counter()
        r = musyn(
            P, blk, nm, nc, iterations=iterations, omega=om, mixed=True, gscales=gs, progress=False
        )
        dt = time.perf_counter() - t0
        sw, st = analyze_controller(r.K, prob, omega=band, mixed=True)
        print(
            f"{label:20s} mixed mu {sw.peak_upper:.4f} at {sw.omega_peak:.3g} rad/s "
            f"(lower {sw.peak_lower:.4f}), order {r.K.nstates}, stable {st}, {dt:.1f} s"
        )


def main() -> None:
    """Run the parts."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--skip-dkpy", action="store_true", help="skip the dkpy baseline")
    ap.add_argument("--skip-extender", action="store_true", help="skip part 1")
    ap.add_argument("--distillation-iterations", type=int, default=6)
    ap.add_argument("--skip-distillation", action="store_true", help="skip part 0")
    ap.add_argument(
        "--mixed-band",
        type=float,
        default=None,
        help="also run part 3 (D-G-K vs mixed D-only) on [MIXED_BAND, 1e5] rad/s",
    )
    a = ap.parse_args()
    if not a.skip_distillation:
        t_batch = part0(a.distillation_iterations)
        t_trf = part0(a.distillation_iterations, "trf")
        print(f"distillation, batch fits against trust-region: {t_trf / t_batch:.1f}x faster")
    if not a.skip_extender:
        total_b, fits_b = part1(a.iterations)
        total, fits = part1(a.iterations, "trf")
        print(
            f"design(), batch fits (default) against trust-region: whole "
            f"{total / total_b:.1f}x, D-step {fits / fits_b:.1f}x faster ({fits:.1f} s -> "
            f"{fits_b:.1f} s)"
        )
    part2(a.skip_dkpy)
    if a.mixed_band is not None:
        part3(max(a.iterations, 6), a.mixed_band)


if __name__ == "__main__":
    main()
