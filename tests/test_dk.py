"""D-K iteration (robust.dk.musyn), D-scaled plants, and the design pipeline's files.

The small problem: plant G = 5/(s+1) with an input-multiplicative complex uncertainty
weighted by W_i = 0.2 (s+1)/(0.05 s+1) and a sensitivity performance weight
W_p = (0.5 s+1)/(s+0.05); its plain H∞ design has μ ≈ 1.14, which D-K brings below 0.8
(frequency-dependent D scales matter because W_i and W_p live in different bands).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from extender.robust import dk
from extender.robust.dfit import fit_dscale
from extender.robust.dk import musyn, scale_plant
from extender.robust.hinf import hinfnorm
from extender.robust.mu import mu_sweep
from extender.robust.ties import MERIT_RTOL

OMEGA = np.logspace(-3, 3, 40)
BLK = [[1, 1], [1, 1]]


def _small_plant() -> control.StateSpace:
    """Inputs [w1, d, u], outputs [z1, e, y]: z1 = W_i u, e = W_p (G (u + w1) + d),
    y = G (u + w1) + d (D21 = [0, 1] is full row rank; D12 = [W_i(∞); ...] full column)."""
    s = control.tf("s")
    G = 5 / (s + 1)
    Wp = (0.5 * s + 1) / (s + 0.05)
    Wi = 0.2 * (s + 1) / (0.05 * s + 1)
    z = 0 * s
    rows = [[z, z, Wi], [Wp * G, Wp, Wp * G], [G, 1 + z, G]]
    num = [[list(np.atleast_1d(np.squeeze(t.num[0][0]))) for t in r] for r in rows]
    den = [[list(np.atleast_1d(np.squeeze(t.den[0][0]))) for t in r] for r in rows]
    return control.minreal(control.tf2ss(control.tf(num, den)), verbose=False)


@pytest.fixture(scope="module")
def small() -> control.StateSpace:
    return _small_plant()


@pytest.fixture(scope="module")
def run3(small):
    # the chain as it ran (final_gamma_tol=None): these tests read every iteration's
    # record and curve; the final polish replaces the best's (tests/test_dk_polish.py)
    return musyn(small, BLK, 1, 1, iterations=3, dscale_order=3, omega=OMEGA, progress=False,
                 final_gamma_tol=None)  # fmt: skip


def test_mu_decreases_and_respects_gamma(run3):
    """μ of the H∞ design (iteration 0) must drop by > 20 % after D-K (observed
    1.139 -> 0.777), the best controller is the one of lowest μ, and each iteration obeys
    the D-K theorem μ(CL_k) <= ||D_{k-1} CL_k D_{k-1}⁻¹||∞ <= γ_k (1 + gamma_tol): μ is
    a grid maximum, γ a verified H∞ norm, so the check is independent of the μ code."""
    h = run3.history
    assert len(h) == 4
    assert h[1].mu_upper_peak < h[0].mu_upper_peak
    assert min(x.mu_upper_peak for x in h) < 0.8 * h[0].mu_upper_peak
    # the best iterate: the lowest μ up to the tie band (a later iterate within 1e-3 of
    # the best does not replace it: robust.ties.MERIT_RTOL; with the SB10YD D-fit
    # candidate this run's iterates 2 and 3 are 8.5e-4 apart)
    low = min(x.mu_upper_peak for x in h)
    assert low <= run3.mu_upper_peak <= low * (1 + MERIT_RTOL)
    assert h[run3.best].mu_upper_peak == run3.mu_upper_peak
    # the K-step's low-edge weight w(s) = (s + 0.9 ω_c)/(s + ω_c), ω_c = ω_min/10, in
    # closed form: γ bounds |w(jω)| μ(ω) at every ω (w is a scalar, so μ(w M) = |w| μ(M))
    wc = OMEGA[0] / 10
    w_mag = np.sqrt((OMEGA**2 + (0.9 * wc) ** 2) / (OMEGA**2 + wc**2))
    for x, up in zip(h, run3.upper, strict=True):
        assert x.mu_lower_peak <= x.mu_upper_peak * (1 + 1e-9)
        # gamma_tol = 1e-3, plus μ's rtol
        assert np.max(w_mag * up) <= x.gamma * (1 + 2e-3)
    # iteration 0 is plain H∞: μ with D = I is σ̄ of the closed loop, so μ <= ||CL||∞
    assert h[0].fit_orders[-1] == 0
    # the best K stabilises the plant, and its closed loop's H∞ norm bounds μ
    assert np.max(run3.CL.poles().real) < 0
    assert run3.mu_upper_peak <= hinfnorm(run3.CL)[0] * (1 + 1e-6)
    assert len(run3.upper) == len(run3.lower) == 4
    assert all(u.shape == OMEGA.shape for u in run3.upper)


def _same(a, b) -> None:
    """Two runs agree: every step is deterministic, so to rounding (1e-9 relative)."""
    assert len(a.history) == len(b.history)
    for x, y in zip(a.history, b.history, strict=True):
        assert x.gamma == pytest.approx(y.gamma, rel=1e-9)
        assert x.mu_upper_peak == pytest.approx(y.mu_upper_peak, rel=1e-9)
        assert x.controller_order == y.controller_order
    assert a.best == b.best
    for m in "ABCD":
        np.testing.assert_allclose(getattr(a.K, m), getattr(b.K, m), rtol=1e-9, atol=1e-12)


def test_checkpoint_resume_matches_uninterrupted(small, tmp_path):
    """iterations=1 with a checkpoint, then iterations=2 resuming it, equals a fresh
    2-iteration run; the resumed run only computes the missing iteration."""
    ck = tmp_path / "ck.json"
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    musyn(small, BLK, 1, 1, iterations=1, checkpoint=ck, **kw)
    assert len(json.loads(ck.read_text())["history"]) == 2
    resumed = musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    fresh = musyn(small, BLK, 1, 1, iterations=2, **kw)
    _same(resumed, fresh)


def test_interrupted_run_resumes(small, tmp_path, monkeypatch):
    """A KeyboardInterrupt in the second μ-step leaves a checkpoint with one finished
    iteration; resuming reproduces the uninterrupted run."""
    ck = tmp_path / "ck.json"
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    real = dk.mu_sweep
    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(dk, "mu_sweep", flaky)
    with pytest.raises(KeyboardInterrupt):
        musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    assert len(json.loads(ck.read_text())["history"]) == 1
    monkeypatch.setattr(dk, "mu_sweep", real)
    resumed = musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    _same(resumed, musyn(small, BLK, 1, 1, iterations=2, **kw))


def test_checkpoint_of_other_problem_is_refused(small, tmp_path):
    ck = tmp_path / "ck.json"
    musyn(small, BLK, 1, 1, iterations=0, omega=OMEGA, progress=False, checkpoint=ck)
    with pytest.raises(ValueError, match="different problem"):
        musyn(small, BLK, 1, 1, iterations=0, omega=OMEGA[:-1], progress=False, checkpoint=ck)
    # the D-fit method is part of the problem: its fits, and so the chain, differ
    with pytest.raises(ValueError, match="different problem"):
        musyn(small, BLK, 1, 1, iterations=0, omega=OMEGA, progress=False, checkpoint=ck,
              dfit_method="trf")  # fmt: skip
    with pytest.raises(ValueError, match="dfit_method is 'lm'"):
        musyn(small, BLK, 1, 1, omega=OMEGA, progress=False, dfit_method="lm")


def test_multistart_checkpoints_resume(small, tmp_path):
    """Three starts with a checkpoint: start i > 0 writes ``ck.start<i>.json`` beside
    ``ck.json``; a second call loads all three and returns the same result without a
    K-step (hinfsyn is made to fail), and equals a run without checkpoints."""
    ck = tmp_path / "ck.json"
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    kw |= {"starts": (1.0, 0.5, 2.0), "start_iterations": 1}
    first = musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ck.json",
        "ck.start1.json",
        "ck.start2.json",
    ]
    assert [c for c, _ in first.starts] == [1.0, 0.5, 2.0]

    real = dk.hinfsyn

    def no_k_step(*a, **k):
        # only the final polish (final_gamma_tol), recomputed from the checkpoint's
        # best_plant, synthesises: the chain's K-steps are not run again
        if k.get("gamma_tol") != dk.MusynOptions().final_gamma_tol:
            raise AssertionError("a resumed, finished run must not synthesise")
        return real(*a, **k)

    mp = pytest.MonkeyPatch()
    mp.setattr(dk, "hinfsyn", no_k_step)
    try:
        again = musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    finally:
        mp.undo()
    _same(again, first)
    assert again.starts == first.starts and again.start == first.start
    _same(first, musyn(small, BLK, 1, 1, iterations=2, **kw))


def test_multistart_interrupted_in_the_start_phase_resumes(small, tmp_path, monkeypatch):
    """A KeyboardInterrupt in the second start's first μ-step: the first start's
    checkpoint is complete, the second's is absent or partial; resuming equals the
    uninterrupted run."""
    ck = tmp_path / "ck.json"
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    kw |= {"starts": (1.0, 0.5), "start_iterations": 1}
    real = dk.mu_sweep
    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:  # start 0 runs two μ-steps (start_iterations + 1)
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(dk, "mu_sweep", flaky)
    with pytest.raises(KeyboardInterrupt):
        musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    assert len(json.loads(ck.read_text())["history"]) == 2
    monkeypatch.setattr(dk, "mu_sweep", real)
    resumed = musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    _same(resumed, musyn(small, BLK, 1, 1, iterations=2, **kw))


def test_a_single_start_and_iterations_zero_run_one_chain(small):
    """``starts=(1.0,)`` is plain D-K from D = I; ``iterations=0`` (the H∞ design alone)
    runs only the first start whatever ``starts`` holds, and its controller is the
    single-start one."""
    kw = {"omega": OMEGA, "progress": False}
    h0 = musyn(small, BLK, 1, 1, iterations=0, **kw)
    h1 = musyn(small, BLK, 1, 1, iterations=0, starts=(1.0,), **kw)
    assert len(h0.starts) == 1 and h0.start == 1.0
    _same(h0, h1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"starts": ()}, "starts"),
        ({"starts": (1.0, 0.0)}, "starts"),
        ({"starts": (1.0, -2.0)}, "starts"),
        ({"starts": (1.0, np.nan)}, "starts"),
        ({"starts": (1.0, np.inf)}, "starts"),
        ({"starts": (1.0, 1.0)}, "distinct"),
        ({"starts": "abc"}, "starts"),
        ({"starts": 2.0}, "starts"),
        ({"start_iterations": -1}, "start_iterations"),
        ({"start_iterations": 1.5}, "start_iterations"),
        ({"start_iterations": True}, "start_iterations"),
    ],
)
def test_bad_starts_raise(small, kwargs, match):
    with pytest.raises(ValueError, match=match):
        musyn(small, BLK, 1, 1, iterations=1, omega=OMEGA, progress=False, **kwargs)


def test_scale_plant_against_frequency_response(small):
    """scale_plant = diag(D_z, I) P diag(D_w⁻¹, I) evaluated from the fits' transfer
    functions and P's own frequency response at several ω (tolerance 1e-9 relative: two
    exact evaluations of the same rational matrix)."""
    w = np.logspace(-2, 3, 80)
    fit = fit_dscale(w, np.abs(3.0 * (1j * w + 0.5) / (1j * w + 20.0)), tol=1e-6)
    Ps = scale_plant(small, BLK, [fit, None], 1, 1)
    for wk in (0.01, 0.3, 1.0, 7.0, 150.0):
        s = 1j * wk
        Pj = np.asarray(small(s))
        d = complex(fit.tf(s))
        L = np.diag([d, 1.0, 1.0])  # z1 scaled by D, e (performance block) and y by 1
        R = np.diag([1.0 / d, 1.0, 1.0])  # w1 by D⁻¹, d and u by 1
        np.testing.assert_allclose(np.asarray(Ps(s)), L @ Pj @ R, rtol=1e-9, atol=1e-12)


def test_scale_plant_repeated_and_full_blocks():
    """A repeated complex scalar [2, 0] scales both its channels; a full 1x2 block
    scales its 2 outputs by D and its 1 input by D⁻¹."""
    rng = np.random.default_rng(1)
    A = -np.diag(rng.uniform(1, 5, 3))
    P = control.ss(A, rng.normal(size=(3, 4)), rng.normal(size=(5, 3)), rng.normal(size=(5, 4)))
    w = np.logspace(-1, 2, 40)
    f1 = fit_dscale(w, np.abs(2 * (1j * w + 1) / (1j * w + 4)), tol=1e-6)
    f2 = fit_dscale(w, np.abs(0.5 * (1j * w + 3) / (1j * w + 0.2)), tol=1e-6)
    # blocks: Δ1 repeated 2x2 (2 z, 2 w), Δ2 full 1x2 (2 z, 1 w); then y (1) and u (1)
    Ps = scale_plant(P, [[2, 0], [1, 2]], [f1, f2], 1, 1)
    s = 1j * 2.5
    d1, d2 = complex(f1.tf(s)), complex(f2.tf(s))
    L = np.diag([d1, d1, d2, d2, 1.0])
    R = np.diag([1 / d1, 1 / d1, 1 / d2, 1.0])
    np.testing.assert_allclose(np.asarray(Ps(s)), L @ np.asarray(P(s)) @ R, rtol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"iterations": -1}, "iterations"),
        ({"iterations": True}, "iterations"),
        ({"iterations": 1.5}, "iterations"),
        ({"dscale_order": 30}, "dscale_order"),
        ({"omega": [1.0, -2.0, 3.0]}, "omega"),
        ({"omega": [1.0, 2.0]}, "omega"),
        ({"omega": [1.0, np.nan, 3.0]}, "omega"),
        ({"band_weight": 0.0}, "band_weight"),
        ({"band_weight": 1.5}, "band_weight"),
        ({"band_weight": True}, "band_weight"),
    ],
)
def test_bad_inputs_raise(small, kwargs, match):
    args = {"iterations": 1, "omega": OMEGA, "progress": False, **kwargs}
    with pytest.raises(ValueError, match=match):
        musyn(small, BLK, 1, 1, **args)


def test_band_weight_off_is_plain_dk(small):
    """band_weight=None synthesises on the D-scaled plant itself: iteration 0's γ is then
    the H∞ optimum of P (python-control's hinfsyn on the same plant, to the 1e-3 γ
    tolerance of both searches plus 1e-3 for control's own bisection)."""
    from threadpoolctl import threadpool_limits

    r = musyn(small, BLK, 1, 1, iterations=0, omega=OMEGA, progress=False, band_weight=None)
    with threadpool_limits(limits=1, user_api="blas"):  # OpenBLAS spin-waits: see robust.dk
        _, _, gam, _ = control.hinfsyn(small, 1, 1)
    assert r.history[0].gamma == pytest.approx(gam, rel=3e-3)
    assert r.history[0].controller_order == small.nstates


def test_band_weight_switches_on_when_low_edge_binds(run3, small):
    """The K-step plant is P (n states) plus block 1's D fit on its z and w (2 × order)
    plus, once some earlier iteration's μ at ω_min came within 1 % of its peak, the
    weight's state on each of the 2 outputs z. Counted from the controller orders (SB10AD
    returns controllers of the plant's order), which the weight logic does not set."""
    h = run3.history
    weighted = False
    for k in range(1, len(h)):
        up = run3.upper[k - 1]
        weighted = weighted or bool(up[0] >= 0.99 * up.max())
        fit_order = h[k - 1].fit_orders[0]
        assert h[k].controller_order == small.nstates + 2 * fit_order + 2 * weighted
    assert weighted  # this problem's μ peaks at the grid's low edge by iteration 2


@pytest.mark.slow
def test_two_measurement_design_below_one():
    """Issue 4's target: the two-measurement design has μ < 1 on [0.05, 1e5] rad/s, checked
    on a 400-point grid (twice the design grid's density) by an independent re-analysis
    of the unscaled analysis loop (slow: ~40 s on 2 cores). Measured 0.9888."""
    from extender.paper.design import analyze_controller
    from extender.paper.models import ExtenderProblem

    omega = np.logspace(np.log10(0.05), 5, 200)
    P, blk, nmeas, ncon = ExtenderProblem().generalized_plant(measurement="two")
    r = musyn(P, blk, nmeas, ncon, iterations=4, omega=omega, progress=False)
    sweep, stable = analyze_controller(
        r.K, measurement="two", omega=np.logspace(np.log10(0.05), 5, 400)
    )
    assert stable
    assert sweep.peak_upper < 1.0


def test_bad_structure_raises(small):
    with pytest.raises(ValueError, match="blk"):
        musyn(small, [[2, 1]], 1, 1, iterations=0, omega=OMEGA, progress=False)
    with pytest.raises(ValueError, match="fits"):
        scale_plant(small, BLK, [None], 1, 1)
    with pytest.raises(ValueError, match="outputs"):
        scale_plant(small, [[1, 1], [2, 1]], [None, None], 1, 1)


def _check_design_dir(out: Path) -> None:
    """Every controller written is read back by the Rust loader; its continuous matrices
    close a stable loop with the analysis plant (python-control's own LFT, independent
    of the design code), and μ recomputed on design.json's grid equals the file's
    mu_upper_peak (5e-3 relative: same sweep, closed loop assembled differently)."""
    import extender
    from extender.paper.models import ExtenderProblem
    from extender.robust import mu_sweep

    summary = json.loads((out / "design.json").read_text())
    omega = np.asarray(summary["omega"], float)
    for name in ("controller_full.json", "controller_reduced.json"):
        ctrl = extender.load_controller(out / name)
        meta = ctrl.metadata
        K = control.ss(*ctrl.continuous)
        assert ctrl.dt == pytest.approx(1e-3)
        assert K.nstates == ctrl.order
        P, blk, nmeas, ncon = ExtenderProblem().generalized_plant(
            measurement=str(meta["measurement"]), noise=False
        )
        CL = P.lft(K, nu=ncon, ny=nmeas)
        assert np.max(CL.poles().real) < 0
        assert bool(meta["closed_loop_stable"])
        blkc = np.column_stack([np.abs(blk[:, 0]), blk[:, 1]])
        sw = mu_sweep(CL, blkc, omega)
        assert sw.peak_upper == pytest.approx(float(meta["mu_upper_peak"]), rel=5e-3)
        assert meta["mu_kind"] == "complex"
        assert meta["omega_min"] == pytest.approx(omega[0])
        assert meta["omega_max"] == pytest.approx(omega[-1])
        assert int(meta["order_full"]) == summary["order_full"]
    for fig in (
        "fig13_wf",
        "fig14_wpf",
        "fig15_mu_iterations",
        "fig16_bode_reduced",
        "fig17_mu_reduced",
    ):
        assert (out / f"{fig}.png").stat().st_size > 1000


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``python -m extender.cli ARGS`` with its output captured."""
    cmd = [sys.executable, "-m", "extender.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_design_cli_shortened(tmp_path):
    """CI's shortened design: the H∞ step only (0 D-K iterations), 12 frequencies,
    reduced to 6 states; all files exist and the controllers re-verify."""
    out = tmp_path / "d"
    grid = ["--omega", "0.01", "1e5", "12"]
    res = _cli("design", "--out", str(out), "--iterations", "0", "--order", "6", *grid)
    assert res.returncode == 0, res.stderr
    _check_design_dir(out)
    ana = _cli("analyze", str(out / "controller_reduced.json"), *grid)
    assert ana.returncode == 0, ana.stderr
    assert "closed loop stable: True" in ana.stdout


@pytest.mark.slow
def test_design_cli_one_iteration(tmp_path):
    """One D-K iteration on a 30-point grid (slow: ~1 min on 2 cores)."""
    out = tmp_path / "d"
    res = _cli(
        "design", "--out", str(out), "--iterations", "1", "--omega", "0.01", "1e5", "30",
        timeout=900,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    _check_design_dir(out)
    h = json.loads((out / "design.json").read_text())["history"]
    assert h[1]["mu_upper_peak"] < h[0]["mu_upper_peak"]


def test_rejected_controller_is_replaced_by_a_relaxed_one(small):
    """``accept``: a rejected K-step controller is re-synthesised at γ (1 + gamma_relax).

    The rejection here is by call count (the first controller of every K-step), so the
    relaxed γ must sit gamma_relax above the optimal one (hinfsyn's 1e-3 tolerance), and
    an accept that rejects everything keeps the optimal controllers, marked unaccepted.
    """
    # final_gamma_tol=None: the K-steps alone (the final polish asks accept again, and
    # its γ is not the one relaxed; tests/test_dk_polish.py)
    kw = {"iterations": 0, "omega": OMEGA, "progress": False, "band_weight": None,
          "final_gamma_tol": None}  # fmt: skip
    plain = musyn(small, BLK, 1, 1, **kw)
    calls: list[int] = []

    def first_rejected(K: control.StateSpace) -> bool:
        calls.append(K.nstates)
        return len(calls) > 1

    relaxed = musyn(small, BLK, 1, 1, accept=first_rejected, gamma_relax=0.02, **kw)
    assert len(calls) == 2 and relaxed.history[0].accepted
    g0, g1 = plain.history[0].gamma, relaxed.history[0].gamma
    assert g0 * 1.02 * (1 - 2e-3) <= g1 <= g0 * 1.02 * (1 + 2e-3)
    never = musyn(small, BLK, 1, 1, accept=lambda K: False, **kw)
    assert not never.history[0].accepted
    assert never.history[0].gamma == pytest.approx(g0, rel=1e-12)
    with pytest.raises(ValueError, match="gamma_relax"):
        musyn(small, BLK, 1, 1, gamma_relax=0.5, **kw)


REAL_BLK = [[-1, 0], [1, 1]]


@pytest.fixture(scope="module")
def dgk2(small):
    return musyn(
        small,
        REAL_BLK,
        1,
        1,
        iterations=2,
        dscale_order=3,
        omega=OMEGA,
        mixed=True,
        progress=False,
    )


def test_dgk_with_a_real_block_reaches_complex_dk(dgk2, small):
    """The small problem with its uncertainty as a real scalar: D-G-K (mixed=True, G-scales
    in the K-step) must bring the mixed μ below 0.8 in 2 iterations, like complex D-K
    (module docstring; 3 complex iterations measured 0.778), while D-K with the mixed
    bound's D only diverged (1.109 -> 2.83 -> 2.76, measured). The reported peak must equal
    an independent mixed mu_sweep of the returned closed loop (deterministic: 1e-9)."""
    sw = mu_sweep(dgk2.CL, REAL_BLK, OMEGA)
    assert abs(sw.peak_upper - dgk2.mu_upper_peak) < 1e-9
    assert dgk2.mu_upper_peak < 0.8
    assert np.all(np.linalg.eigvals(dgk2.CL.A).real < 0)


def test_dgk_checkpoint_resume_matches_uninterrupted(dgk2, small, tmp_path):
    """D-G-K stores its G-scaled plant in the checkpoint: the initial design alone, then
    resuming to the fixture's 2 iterations (the other starts run fresh), must reproduce the
    uninterrupted run: the same chain chosen, the same μ peaks exactly."""
    ck = tmp_path / "dgk.json"
    kw = dict(dscale_order=3, omega=OMEGA, mixed=True, progress=False, checkpoint=ck)
    musyn(small, REAL_BLK, 1, 1, iterations=0, **kw)
    assert "gplant" in json.loads(ck.read_text())
    r = musyn(small, REAL_BLK, 1, 1, iterations=2, **kw)
    assert r.start == dgk2.start
    assert [h.mu_upper_peak for h in r.history] == [h.mu_upper_peak for h in dgk2.history]


def test_failed_k_step_keeps_the_best_controller(small, monkeypatch):
    """A K-step whose scaled plant violates an H∞ assumption ends the iteration with the
    best controller so far and says why; on the unscaled plant the error propagates."""
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    kw |= {"starts": (1.0,)}  # one chain: the second hinfsyn call is its iteration 1
    ref = musyn(small, BLK, 1, 1, iterations=1, **kw)
    real = dk.hinfsyn
    calls = {"n": 0}

    def fails_second(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise dk._hinf.HinfError("(C2, A) is not detectable: injected")
        return real(*a, **k)

    monkeypatch.setattr(dk, "hinfsyn", fails_second)
    r = musyn(small, BLK, 1, 1, iterations=3, **kw)
    assert len(r.history) == 1 and r.best == 0
    assert "K-step 1 failed" in r.stopped and "injected" in r.stopped
    # the chain's record of its best (the final polish re-solved its K-step: unpolished)
    kept = r.unpolished or r.history[r.best]
    assert kept.mu_upper_peak == ref.history[0].mu_upper_peak
    assert r.mu_upper_peak <= kept.mu_upper_peak
    assert ref.stopped == ""

    def always(*a, **k):
        raise dk._hinf.HinfError("(A, B2) is not stabilisable: injected")

    monkeypatch.setattr(dk, "hinfsyn", always)
    with pytest.raises(dk._hinf.HinfError, match="stabilisable"):
        musyn(small, BLK, 1, 1, iterations=1, **kw)


@pytest.mark.slow  # a CLI design and analysis round trip: 55 s of CI's budget
def test_analyze_uses_the_files_own_problem(tmp_path):
    """A controller designed with k_e real and mixed μ is analysed on its own problem
    (from the file's metadata) with mixed μ, without repeating --config/--mixed: the
    printed peak equals an in-process mixed analysis of that problem (to the 4 printed
    digits) and differs from the paper problem's complex one."""
    from extender.export import load_controller
    from extender.paper.design import analyze_controller
    from extender.paper.models import ExtenderProblem

    out = tmp_path / "d"
    example = Path(__file__).resolve().parents[1] / "examples" / "real_environment.toml"
    grid = ["--omega", "0.01", "1e5", "12"]
    res = _cli(
        "design", "--out", str(out), "--no-figures", "--config", str(example), "--mixed",
        "--disturbance", "human", "--iterations", "0", "--order", "6", *grid,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    path = out / "controller_reduced.json"
    ana = _cli("analyze", str(path), *grid)
    assert ana.returncode == 0, ana.stderr
    assert "mu (mixed)" in ana.stdout
    K = control.ss(*load_controller(path).continuous)
    om = np.logspace(-2, 5, 12)
    kw = {"omega": om, "disturbance": "human"}
    mixed, _ = analyze_controller(K, ExtenderProblem(k_real=True), mixed=True, **kw)
    complex_, _ = analyze_controller(K, ExtenderProblem(), **kw)
    assert f"upper peak {mixed.peak_upper:.4f}" in ana.stdout
    assert abs(mixed.peak_upper - complex_.peak_upper) > 1e-3 * complex_.peak_upper


def test_analyze_rejects_an_unknown_problem_field(tmp_path):
    """A file whose stored problem has a field this version does not know is refused
    with a message naming the field, not a bare TypeError."""
    from extender.export import export_controller

    path = tmp_path / "k.json"
    s = control.tf("s")
    export_controller(0.03 * (s + 5) / s * 100 / (s + 100), path, problem={"k_wobble": 1.0})
    ana = _cli("analyze", str(path), "--omega", "0.01", "1e5", "6")
    assert ana.returncode != 0
    assert "metadata.problem has fields ['k_wobble']" in ana.stderr


def test_breakdown_per_iteration(small, tmp_path):
    """MATLAB musyn's breakdown per iteration, checked against an independent evaluation:
    with a checkpoint the fits made after the last iteration are stored, so "μ with the
    fitted D" is recomputed here as max_ω σ̄(D_fit M D_fit⁻¹) from the fits' transfer
    functions and the closed loop's own frequency response (python-control, not the
    sweep's), to 1e-9 relative; the fit cannot beat the exact per-frequency D (complex
    scalar blocks: the D bound is convex in log D, so the sweep's D is optimal to its
    1e-6 tolerance), and its grid peak cannot exceed its continuous-frequency bound."""
    from extender.robust.dk_checkpoint import fit_from_json
    from extender.robust.systems import lft as _lft

    ck = tmp_path / "ck.json"
    r = musyn(
        small, BLK, 1, 1, iterations=1, dscale_order=3, omega=OMEGA, progress=False,
        band_weight=None, checkpoint=ck, stop_tol=0.0, starts=(1.0,),
    )  # fmt: skip
    assert r.mu_kind == "complex"
    state = json.loads(ck.read_text())
    # the chain's record of its last iteration (the final polish's record, history[-1]
    # when it is the best, has no D-step: its controller was not fitted)
    last = r.unpolished or r.history[-1]
    assert last.index == r.history[-1].index
    assert last.mu_fit_peak is not None and last.fit_bound is not None
    fit = fit_from_json(state["fits"][0])
    K = control.ss(*(np.asarray(state["best_K"][m]) for m in "ABCD"))
    assert r.best == 1
    CL = _lft(small, K, 1, 1)
    peak = 0.0
    for wk in OMEGA:
        d = complex(fit.tf(1j * wk))
        Mk = np.asarray(CL(1j * wk))
        Ms = np.diag([d, 1.0]) @ Mk @ np.diag([1 / d, 1.0])
        peak = max(peak, float(np.linalg.norm(Ms, 2)))
    assert last.mu_fit_peak == pytest.approx(peak, rel=1e-9)
    assert last.fit_loss == pytest.approx(peak / last.mu_upper_peak - 1, rel=1e-9, abs=1e-12)
    assert last.fit_loss >= -1e-6
    assert last.mu_fit_peak <= last.fit_bound * (1 + 1e-6)
    # the D-K chain: iteration k's controller certifies γ_{k+1} <= ‖D_k M_k D_k⁻¹‖∞
    first = r.history[0]
    assert r.history[1].gamma <= first.fit_bound * (1 + 2e-3)


def test_distillation_first_d_fits():
    """S&P's distillation DK benchmark (Multivariable Feedback Control §8.12.4) from D = I
    alone (``starts=(1.0,)``), two iterations (a few seconds). Independent references: the
    H∞ design's μ is 1.1798 in S&P's own script and 1.1818 in the book (1e-3 relative: γ
    tolerance and grid). After the first D-fit the references reach 1.0275 (script) and
    1.0238 (book); a single chain from D = I reaches 1.0357 / 1.0321 here (either fit
    method; 1.0352 / 1.0312 with the γ search of earlier releases) and 1.0466 / 1.0419
    with Levenberg-Marquardt fits (it depends on the fits' last digits, see
    robust.dk "Where D-K loses"), so these bounds guard the level of a single chain; the
    targets are met by the default starts (next test)."""
    from extender.robust.textbook import distillation_dk

    P, blk, ny, nu, w = distillation_dk()
    r = musyn(
        P, blk, ny, nu, iterations=2, dscale_order=4, omega=w, progress=False,
        stop_tol=0.0, patience=2, starts=(1.0,),
    )  # fmt: skip
    mu = [h.mu_upper_peak for h in r.history]
    assert mu[0] == pytest.approx(1.1798, rel=1e-3)
    assert mu[1] <= 1.050
    assert mu[2] <= 1.045
    # the start's summary is the chain's best μ (before the final polish of that iterate)
    chain_best = (r.unpolished or r.history[r.best]).mu_upper_peak
    assert r.starts == [(1.0, pytest.approx(chain_best))]
    assert min(mu) <= chain_best
    for h in r.history:
        assert h.mu_lower_peak >= 0.99 * h.mu_upper_peak  # exact μ on this problem


def test_distillation_targets():
    """Issue 13's targets on S&P's distillation benchmark with musyn's default starts
    (D = c·I for c in 1, 0.6, 1.7; two iterations each, the best chain goes on): μ <= 1.021
    after 2 D-fits and <= 1.000 within 6 iterations (S&P's own script: 1.0207 and 0.9998;
    the book's optimum with fixed 3rd-order D is 0.974). Measured: the c = 0.6 chain,
    1.3073, 1.0162, 0.9682, then 0.9684 (~4-6 s on 2 cores)."""
    from extender.robust.textbook import distillation_dk

    P, blk, ny, nu, w = distillation_dk()
    r = musyn(
        P, blk, ny, nu, iterations=6, dscale_order=4, omega=w, progress=False,
        stop_tol=0.0, patience=6,
    )  # fmt: skip
    mu = [h.mu_upper_peak for h in r.history]
    assert mu[2] <= 1.021
    assert min(mu) <= 1.000
    assert [c for c, _ in r.starts] == [1.0, 0.6, 1.7]
    # the chosen chain is the start whose μ after the start phase was lowest
    assert r.start == min(r.starts, key=lambda cm: cm[1])[0]
    # the best iterate: the lowest μ up to the tie band (a later iterate within 1e-3 of
    # the best does not replace it: robust.ties.MERIT_RTOL)
    assert min(mu) <= r.mu_upper_peak <= min(mu) * (1 + MERIT_RTOL)
    for h in r.history:
        assert h.mu_lower_peak >= 0.99 * h.mu_upper_peak


def test_distillation_targets_with_trf_fits():
    """The same targets with ``dfit_method="trf"`` (scipy's trust-region fits, one start
    at a time), 2 iterations: measured 1.3073, 1.0162, 0.9682, the batch fits' values to
    4 digits on this problem (~8-12 s on 2 cores)."""
    from extender.robust.textbook import distillation_dk

    P, blk, ny, nu, w = distillation_dk()
    r = musyn(
        P, blk, ny, nu, iterations=2, dscale_order=4, omega=w, progress=False,
        stop_tol=0.0, patience=6, dfit_method="trf",
    )  # fmt: skip
    mu = [h.mu_upper_peak for h in r.history]
    assert mu[2] <= 1.000
    assert r.start == min(r.starts, key=lambda cm: cm[1])[0]


def test_distillation_plant_against_its_transfer_functions():
    """textbook.distillation_dk's state space against the book's transfer functions
    evaluated directly at several s, against C (sI − A)⁻¹ B + D by one dense solve (1e-9
    relative: two exact evaluations; python-control's own ``P(s)`` is not used, it loses
    ~6 digits at s = 1e-3 j on this plant)."""
    from extender.robust.textbook import distillation_dk

    P, _, _, _, _ = distillation_dk()
    g0 = np.array([[87.8, -86.4], [108.2, -109.6]])
    for s in (1e-3j, 0.1j, 1j, 3 + 2j, 50j):
        G = g0 / (75 * s + 1)
        wi = (s + 0.2) / (0.5 * s + 1)
        wp = (s / 2 + 0.05) / (s + 1e-4)
        eye, zero = np.eye(2), np.zeros((2, 2))
        ref = np.block(
            [
                [zero, zero, wi * eye],
                [wp * G, wp * eye, wp * G],
                [-G, -eye, -G],
            ]
        )
        A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
        Ps = C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D
        np.testing.assert_allclose(Ps, ref, rtol=1e-9, atol=1e-12)


def test_score_chooses_the_controller_kept(small, tmp_path):
    """musyn(score=): the controller kept is the accepted one of lowest score, not of
    lowest μ; here the score prefers the *fewest* states, so the initial H∞ design
    (iteration 0, the smallest K) is kept although D-K lowered μ. Scores are recorded per
    iteration, and a checkpointed run resumes to the same choice."""
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    r = musyn(small, BLK, 1, 1, iterations=2, score=lambda K: float(K.nstates), **kw)
    orders = [h.controller_order for h in r.history]
    assert [h.score for h in r.history] == [float(o) for o in orders]
    assert r.best == int(np.argmin(orders)) == 0
    assert r.K.nstates == orders[0]
    assert min(h.mu_upper_peak for h in r.history) < r.history[0].mu_upper_peak
    ck = tmp_path / "ck.json"
    musyn(small, BLK, 1, 1, iterations=1, checkpoint=ck, score=lambda K: float(K.nstates), **kw)
    resumed = musyn(
        small, BLK, 1, 1, iterations=2, checkpoint=ck, score=lambda K: float(K.nstates), **kw
    )
    assert resumed.best == r.best and [h.score for h in resumed.history] == [
        h.score for h in r.history
    ]
    # the checkpoint of a scored run is not the unscored run's
    with pytest.raises(ValueError, match="different problem"):
        musyn(small, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)


def test_bad_score_raises(small):
    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False}
    with pytest.raises(ValueError, match="score is 3"):
        musyn(small, BLK, 1, 1, iterations=1, score=3, **kw)
    with pytest.raises(ValueError, match="score"):
        musyn(small, BLK, 1, 1, iterations=1, score=lambda K: float("nan"), **kw)


def test_least_bound_certifies_only_what_it_must():
    """_least_bound picks the round of lowest certified bound (the first on ties), given
    that a round's grid peak is a lower bound on its bound: rounds are certified in order
    of grid peak until the best bound is below every remaining grid peak. Against
    certifying all rounds, on random cases with bound = grid peak × (1 + slack)."""
    from extender.robust.dk_dstep import _least_bound

    rng = np.random.default_rng(5)
    saved = 0
    for _ in range(200):
        k = int(rng.integers(1, 6))
        grid = 1.0 + rng.random(k)
        bound = grid * (1.0 + rng.choice([0.0, 1e-4, 0.05, 0.5], size=k))
        tried = [([None], float(g)) for g in grid]
        calls = []

        def certify(fits, _b=bound, _t=tried, _c=calls):
            i = next(j for j, t in enumerate(_t) if t[0] is fits)
            _c.append(i)
            return float(_b[i])

        got = _least_bound(tried, {}, certify)
        assert got == int(np.argmin(bound))
        assert len(set(calls)) == len(calls)  # each round certified at most once
        saved += k - len(calls)
    assert saved > 0
    assert _least_bound([([None], 1.0), ([None], 2.0)], {}, None) == 1
