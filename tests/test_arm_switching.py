"""The switching verification (extender.arm.switching) on cases with known answers.

- scalar loops: N_d, the classic bound and the cycle radius in closed form;
- the classic pair (two Schur-stable 2 × 2 loops whose alternation at dwell 1 diverges):
  the cycle radius from the closed form of A_1^n A_2^m's trace and determinant, the
  verdict "unstable cycle", and N_d checked against an independent generalized
  eigenvalue solve (scipy.linalg.eigh) and against seeded random dwell sequences;
- the closed loop and the reset map against python-control's feedback and the runtime's
  bumpless property (the incoming output equals the outgoing one).
"""

from __future__ import annotations

import doctest
import math

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

import extender
from extender.arm import switching
from extender.arm.switching import closed_loop, dwell_certificate, hysteresis_dwell, reset_map


def test_exported_and_doctests_run() -> None:
    assert extender.verify_switching is switching.verify_switching
    assert extender.dwell_certificate is dwell_certificate
    assert extender.hysteresis_dwell is hysteresis_dwell
    # the module's examples except verify_switching's (it needs pinocchio, ~2 s;
    # the suite's --doctest-modules runs it)
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner()
    for t in finder.find(switching):
        if t.name.endswith(("dwell_certificate", "hysteresis_dwell")):
            runner.run(t)
    assert runner.failures == 0 and runner.tries >= 2


@pytest.mark.parametrize(("ai", "aj", "rij", "rji"), [(0.5, 0.8, 4.0, 5.0), (-0.9, 0.3, 2.0, 0.5)])
def test_scalar_loops_closed_form(ai: float, aj: float, rij: float, rji: float) -> None:
    """V_i = x² / (1 − a_i²): μ_ij(N) μ_ji(N) = (r_ij r_ji)² (a_i a_j)^(2N) exactly, so
    N_d is the least N with |r_ij r_ji| |a_i a_j|^N < 1; the cycle radius at (n, m) is
    |a_i^n a_j^m r_ij r_ji|, largest at the least dwell (to rounding: 1e-12)."""
    n_min = 2
    c = dwell_certificate([[ai]], [[aj]], [[rij]], [[rji]], n_min=n_min, bound=200)
    rr, aa = abs(rij * rji), abs(ai * aj)
    expect = 1 if rr < 1 else math.floor(math.log(rr) / -math.log(aa)) + 1
    assert c.n_dwell == expect
    assert c.n_dwell_classic == expect  # one state: the classic bound is exact
    assert c.cycle_radius == pytest.approx(rr * abs(ai) ** n_min * abs(aj) ** n_min, rel=1e-12)
    assert c.cycle_at == (n_min, n_min)
    assert c.certified == (n_min >= expect)


A1 = np.array([[0.5, 2.0], [0.0, 0.5]])
A2 = np.array([[0.5, 0.0], [2.0, 0.5]])


def _classic_radius(n: int, m: int, a: float = 0.5, b: float = 2.0) -> float:
    """ρ(A1^n A2^m): A1^n = [[aⁿ, n aⁿ⁻¹ b], [0, aⁿ]], so tr = 2a^(n+m) + n m a^(n+m−2) b²,
    det = a^(2(n+m)); the larger root of λ² − tr λ + det."""
    tr = 2 * a ** (n + m) + n * m * a ** (n + m - 2) * b**2
    det = a ** (2 * (n + m))
    return (tr + math.sqrt(tr * tr - 4 * det)) / 2


