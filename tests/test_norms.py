"""The verified H∞ norm (extender.robust.hinfnorm) on ill-conditioned realizations, against
references computed apart from SLICOT AB13DD: closed forms of diagonal systems, a scalar
closed form maximised by scipy, direct evaluation by a dense LU solve, and the bilinear map's
exact equality of continuous and discrete norms.

Tolerance: 1e-6 relative (the accuracy hinfnorm promises; its level-set iteration stops at
1e-7 and its final value is evaluated with extended-precision refinement).
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
import scipy.optimize
import slycot

from extender.robust import hinfnorm
from extender.robust.systems import lft as _lft

REL = 1e-6


def _resonance(wn: float, zeta: float, k: float = 1.0) -> tuple[np.ndarray, ...]:
    """k wn²/(s² + 2ζ wn s + wn²) in a modal form; peak k/(2ζ√(1-ζ²)) at wn√(1-2ζ²)."""
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    return A, np.array([[0.0], [1.0]]), np.array([[k * wn**2, 0.0]]), np.zeros((1, 1))


def _first_order(a: float, k: float) -> tuple[np.ndarray, ...]:
    """k/(s + a): peak k/a at DC."""
    return np.array([[-a]]), np.array([[1.0]]), np.array([[k]]), np.zeros((1, 1))


def _diag(*parts: tuple[np.ndarray, ...]) -> control.StateSpace:
    from scipy.linalg import block_diag

    A = block_diag(*[p[0] for p in parts])
    B = block_diag(*[p[1] for p in parts])
    C = block_diag(*[p[2] for p in parts])
    D = block_diag(*[p[3] for p in parts])
    return control.ss(A, B, C, D)


def _chain(poles: list[float], gains: list[float], wn: float, zeta: float) -> control.StateSpace:
    """Π gains_i/(s + poles_i) · wn²/(s² + 2ζ wn s + wn²) as a cascade whose matrices hold
    the gains and poles exactly (lower bidiagonal plus a companion block): the stored
    realization's transfer function is the closed form of the same floats, however
    ill-conditioned A is (gains up to 1e6, poles 1e-4 ... 1e4 rad/s)."""
    n = len(poles) + 2
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    for i, (p, k) in enumerate(zip(poles, gains, strict=True)):
        A[i, i] = -p
        A[i + 1, i] = k  # next section's input is k x_i
    j = len(poles)
    A[j, j + 1] = 1.0  # resonance: x_j' = x_{j+1}, x_{j+1}' = -wn² x_j - 2ζ wn x_{j+1} + u
    A[j + 1, j] = -(wn**2)
    A[j + 1, j + 1] = -2 * zeta * wn
    # the last first-order section feeds the resonance's input (row j + 1)
    A[j, j - 1] = 0.0
    A[j + 1, j - 1] = gains[-1]
    C = np.zeros((1, n))
    C[0, j] = wn**2
    return control.ss(A, B, C, np.zeros((1, 1)))


def _chain_mag(poles: list[float], gains: list[float], wn: float, zeta: float, w: float) -> float:
    mag = 1.0
    for p, k in zip(poles, gains, strict=True):
        mag *= k / np.hypot(w, p)
    return float(mag * wn**2 / np.hypot(wn**2 - w**2, 2 * zeta * wn * w))


def test_lightly_damped_resonance_among_slow_and_fast_poles() -> None:
    """cond(A) ≥ 1e12 from the poles alone (1e-6 ... 1e6 rad/s) and a ζ = 1e-5 resonance
    whose peak is 2e-4 rad/s wide: σ̄ of a diagonal system is the largest channel's."""
    z = 1e-5
    peak_res = 1e-4 / (2 * z * np.sqrt(1 - z**2))  # 5.00000000025
    G = _diag(
        _resonance(10.0, z, k=1e-4),
        _first_order(1e-6, 4e-6),  # 4 at DC
        _first_order(1e6, 3e6),  # 3 at DC
    )
    assert np.linalg.cond(G.A) >= 1e12
    nrm, w = hinfnorm(G)
    assert nrm == pytest.approx(peak_res, rel=REL)
    assert w == pytest.approx(10.0 * np.sqrt(1 - 2 * z**2), rel=1e-6)


