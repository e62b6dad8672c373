"""Batched mixed-μ sweep (scalar-D structures): bounded G coordinates and per-row scaling.

References: finite differences (gradient in the bounded coordinates), the mixed-μ upper
bound posed as an LMI and solved by cvxpy/Clarabel (independent of the code under test),
exact homogeneity μ(cM) = |c| μ(M), and the certificates of every returned bound.
"""

from __future__ import annotations

import math
import warnings

import control
import cvxpy as cp
import numpy as np
import pytest

from extender.robust import mu as mm
from extender.robust import mu_sweep

_PAPER_BLK = [[-1, 0], [-1, 0], [-1, 0], [1, 0], [1, 0], [1, 1]]


def _system(seed: int, n: int = 10, p: int = 6) -> control.StateSpace:
    """Seeded random stable n-state p×p system (spectral abscissa −0.2 rad/s), scaled so
    that σ̄(D) = 1 (μ of order 1 at high frequency)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.2) * np.eye(n)
    B, C, D = (rng.standard_normal(sh) for sh in ((n, p), (p, n), (p, p)))
    return control.ss(A, B, C, D / np.linalg.norm(D, 2))


def _lmi_upper(M: np.ndarray, blk: list[list[int]], rtol: float = 1e-5) -> float:
    """Fan-Tits-Doyle bound min β s.t. Mᴴ D M + j(G M − Mᴴ G) ⪯ β² D, D ⪰ I diagonal,
    G real diagonal on the real blocks (1×1 blocks only), by bisection on β to ``rtol``
    with cvxpy/Clarabel: an independent solver of the same convex problem."""
    kinds = ["real" if c == 0 and r < 0 else "other" for r, c in blk]
    n = M.shape[0]
    scale = float(np.linalg.norm(M, 2))
    Mn = M / scale
    d = cp.Variable(n)
    g = cp.Variable(n)
    b2 = cp.Parameter(nonneg=True)
    D = cp.diag(d)
    G = cp.diag(g)
    L = Mn.conj().T @ D @ Mn + 1j * (G @ Mn - Mn.conj().T @ G) - b2 * D
    cons = [(L + L.H) / 2 << 0, d >= 1]
    cons += [g[i] == 0 for i, k in enumerate(kinds) if k != "real"]
    prob = cp.Problem(cp.Minimize(0), cons)

    def feasible(beta: float) -> bool:
        b2.value = beta**2
        with warnings.catch_warnings():
            # "solution may be inaccurate" is reported through the status, handled here
            warnings.simplefilter("ignore", UserWarning)
            try:
                prob.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                return False  # counted infeasible: can only raise the reference bound
        return prob.status in ("optimal", "optimal_inaccurate")

    lo, hi = 0.0, 1.001
    assert feasible(hi)  # μ ≤ σ̄ = 1: D = I, G = 0 is feasible at β = 1
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi * scale


def _check_point(M: np.ndarray, blk: list[list[int]], b: mm.MuBounds) -> None:
    """Certificates of one sweep point, recomputed here with plain numpy."""
    sc = b.scalings
    Mt = sc.D_left @ M @ np.linalg.inv(sc.D_right)
    GM = sc.G_hat @ Mt
    lam = np.linalg.eigvalsh(Mt.conj().T @ Mt + 1j * (GM - GM.conj().T))[-1]
    # upper: the returned scalings certify exactly the returned value (rounding only)
    assert math.sqrt(max(lam, 0.0)) == pytest.approx(b.upper, rel=1e-9)
    assert b.lower <= b.upper
    if b.lower > 0:
        # lower: I − MΔ singular (σ_min tiny against 1 + ‖MΔ‖), σ̄(Δ) = 1/lower
        MD = M @ b.delta
        smin = np.linalg.svd(np.eye(M.shape[0]) - MD, compute_uv=False)[-1]
        assert smin <= 1e-8 * (1 + np.linalg.norm(MD, 2))
        assert np.linalg.norm(b.delta, 2) * b.lower == pytest.approx(1.0, rel=1e-9)
        real = [i for i, (r, c) in enumerate(blk) if c == 0 and r < 0]
        assert np.all(np.diag(b.delta)[real].imag == 0)


@pytest.mark.parametrize("near_limit", [False, True])
def test_bounded_coordinates_gradient_matches_finite_differences(near_limit: bool) -> None:
    """∇ of the smoothed λ_max in the bounded coordinates (log t', θ) against central
    differences (step 1e-6: truncation ~1e-12 times the third derivative, rounding ~1e-10;
    tolerance 1e-5 relative to the gradient's norm), at random points and close to the
    decoupling limit θ = π/2 of one real entry, where γ = tan((π/2) sin θ) ~ 1e4."""
    s = mm.parse_blk(_PAPER_BLK)
    bt = mm._Batch(s)
    rng = np.random.default_rng(3)
    m = 4
    Mp = rng.standard_normal((m, 6, 6)) + 1j * rng.standard_normal((m, 6, 6))
    Z = 0.5 * rng.standard_normal((m, bt.nx))
    if near_limit:
        Z[:, bt.k] = 0.5 * math.pi - 1e-2
    gs = np.full(m, 2.0)
    tau = np.full(m, 50.0)
    _, g, _ = mm._f_batch_z(bt, Mp, Z, tau, gs)
    h = 1e-6
    for j in range(bt.nx):
        E = np.zeros_like(Z)
        E[:, j] = h
        fp = mm._f_batch_z(bt, Mp, Z + E, tau, gs)[0]
        fm = mm._f_batch_z(bt, Mp, Z - E, tau, gs)[0]
        fd = (fp - fm) / (2 * h)
        np.testing.assert_allclose(g[:, j], fd, atol=1e-5 * np.abs(g).max())


def test_bounded_coordinates_round_trip() -> None:
    """x → z → x is the identity (to rounding) for finite ĝ within the clamp, and z → x
    maps θ = π/2 to a finite point (ĝ = β / _YND_CMIN there)."""
    s = mm.parse_blk(_PAPER_BLK)
    bt = mm._Batch(s)
    rng = np.random.default_rng(4)
    X = rng.standard_normal((5, bt.nx))
    X[:, bt.k :] *= 100.0
    gs = np.full(5, 0.7)
    X2 = mm._z_to_x(bt, mm._x_to_z(bt, X, gs), gs)[0]
    np.testing.assert_allclose(X2, X, rtol=1e-9, atol=1e-9)
    Z = np.zeros((1, bt.nx))
    Z[0, bt.k] = 0.5 * math.pi
    Xl = mm._z_to_x(bt, Z, gs[:1])[0]
    assert np.all(np.isfinite(Xl))
    assert Xl[0, bt.k] == pytest.approx(0.7 / mm._YND_CMIN, rel=1e-12)


@pytest.mark.parametrize("c", [1e-5, 1e3])
def test_mixed_sweep_scales_with_the_system(c: float) -> None:
    """μ(cM) = |c| μ(M): the sweep of c·sys has c times the bounds of sys's, to 1e-4
    relative (the optimisation runs on M/‖M‖_F per frequency, so the paths agree up to
    rounding; the allowance is for a stopping test or the pull-back of decoupled G
    scalings, which accepts up to 5e-5 on μ, falling differently). Unnormalised,
    rows with ‖M‖ ~ 1e-5 stalled at their first step (a bound 5× loose before a guard
    caught it). Certificates are checked at every point."""
    sys = _system(11)
    om = np.logspace(-1, 2, 30)
    sw = mu_sweep(sys, _PAPER_BLK, om)
    sysc = control.ss(sys.A, sys.B, c * sys.C, c * sys.D)
    swc = mu_sweep(sysc, _PAPER_BLK, om)
    np.testing.assert_allclose(swc.upper, c * sw.upper, rtol=1e-4)
    Ms = mm.freqresp(sysc, om)
    for i in range(om.size):
        _check_point(Ms[i], _PAPER_BLK, swc.bounds[i])


def test_mixed_sweep_upper_matches_the_lmi() -> None:
    """The batched mixed sweep's upper bound on the paper-sized structure against the
    same bound solved as an LMI by cvxpy/Clarabel (bisection to 1e-5), at 6 frequencies
    across the band: not above it by more than 7e-5 (the LMI's bisection ends above its
    optimum, so this bounds the sweep's own suboptimality: 5e-5 that the pull-back of
    decoupled G scalings may trade for moderate scalings, plus 2e-5; measured ≤ 2e-8
    above, mostly 1e-6..7e-6 below), and not below it by more than 1e-4 (a certified
    bound cannot be below the LMI's optimum; the margin is the LMI's bisection and solver
    tolerance)."""
    sys = _system(5)
    om = np.logspace(-1, 2, 40)
    sw = mu_sweep(sys, _PAPER_BLK, om)
    Ms = mm.freqresp(sys, om)
    for i in np.linspace(0, om.size - 1, 6).astype(int):
        ref = _lmi_upper(Ms[i], _PAPER_BLK)
        assert sw.upper[i] <= ref * (1 + 7e-5), (om[i], sw.upper[i], ref)
        assert sw.upper[i] >= ref * (1 - 1e-4), (om[i], sw.upper[i], ref)
        _check_point(Ms[i], _PAPER_BLK, sw.bounds[i])


@pytest.mark.parametrize(
    "blk", [_PAPER_BLK, [[-1, 0], [1, 1], [2, 2]], [[-1, 0], [-1, 0], [1, 1]], [[-1, 0], [2, 2]]]
)
@pytest.mark.parametrize("seed", range(6))
def test_mixed_lower_bound_at_the_peak(blk: list[list[int]], seed: int) -> None:
    """Issue 13's target for mixed structures: the batched lower bound >= 90 % of the upper
    at the peak, every certificate checked (I − MΔ singular, Δ structured with real
    blocks exactly real). Before the vertex pass (real blocks at ±r closed into M, the
    complex rest by the complex power iteration) the paper's structure gave 80-86 % on 3
    of 12 seeds; measured now >= 98 % on these. Not held for purely real structures: there
    the D-G upper bound is not tight and μ is discontinuous in M, so no ratio is
    guaranteed (both bounds are still certified)."""
    s = mm.parse_blk(blk)
    rng = np.random.default_rng(seed)
    p, m = int(s.cols.sum()), int(s.rows.sum())
    if blk is _PAPER_BLK:
        sys = _system(seed)
    else:
        Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        A = Q @ np.diag(-np.logspace(-1, 1, 6)) @ Q.T
        sys = control.ss(A, rng.standard_normal((6, m)), rng.standard_normal((p, 6)),
                         rng.standard_normal((p, m)))  # fmt: skip
    om = np.logspace(-2, 2, 40)
    sw = mu_sweep(sys, blk, om)
    k = int(np.argmax(sw.upper))
    assert sw.lower[k] >= 0.9 * sw.upper[k], (sw.lower[k], sw.upper[k])
    _check_point(mm.freqresp(sys, om)[k], blk, sw.bounds[k])


def _brute_two_real(M: np.ndarray, radius: float, n: int = 801) -> float:
    """μ of ``M`` (3×3) for blk [[-1,0],[-1,0],[1,1]] by exhaustive search: for real
    (δ1, δ2) on an n×n grid of [-radius, radius]² (then Nelder-Mead from the best point)
    the complex scalar that makes I − MΔ singular is 1/|M_eff|, M_eff the LFT of M with
    the real blocks closed, so μ = 1/min max(|δ1|, |δ2|, 1/|M_eff|). Every point is a
    singular perturbation, so the result is a lower bound independent of the code under
    test; on a 801² grid it is μ to a few 1e-4 relative."""
    from scipy.optimize import minimize

    M11, M12, M21, m22 = M[:2, :2], M[:2, 2:], M[2:, :2], M[2, 2]

    def radius_of(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
        # (I − M11 Δr)^-1 of a 2×2 in closed form, vectorised over the grid
        a, b = 1 - M11[0, 0] * d1, -M11[0, 1] * d2
        c, d = -M11[1, 0] * d1, 1 - M11[1, 1] * d2
        det = a * d - b * c
        v1 = (d * M12[0, 0] - b * M12[1, 0]) / det
        v2 = (-c * M12[0, 0] + a * M12[1, 0]) / det
        meff = m22 + M21[0, 0] * d1 * v1 + M21[0, 1] * d2 * v2
        return np.maximum(np.maximum(abs(d1), abs(d2)), 1 / np.abs(meff))

    g = np.linspace(-radius, radius, n)
    d1, d2 = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))
    r = radius_of(d1, d2)
    k = int(np.argmin(r))
    res = minimize(
        lambda x: float(radius_of(np.array([x[0]]), np.array([x[1]]))[0]),
        [d1[k], d2[k]], method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12},
    )  # fmt: skip
    return 1 / min(float(r[k]), float(res.fun))


@pytest.mark.parametrize("seed", [3, 10, 17, 21, 22, 25])
def test_two_real_lower_bound_against_exhaustive_search(seed: int) -> None:
    """Two real scalars and a complex one, on the seeds (of 30 tried) where the D-G upper
    bound is not tight: exhaustive search gives μ 8.83 where the upper bound is 10.91
    (seed 10), 6.92 vs 13.26 (seed 21), 9.77 vs 11.62 (seed 25), so no lower bound reaches
    90 % of the upper there. Against μ itself the batched lower bound is >= 0.89 (measured
    0.894 on seed 21, >= 0.94 on the others); and the upper bound must not fall below the
    exhaustive search's lower bound (a check of the upper bound too)."""
    blk = [[-1, 0], [-1, 0], [1, 1]]
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    A = Q @ np.diag(-np.logspace(-1, 1, 6)) @ Q.T
    sys = control.ss(A, rng.standard_normal((6, 3)), rng.standard_normal((3, 6)),
                     rng.standard_normal((3, 3)))  # fmt: skip
    om = np.logspace(-2, 2, 40)
    sw = mu_sweep(sys, blk, om)
    k = int(np.argmax(sw.upper))
    M = mm.freqresp(sys, om)[k]
    mu = _brute_two_real(M, 1.2 / sw.lower[k])
    assert sw.lower[k] >= 0.88 * mu, (sw.lower[k], mu)
    assert sw.upper[k] >= mu * (1 - 1e-9), (sw.upper[k], mu)
    _check_point(M, blk, sw.bounds[k])
