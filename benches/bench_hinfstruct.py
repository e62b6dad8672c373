"""Benchmark: hinfstruct's speed, and musyn against dkpy on its two D-K examples.

Part 1, hinfstruct on a 10-state plant (:func:`ten_state_plant`: a seeded random
stable 8-state 2×2 G in a mixed-sensitivity interconnection) with an order-4
controller, default settings (3 random starts and the truncated full-order
controller): wall time (target < 5 s), γ against the full-order optimum of
``hinfsyn`` (γ_4 ≥ γ_full), and the ratio of its time to the full-order ``hinfsyn``'s
in the same run.

Part 2, the Mackenroth aircraft (dkpy's ``example_mackenroth2004_p430``, dkpy's example
6: a 2×2 full complex input-uncertainty block and a 7×8 performance block, 100
frequencies 2π·[0.01, 100] rad/s, 3 iterations, order-4 fits) with musyn at its
defaults, with ``slicot_fits=False`` (the real-corner D fits alone: the before/after
ratio of issue 26's quality fix, in the same run) and with dkpy (SLICOT H∞, LMI μ
bisection, SLICOT D fits; its example uses MOSEK, which is not installed, so its default
cvxpy solver), μ of each recomputed by ``mu_sweep`` on the same grid (target: musyn's
μ ≤ dkpy's, no slack: musyn's final polish, ``final_gamma_tol``, solves the returned
iterate's K-step to 1e-6), per-iteration γ / μ / μ with the fitted D of both (musyn's
polished record marked ``*``, the chain's own μ of it printed beside), and the times.

Part 3, Skogestad & Postlethwaite p. 325 (as ``bench_dk.py`` part 2): musyn at default
settings against dkpy, the speed ratio (target ≥ 10×) and μ (target ≤ dkpy's), and
musyn with ``use_parallel=False`` (every start chain in this process, where the default
forks workers for them: the same controller to the bit, and the wall-time ratio); and the
fixed-order designs (order 2 and 4 by ``musyn(order=k)``) against the balanced truncation
of the full-order design to the same order.

Times are printed as wall and CPU time (on a shared, loaded machine the CPU time is the
fairer figure: a run that waits for a core is not slower code). musyn's CPU time is its
process's and its forked start-chain workers' (RUSAGE_CHILDREN). dkpy's μ-steps run in
joblib worker processes on every core: its CPU time is this process's plus its worker
processes' (psutil), and the speed-up is printed both by wall time (the issue's figure)
and by CPU time. Both tools run in the same process,
one after the other, so the ratios are of the same machine state; absolute times on a
loaded machine are not.

Run: ``.venv/bin/python benches/bench_hinfstruct.py [--skip-dkpy] [--parts 1 2 3]
[--skip-fixed-order]``.
"""

from __future__ import annotations

import argparse
import resource
import time
import warnings

import control
import numpy as np

from extender.robust import MusynResult, balred, dk_parallel, hinfstruct, hinfsyn, mu_sweep, musyn
from extender.robust.systems import lft


def _stable(P: control.StateSpace, K: control.StateSpace, ny: int, nu: int) -> bool:
    return bool(np.all(np.linalg.eigvals(lft(P, K, ny, nu).A).real < 0))


def _mu(P: control.StateSpace, K: control.StateSpace, blk: np.ndarray, ny: int, nu: int,
        omega: np.ndarray) -> float:  # fmt: skip
    if not _stable(P, K, ny, nu):
        return float("inf")
    return float(mu_sweep(lft(P, K, ny, nu), blk, omega).peak_upper)


def ten_state_plant() -> control.StateSpace:
    """A 10-state mixed-sensitivity plant (python-control's ``augw``): G a seeded random
    stable 8-state 2×2 system (strictly proper), W1 = (s/2 + 1)/(s + 0.01) on each error
    (2 states), W2 = 0.1 on each control: z = [W1 (r − G u); 0.1 u], y = r − G u."""
    rng = np.random.default_rng(4)
    A = rng.standard_normal((8, 8))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(8)  # every pole at Re <= -0.5
    G = control.ss(A, rng.standard_normal((8, 2)), rng.standard_normal((2, 8)), np.zeros((2, 2)))
    w1 = control.ss(control.tf([0.5, 1.0], [1.0, 0.01]))
    W1 = control.append(w1, w1)
    W2 = control.ss([], [], [], 0.1 * np.eye(2))
    return control.augw(G, W1, W2)


def part1() -> None:
    print("== hinfstruct: 10-state plant, order-4 controller ==")
    P = ten_state_plant()
    t0 = time.perf_counter()
    _, _, g_full = hinfsyn(P, 2, 2, gamma_tol=1e-4)
    t_full = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    r = hinfstruct(P, 2, 2, order=4, seed=0)
    t_s, c_s = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"hinfstruct order 4: gamma {r.gamma:.5f} (full order {g_full:.5f}, ratio "
        f"{r.gamma / g_full:.4f}), stable {r.stable}, converged {r.converged}, starts "
        f"{[(k, round(g, 5)) for k, g in r.starts]}, {r.evaluations} evaluations"
    )
    ok = "met" if t_s < 5.0 else "NOT met"
    print(
        f"time {t_s:.2f} s wall, {c_s:.2f} s CPU (target < 5 s wall: {ok}; the CPU time is "
        f"what an idle machine would take); full-order hinfsyn {t_full:.3f} s, ratio "
        f"{t_s / t_full:.1f}x"
    )