def test_badly_scaled_cascade() -> None:
    """A cascade with gains 1e6 ... 1e-6, poles 1e-3 ... 1e3 rad/s and a ζ = 1e-5 resonance
    at 1 rad/s: cond(A) ≥ 1e12, entries over 12 decades, DC gain 1 and a peak of 50.
    Reference: the closed-form magnitude of the same floats at 0 and maximised by scipy
    in log ω from a dense grid's best point."""
    poles, gains = [1e3, 1e-3], [1e6, 1e-6]
    wn, zeta = 1.0, 1e-5
    G = _chain(poles, gains, wn, zeta)
    assert np.linalg.cond(G.A) >= 1e12
    grid = np.concatenate([np.logspace(-6, 6, 20001), [wn * np.sqrt(1 - 2 * zeta**2)]])
    grid.sort()
    mags = np.array([_chain_mag(poles, gains, wn, zeta, w) for w in grid])
    i = int(mags.argmax())
    lo, hi = np.log(grid[max(i - 1, 0)]), np.log(grid[min(i + 1, len(grid) - 1)])
    res = scipy.optimize.minimize_scalar(
        lambda x: -_chain_mag(poles, gains, wn, zeta, np.exp(x)), bounds=(lo, hi),
        method="bounded", options={"xatol": 1e-12},
    )  # fmt: skip
    ref = max(-res.fun, _chain_mag(poles, gains, wn, zeta, 0.0))
    nrm, w = hinfnorm(G)
    assert ref == pytest.approx(50.0, rel=1e-3)
    assert nrm == pytest.approx(ref, rel=REL)
    assert w == pytest.approx(np.exp(res.x), rel=1e-6)


def test_near_cancellation_at_dc() -> None:
    """(s + ε)/(s + 1.5 ε) · 100/(s + 100) with ε = 1e-7, as 1 − 0.5 ε/(s + 1.5 ε) in
    series with the lag: a pole-zero pair near the origin that nearly cancels, so the DC
    gain (2/3) is far below the plateau (→ 1). Reference: the scalar closed form,
    maximised by scipy in log ω."""
    eps = 1e-7
    A = np.array([[-1.5 * eps, 0.0], [-0.5 * eps * 100.0, -100.0]])
    B = np.array([[1.0], [100.0]])
    C = np.array([[0.0, 1.0]])
    G = control.ss(A, B, C, np.zeros((1, 1)))

    def mag(logw: float) -> float:
        w = np.exp(logw)
        return float(np.sqrt((w**2 + eps**2) / (w**2 + (1.5 * eps) ** 2) / (1 + (w / 100) ** 2)))

    res = scipy.optimize.minimize_scalar(
        lambda x: -mag(x), bounds=(np.log(1e-9), np.log(1e3)), method="bounded",
        options={"xatol": 1e-12},
    )  # fmt: skip
    nrm, _ = hinfnorm(G)
    assert nrm == pytest.approx(-res.fun, rel=REL)
    assert abs(complex(G(0))) == pytest.approx(2 / 3, rel=1e-9)


def _dk_loop() -> control.StateSpace:
    z = np.load(Path(__file__).parent / "data" / "hinf_dk_iteration4.npz")
    P = control.ss(z["A"], z["B"], z["C"], z["D"])
    K = control.ss(z["KA"], z["KB"], z["KC"], z["KD"])
    return _lft(P, K, 1, 1)


def test_dk_loop_where_ab13dd_is_wrong() -> None:
    """The 122-state D-K loop (‖A‖ = 1e12, cond(A) ≈ 1e17): AB13DD with its own
    equilibration reports 1.19 at ω = 0, but σ̄(G(0)) is 1.0253 (1.02529893 in 40-digit
    arithmetic) and the peak is 1.08032 near 5.09 rad/s. Reference: plain LU solves on
    the original realization, at the returned frequency and on a dense grid around it."""
    CL = _dk_loop()
    A, B, C, D = (np.asarray(getattr(CL, m)) for m in "ABCD")
    n = A.shape[0]
    g_slicot, _ = slycot.ab13dd(
        "C", "I", "S", "D", n, B.shape[1], C.shape[0], A, np.eye(n), B, C, D, 1e-10
    )

    def sv(w: float) -> float:
        G = C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D
        return float(np.linalg.svd(G, compute_uv=False)[0])

    nrm, w = hinfnorm(CL)
    assert nrm == pytest.approx(sv(w), rel=1e-6)
    grid = np.linspace(4.0, 6.5, 251)
    assert max(sv(x) for x in grid) <= nrm * (1 + 1e-6)
    assert nrm == pytest.approx(1.080325, abs=2e-6)
    assert g_slicot > 1.1  # the failure this guards against (documents AB13DD's answer)