def test_classic_pair_destabilized_by_switching() -> None:
    """Each loop is stable (both eigenvalues 0.5), alternating every sample diverges
    (ρ(A1 A2) = 4.49); with the identity reset the worst cycle radius on the grid is the
    closed form's (1e-9 relative: a 2 × 2 eigenvalue solve)."""
    eye = np.eye(2)
    c = dwell_certificate(A1, A2, eye, eye, n_min=1, bound=300, exhaustive=12)
    grid = switching._cycle_grid(1, 300, 12)
    expect = max(_classic_radius(n, m) for n in grid for m in grid)
    assert c.cycle_radius == pytest.approx(expect, rel=1e-9)
    assert c.cycle_radius == pytest.approx(4.486, abs=1e-3) and c.cycle_at == (1, 1)
    assert not c.certified and 1 < c.n_dwell < math.inf
    assert switching.PairSwitching(0, 1, 1, 1, c.n_dwell, c.n_dwell_classic, c.cycle_radius,
                                   c.cycle_at, [0.0]).verdict == "unstable cycle"  # fmt: skip


def _mu_eigh(X: np.ndarray, Pin: np.ndarray, Pout: np.ndarray) -> float:
    """max xᵀ Xᵀ P_out X x / xᵀ P_in x: the largest generalized eigenvalue (scipy's eigh)."""
    return float(sla.eigh(X.T @ Pout @ X, Pin, eigvals_only=True)[-1])


def test_dwell_bound_against_generalized_eigenvalues_and_random_dwells() -> None:
    """N_d from the module's Cholesky norms equals the least N where the generalized
    eigenvalue form gives μ_12(N) μ_21(N) < 1; then every seeded sequence of dwells
    ≥ N_d shrinks V_1 cycle by cycle, by at least that product."""
    eye = np.eye(2)
    c = dwell_certificate(A1, A2, eye, eye, n_min=1, bound=300)
    P1 = sla.solve_discrete_lyapunov(A1.T, eye)
    P2 = sla.solve_discrete_lyapunov(A2.T, eye)

    def prod(n: int) -> float:
        mp = np.linalg.matrix_power
        return _mu_eigh(mp(A1, n), P1, P2) * _mu_eigh(mp(A2, n), P2, P1)

    first = next(n for n in range(1, 301) if prod(n) < 1.0)
    assert c.n_dwell == first
    assert prod(first - 1) >= 1.0
    rng = np.random.default_rng(7)
    nd = int(c.n_dwell)
    for _ in range(20):
        x = rng.standard_normal(2)
        v0 = x @ P1 @ x
        for _ in range(5):
            n, m = rng.integers(nd, 3 * nd, size=2)
            x = np.linalg.matrix_power(A1, n) @ np.linalg.matrix_power(A2, m) @ x
        assert x @ P1 @ x <= prod(nd) ** 5 * v0 * (1 + 1e-9)


def _random_loop(rng: np.random.Generator, ng: int, nk: int) -> tuple:
    A = rng.standard_normal((ng, ng))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))  # Schur stable, radius 0.9
    G = (A, rng.standard_normal((ng, 3)), rng.standard_normal((3, ng)),
         0.1 * rng.standard_normal((3, 3)))  # fmt: skip
    K = (0.5 * np.eye(nk), rng.standard_normal((nk, 3)), rng.standard_normal((3, nk)),
         0.1 * rng.standard_normal((3, 3)))  # fmt: skip
    return G, K


def test_closed_loop_and_bumpless_reset() -> None:
    """A_cl's poles are python-control's positive feedback's (1e-9); after R_ij the
    incoming controller's u equals the outgoing one's (C_j of full row rank: 1e-9)."""
    rng = np.random.default_rng(3)
    G, Ki = _random_loop(rng, 4, 5)
    Kj = (0.3 * np.eye(6), rng.standard_normal((6, 3)), rng.standard_normal((3, 6)),
          0.1 * rng.standard_normal((3, 3)))  # fmt: skip
    Ai, Yi = closed_loop(G, Ki)
    Gs, Ks = ct.ss(*G, 1.0), ct.ss(*Ki, 1.0)
    ref = ct.feedback(Gs, Ks, sign=1)
    got = np.sort_complex(np.linalg.eigvals(Ai))
    want = np.sort_complex(np.linalg.eigvals(np.asarray(ref.A)))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    Rij = reset_map(Ki, Kj, Yi, 4)
    assert Rij.shape == (4 + 6, 4 + 5)
    z = rng.standard_normal(9)
    y = Yi @ z
    u_i = Ki[2] @ z[4:] + Ki[3] @ y
    zj = Rij @ z
    np.testing.assert_array_equal(zj[:4], z[:4])  # the plant's state untouched
    u_j = Kj[2] @ zj[4:] + Kj[3] @ y
    np.testing.assert_allclose(u_j, u_i, rtol=1e-9, atol=1e-9)