def _children_cpu() -> dict[int, float]:
    """CPU seconds (user + system) of every live descendant process (joblib's workers)."""
    import psutil

    out = {}
    for ch in psutil.Process().children(recursive=True):
        try:
            t = ch.cpu_times()
        except psutil.Error:  # ended in between
            continue
        out[ch.pid] = t.user + t.system
    return out


def _per(r: MusynResult) -> list[tuple[float, float, float | None]]:
    """Per iteration: γ of the K-step, μ with the exact D, μ with the fitted D."""
    return [
        (round(h.gamma, 4), round(h.mu_upper_peak, 4),
         None if h.mu_fit_peak is None else round(h.mu_fit_peak, 4))
        for h in r.history
    ]  # fmt: skip


def _polish(r: MusynResult) -> str:
    """The final polish's effect: the best iterate's μ (μ-step sweep) before and after."""
    if r.unpolished is None:
        return "not polished"
    h = r.history[r.best]
    return (
        f"iteration {r.best} polished: gamma {r.unpolished.gamma:.6f} -> {h.gamma:.6f}, "
        f"mu {r.unpolished.mu_upper_peak:.6f} -> {h.mu_upper_peak:.6f}, "
        f"+{h.time_k - r.unpolished.time_k + h.time_mu - r.unpolished.time_mu:.2f} s"
    )


def _dkpy_run(P: control.StateSpace, ny: int, nu: int, omega: np.ndarray, blk: np.ndarray
              ) -> tuple[control.StateSpace, tuple[float, float, float]]:  # fmt: skip
    """dkpy's fixed-order D-K; its K and (wall, CPU of this process, CPU of its workers)."""
    import dkpy

    dk_iter = dkpy.DkIterFixedOrder(
        controller_synthesis=dkpy.HinfSynSlicot(),
        structured_singular_value=dkpy.SsvLmiBisection(),
        d_scale_fit=dkpy.DScaleFitSlicot(),
        n_iterations=3,
        fit_order=4,
    )
    before = _children_cpu()
    t0, c0 = time.perf_counter(), time.process_time()
    K, _, _, iters, _ = dk_iter.synthesize(P, ny, nu, omega, blk)
    t_wall, t_cpu = time.perf_counter() - t0, time.process_time() - c0
    # workers alive at the end (loky keeps them for reuse); one that ended before is missed
    workers = sum(c - before.get(pid, 0.0) for pid, c in _children_cpu().items())
    # then the pool is shut down, so this process is as before dkpy ran: loky's manager
    # threads would otherwise stay, and musyn forks its workers only in a process with no
    # other thread (robust.dk_parallel.parallel_mode), so a later musyn would run serially
    from joblib.externals.loky import get_reusable_executor

    get_reusable_executor().shutdown(wait=True)
    # dkpy's per-iteration record: μ with the exact (LMI) D and with its SB10YD fits
    per = [(round(float(np.max(i.mu_omega)), 4), round(float(np.max(i.mu_fit_omega)), 4))
           for i in iters]  # fmt: skip
    print(f"dkpy per iteration (mu, mu with the fitted D): {per}")
    return control.ss(K.A, K.B, K.C, K.D), (t_wall, t_cpu, workers)


def _timed_musyn(*args: object, **kw: object) -> tuple[MusynResult, float, float]:
    """musyn(*args, **kw), its wall time and its CPU time: this process's and that of its
    worker processes (forked or spawned, ended and waited for: RUSAGE_CHILDREN)."""
    ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0, c0 = time.perf_counter(), time.process_time()
    r = musyn(*args, progress=False, **kw)  # type: ignore[arg-type]
    t, c = time.perf_counter() - t0, time.process_time() - c0
    ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r, t, c + (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime)


def _compare_serial(
    name: str, P: control.StateSpace, ny: int, nu: int, omega: np.ndarray, blk: np.ndarray,
    r: MusynResult, default: tuple[float, float],
) -> None:  # fmt: skip
    """musyn(use_parallel=False) (every chain in this process) against the defaults run
    ``r`` (wall, CPU; its start chains in forked workers where that is safe): the same
    controller to the bit, and the wall-time ratio."""
    rs, t_s, c_s = _timed_musyn(P, blk, ny, nu, iterations=3, dscale_order=4, omega=omega,
                                use_parallel=False)  # fmt: skip
    same = all(np.array_equal(getattr(r.K, m), getattr(rs.K, m)) for m in "ABCD")
    print(
        f"{name} musyn use_parallel=False (serial): the same K to the bit: {same}; "
        f"{t_s:.2f} s wall, {c_s:.2f} s CPU; serial/default wall {t_s / default[0]:.2f}x, "
        f"CPU {c_s / default[1]:.2f}x"
    )