def test_discrete_equals_continuous_through_tustin() -> None:
    """Tustin maps the jω axis onto the unit circle, so ‖G_d‖∞ = ‖G‖∞ exactly; the peak
    frequency maps by ω_d = (2/dt) atan(ω dt / 2)."""
    G = _chain([0.5, 2e3], [1e3, 2.0], 20.0, 0.01)
    dt = 1e-3
    Gd = control.c2d(G, dt, method="tustin")
    nc, wc = hinfnorm(G)
    nd, wd = hinfnorm(Gd)
    assert nd == pytest.approx(nc, rel=REL)
    assert wd == pytest.approx(2 / dt * np.arctan(wc * dt / 2), rel=1e-5)


def test_inputs_and_unstable() -> None:
    """TransferFunction, (A, B, C, D) tuples and discrete tuples are accepted; an unstable
    system (continuous Re ≥ 0, discrete |z| ≥ 1) has an infinite norm."""
    tf = control.tf([2.0], [1.0, 1.0])
    assert hinfnorm(tf)[0] == pytest.approx(2.0, rel=1e-9)
    assert hinfnorm(([[-1.0]], [[1.0]], [[2.0]], [[0.0]]))[0] == pytest.approx(2.0, rel=1e-9)
    assert hinfnorm(([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1))[0] == pytest.approx(2.0, rel=1e-9)
    assert hinfnorm(([[1.0]], [[1.0]], [[1.0]], [[0.0]]))[0] == np.inf
    assert hinfnorm(([[1.5]], [[1.0]], [[1.0]], [[0.0]], 0.1))[0] == np.inf
    with pytest.raises(TypeError, match="expected a control.StateSpace"):
        hinfnorm("not a system")
    with pytest.raises(ValueError, match="non-finite"):
        hinfnorm(([[np.nan]], [[1.0]], [[1.0]], [[0.0]]))


def test_fast_evaluator_above_slow_poles(monkeypatch: pytest.MonkeyPatch) -> None:
    """The D-scaled loops of S&P's distillation D-K (D fits with corners up to ~1e3 rad/s,
    W_P's pole at 1e-4 rad/s), as musyn certifies them: TB05AD disagrees with LU near
    ω = 0 but agrees from some pole magnitude up, so it serves above that and LU below
    (``hess_above``), and the norm is AB13DD's, checked. Reference for each such loop:
    σ̄ by a dense LU solve at the returned frequency and on a log grid of 1201 points over
    [1e-6, 1e6] rad/s (plus DC), none of which may exceed it."""
    from extender.robust import dk, norms
    from extender.robust.textbook import distillation_dk

    seen: list[control.StateSpace] = []
    real = dk.hinfnorm

    def recording(sys: control.StateSpace, **kw: float) -> tuple[float, float]:
        seen.append(sys)
        return real(sys, **kw)

    monkeypatch.setattr(dk, "hinfnorm", recording)
    P, blk, ny, nu, w = distillation_dk()
    dk.musyn(P, blk, ny, nu, iterations=2, dscale_order=4, omega=w, progress=False,
             starts=(1.0,))  # fmt: skip
    checked = 0
    for CL in seen:
        A, B, C, D = (np.asarray(getattr(CL, m), float) for m in "ABCD")
        if norms._Problem(A, B, C, D, 0.0)._fast.__name__ != "hess_above":
            continue
        n = A.shape[0]

        def sv(x: float, A=A, B=B, C=C, D=D, n=n) -> float:
            G = C @ np.linalg.solve(1j * x * np.eye(n) - A, B) + D
            return float(np.linalg.svd(G, compute_uv=False)[0])

        nrm, wp = hinfnorm(CL)
        assert nrm == pytest.approx(sv(wp), rel=REL)
        assert max(sv(x) for x in np.r_[0.0, np.logspace(-6, 6, 1201)]) <= nrm * (1 + REL)
        checked += 1
    assert checked >= 1