def test_hysteresis_dwell_closed_form_and_errors() -> None:
    """⌊h / (‖v‖ dt)⌋ + 1: 0.02 / (5 · 1e-3) = 4 exactly → 5 (strictly more than 2h)."""
    assert hysteresis_dwell([3.0, 4.0], 0.02, 1e-3) == 5
    assert hysteresis_dwell([2.5, 3.0, 4.0]) == 4
    assert hysteresis_dwell([1.0], 0.0) == 1
    with pytest.raises(ValueError, match=r"velocity is \[0.0\]; expected finite joint limits"):
        hysteresis_dwell([0.0])
    with pytest.raises(ValueError, match="hysteresis is -0.1; expected a margin >= 0 rad"):
        hysteresis_dwell([1.0], -0.1)
    with pytest.raises(ValueError, match="dt is nan"):
        hysteresis_dwell([1.0], 0.02, float("nan"))


def test_dwell_certificate_bad_input() -> None:
    eye = np.eye(2)
    with pytest.raises(ValueError, match=r"R_ij has shape \(3, 3\); expected a finite \(2, 2\)"):
        dwell_certificate(A1, A2, np.eye(3), eye, n_min=1)
    with pytest.raises(ValueError, match="A_i has shape"):
        dwell_certificate([[np.nan]], [[0.5]], [[1.0]], [[1.0]], n_min=1)
    with pytest.raises(ValueError, match="n_min is 0; expected a whole dwell >= 1"):
        dwell_certificate(A1, A2, eye, eye, n_min=0)
    with pytest.raises(ValueError, match=r"bound is 2; expected a whole count >= n_min \(4\)"):
        dwell_certificate(A1, A2, eye, eye, n_min=4, bound=2)
    # a loop unstable on its own: no Lyapunov function, nothing certified, no NaN verdict
    c = dwell_certificate([[1.5]], [[0.5]], [[1.0]], [[1.0]], n_min=1, bound=8)
    assert c.n_dwell == math.inf and not c.certified and c.cycle_radius > 1.0


def test_verify_switching_bad_input() -> None:
    with pytest.raises(ValueError, match="expected a design-arm directory with arm_model.json"):
        extender.verify_switching("/nonexistent/design")
    with pytest.raises(TypeError, match="a controller is list; expected control.StateSpace"):
        switching._as_discrete([1.0])


def test_the_readme_quotes_the_switching_results() -> None:
    """docs/results/arm3_switching.txt (examples/arm3_verify.py --switching on the
    published design, its first section): the figures the README states are its."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    first = (root / "docs" / "results" / "arm3_switching.txt").read_text().split("\n\n")[0]
    rows = re.findall(r"^(\d+)-(\d+)\s+\d+\s+(\d+)\s+(\d+)\s+(\S+)\s+(\S+) \(", first, re.M)
    assert rows
    readme = " ".join((root / "README.md").read_text().split())
    n_d = [int(r[3]) for r in rows]
    radius = max(float(r[5]) for r in rows)
    assert f"On all {len(rows)} pairs" in readme
    assert f"N_min = {rows[0][2]} samples" in readme
    assert f"N_d = {min(n_d)}-{max(n_d)} samples" in readme
    assert f"spectral radius ≤ {math.ceil(radius * 1000) / 1000:.3f}" in readme
    switches = re.search(r"trip None, (\d+) switches", first)
    assert switches and f"switches {switches.group(1)} times in 10 s without a trip" in readme
