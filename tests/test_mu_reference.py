"""μ bounds on reference problems where they used to fall short (issue 13 item 3).

- The batched sweep's lower bound on Skogestad & Postlethwaite's robust-performance
  problem (Table 8.1: distillation column, inverse-based controller, μ_RP = 5.7726,
  blk [[1, 1], [1, 1], [2, 2]]): it was 0.964 at the peak (the power iteration stayed on
  the performance block); now started from the D-scaled matrix near the peak.
- ``mussv``'s upper bound on badly scaled matrices (three complex scalars, optimal D
  ratios ~3.6e5): it stalled up to 3 % above μ; now normalised by the balanced norm.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from extender.robust.mu import freqresp, mu_sweep, mussv, parse_blk
from extender.robust.systems import lft as _lft
from extender.robust.textbook import distillation_dk

RP_BLK = [[1, 1], [1, 1], [2, 2]]


def _rp_loop() -> control.StateSpace:
    """S&P's N for robust performance with K = (0.7/s) G⁻¹ (the book's inverse-based
    controller; u = K v with v = r − y, the interconnection of ``distillation_dk``)."""
    P, _, ny, nu, _ = distillation_dk()
    g0i = np.linalg.inv(np.array([[87.8, -86.4], [108.2, -109.6]]))
    # (0.7/s) G⁻¹ = 0.7 (75 s + 1)/s g0⁻¹ = 0.7 g0⁻¹ (75 + 1/s): biproper
    K = control.ss(np.zeros((2, 2)), np.eye(2), 0.7 * g0i, 0.7 * 75 * g0i)
    return _lft(P, K, ny, nu)


def _check_delta(M: np.ndarray, blk: list[list[int]], delta: np.ndarray, lower: float) -> None:
    """An independent certificate check of a lower bound: Δ has the structure (block
    diagonal, zero elsewhere), σ̄(Δ) = 1/lower and I − MΔ is singular (σ_min relative to
    1 + ‖MΔ‖ below 1e-8)."""
    s = parse_blk(blk)
    r0 = c0 = 0
    mask = np.zeros(delta.shape, bool)
    for r, c in zip(s.rows, s.cols, strict=True):
        mask[r0 : r0 + r, c0 : c0 + c] = True
        r0, c0 = r0 + r, c0 + c
    assert np.all(delta[~mask] == 0)
    assert np.linalg.norm(delta, 2) == pytest.approx(1 / lower, rel=1e-9)
    MD = M @ delta
    smin = np.linalg.svd(np.eye(M.shape[0]) - MD, compute_uv=False)[-1]
    assert smin <= 1e-8 * (1 + np.linalg.norm(MD, 2))


def test_sp_robust_performance_lower_bound_at_the_peak():
    """Table 8.1's μ_RP = 5.7726 (upper within 2e-4: the book's w_P has a pure integrator,
    ours the pole at −1e-4 of §8.12.4, which moves μ at 1.6 rad/s by ~1e-4 relative), and
    the batched lower bound >= 90 % of the upper at the peak (measured 99.97 %), with a
    Δ that passes the certificate check; mussv alone at that frequency as the reference
    (lower within 1e-3 of it)."""
    CL = _rp_loop()
    w = np.logspace(-3, 3, 61)
    sw = mu_sweep(CL, RP_BLK, w)
    k = int(np.argmax(sw.upper))
    assert sw.peak_upper == pytest.approx(5.7726, rel=2e-4)
    assert sw.lower[k] >= 0.9 * sw.upper[k]
    M = freqresp(CL, w)
    ref = mussv(M[k], RP_BLK)
    assert sw.lower[k] == pytest.approx(ref.lower, rel=1e-3)
    assert sw.bounds[k].delta is not None
    _check_delta(M[k], RP_BLK, sw.bounds[k].delta, sw.lower[k])


@pytest.mark.parametrize(
    "blk",
    [RP_BLK, [[1, 1], [1, 1], [1, 1]], [[2, 2], [1, 1]], [[1, 1], [2, 1], [1, 2]]],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_lower_bound_at_the_peak_random(blk, seed):
    """The same target on random stable systems of four complex scalar-D structures
    (6 states, poles in [−10, −0.1] rotated by a random orthogonal matrix): lower >= 90 %
    of the upper at the peak, certificate checked."""
    s = parse_blk(blk)
    rng = np.random.default_rng(seed)
    p, m = int(s.cols.sum()), int(s.rows.sum())
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    A = Q @ np.diag(-np.logspace(-1, 1, 6)) @ Q.T
    sys = control.ss(A, rng.standard_normal((6, m)), rng.standard_normal((p, 6)),
                     rng.standard_normal((p, m)))  # fmt: skip
    w = np.logspace(-2, 2, 40)
    sw = mu_sweep(sys, blk, w)
    k = int(np.argmax(sw.upper))
    assert sw.lower[k] >= 0.9 * sw.upper[k]
    _check_delta(freqresp(sys, w)[k], blk, sw.bounds[k].delta, sw.lower[k])


@pytest.mark.parametrize("seed", range(20))
def test_mussv_badly_scaled_three_complex_scalars(seed):
    """M = D⁻¹ A D with D = diag(1, 600, 3.6e5): μ is scale invariant, so μ(M) = μ(A); the
    upper bound must come within 1e-5 relative of the (verified) lower bound, as it does
    on A itself (three complex scalars: the D bound is exact for 3 blocks, Doyle 1982,
    so a gap is the optimiser's). Before: gaps up to 2.8e-2."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    d = np.array([1.0, 600.0, 3.6e5])
    M = np.diag(1 / d) @ A @ np.diag(d)
    blk = [[1, 1], [1, 1], [1, 1]]
    b = mussv(M, blk)
    assert b.lower > 0
    assert b.upper <= b.lower * (1 + 1e-5)
    ref = mussv(A, blk)
    assert b.upper == pytest.approx(ref.upper, rel=1e-5)
    # the returned scalings certify the bound on the caller's M (independent check)
    sc = b.scalings
    Mt = sc.D_left @ M @ np.linalg.inv(sc.D_right)
    assert np.linalg.norm(Mt, 2) == pytest.approx(b.upper, rel=1e-9)
    _check_delta(M, blk, b.delta, b.lower)