def _compare(name: str, P: control.StateSpace, ny: int, nu: int, omega: np.ndarray,
             blk: np.ndarray, skip_dkpy: bool, parallel: bool = False
             ) -> control.StateSpace:  # fmt: skip
    how = dk_parallel._fork_is_safe()
    r, t_m, c_m = _timed_musyn(P, blk, ny, nu, iterations=3, dscale_order=4, omega=omega)
    mu_m = _mu(P, r.K, blk, ny, nu, omega)
    print(
        f"{name} musyn (defaults; start chains "
        f"{'in forked workers' if how is None else f'serially: {how}'}): "
        f"mu {mu_m:.6f}, order {r.K.nstates}, {t_m:.2f} s wall, "
        f"{c_m:.2f} s CPU; per iteration gamma / mu / mu with the fitted D: {_per(r)}; "
        f"{_polish(r)}"
    )
    # the same run without the SB10YD D-fit candidate (slicot_fits=False: the real-corner
    # fits alone, as before issue 26's quality fix) and without the final polish
    # (final_gamma_tol=None), for the before/after ratios
    for what, kw in (("slicot_fits=False", {"slicot_fits": False}),
                     ("final_gamma_tol=None", {"final_gamma_tol": None})):  # fmt: skip
        r0, t_0, c_0 = _timed_musyn(P, blk, ny, nu, iterations=3, dscale_order=4,
                                    omega=omega, **kw)  # fmt: skip
        mu_0 = _mu(P, r0.K, blk, ny, nu, omega)
        print(
            f"{name} musyn {what}: mu {mu_0:.6f}, order {r0.K.nstates}; defaults/this: "
            f"mu {mu_m / mu_0:.6f}, CPU time {c_m / c_0:.2f}x, wall {t_m / t_0:.2f}x"
        )
    if parallel:
        _compare_serial(name, P, ny, nu, omega, blk, r, (t_m, c_m))
    if skip_dkpy:
        return r.K
    K_d, (t_d, c_d, w_d) = _dkpy_run(P, ny, nu, omega, blk)
    mu_d = _mu(P, K_d, blk, ny, nu, omega)
    print(
        f"{name} dkpy: mu {mu_d:.6f}, order {K_d.nstates}, {t_d:.2f} s wall, {c_d + w_d:.2f} s "
        f"CPU ({c_d:.2f} s in this process, {w_d:.2f} s in its joblib workers)"
    )
    print(
        f"{name}: mu ratio musyn/dkpy {mu_m / mu_d:.6f} (target <= 1: "
        f"{'met' if mu_m <= mu_d else 'NOT met'}); speed-up {t_d / t_m:.1f}x "
        f"wall (p325 target >= 10x: {'met' if t_d / t_m >= 10 else 'NOT met'} by wall "
        f"time), {(c_d + w_d) / c_m:.1f}x CPU"
    )
    return r.K


def part2(skip_dkpy: bool) -> None:
    import dkpy

    print("== Mackenroth aircraft (dkpy example 6) ==")
    eg = dkpy.example_mackenroth2004_p430()
    P = control.ss(eg["P"].A, eg["P"].B, eg["P"].C, eg["P"].D)
    omega = 2 * np.pi * np.logspace(-2, 2, 100)
    _compare("aircraft", P, eg["n_y"], eg["n_u"], omega, np.array([[2, 2], [7, 8]]), skip_dkpy)


def part3(skip_dkpy: bool, fixed_order: bool = True) -> None:
    import dkpy

    print("== Skogestad & Postlethwaite p. 325 ==")
    eg = dkpy.example_skogestad2006_p325()
    P = control.ss(eg["P"].A, eg["P"].B, eg["P"].C, eg["P"].D)
    ny, nu = eg["n_y"], eg["n_u"]
    omega = np.logspace(-3, 3, 61)
    blk = np.array([[1, 1], [1, 1], [2, 2]])
    K_full = _compare("p325", P, ny, nu, omega, blk, skip_dkpy, parallel=True)
    for k in (2, 4) if fixed_order else ():
        t0 = time.perf_counter()
        r = musyn(P, blk, ny, nu, iterations=3, dscale_order=4, omega=omega, progress=False,
                  starts=(1.0,), order=k)  # fmt: skip
        t_k = time.perf_counter() - t0
        mu_k = _mu(P, r.K, blk, ny, nu, omega)
        mu_t = _mu(P, balred(K_full, k), blk, ny, nu, omega)
        print(
            f"p325 order {k}: direct (musyn(order={k}), D = I start) mu {mu_k:.4f} in "
            f"{t_k:.1f} s; balanced truncation of the full-order design mu {mu_t:.4f} "
            f"(ratio {mu_k / mu_t:.3f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-dkpy", action="store_true", help="skip the dkpy baselines")
    ap.add_argument("--parts", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--skip-fixed-order", action="store_true", help="part 3: speed and μ only")
    a = ap.parse_args()
    warnings.simplefilter("ignore", FutureWarning)
    if 1 in a.parts:
        part1()
    if 2 in a.parts:
        part2(a.skip_dkpy)
    if 3 in a.parts:
        part3(a.skip_dkpy, not a.skip_fixed_order)


if __name__ == "__main__":
    main()
