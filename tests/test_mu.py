"""μ bounds (extender.robust.mussv, mu_sweep) against independent references.

References: closed forms (σ̄, spectral radius, real eigenvalues, the rank-one formula of
Chen, Fan & Nett 1994), published values (SLICOT AB13MD example; Skogestad & Postlethwaite,
Multivariable Feedback Control, 2nd ed., Example 8.5), and slycot's AB13MD (an independent
implementation of the Fan–Tits–Doyle upper bound).
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.optimize
import slycot
from hypothesis import example, given, settings
from hypothesis import strategies as st

from extender.robust import MuBounds, mu_sweep, mussv
from extender.robust.mu import parse_blk


def _rand(rng: np.random.Generator, r: int, c: int) -> np.ndarray:
    return rng.standard_normal((r, c)) + 1j * rng.standard_normal((r, c))


def _check_certificates(M: np.ndarray, blk: list[list[int]], b: MuBounds) -> None:
    """The lower bound's Δ is structured and destabilising; the D-G scalings hold."""
    assert 0.0 <= b.lower <= b.upper * (1 + 1e-9)
    s = parse_blk(blk)
    if b.lower > 0:
        D = b.delta
        assert D is not None and D.shape == (int(s.rows.sum()), int(s.cols.sum()))
        # σ̄(Δ) = 1/lower to rounding (1e-9 relative: one SVD)
        assert abs(np.linalg.norm(D, 2) * b.lower - 1) < 1e-9
        # I − MΔ singular: smallest singular value at rounding level relative to ‖MΔ‖
        MD = M @ D
        smin = np.linalg.svd(np.eye(MD.shape[0]) - MD, compute_uv=False)[-1]
        assert smin < 1e-8 * (1 + np.linalg.norm(MD, 2))
        r0 = np.concatenate([[0], np.cumsum(s.rows)])
        c0 = np.concatenate([[0], np.cumsum(s.cols)])
        mask = np.zeros(D.shape, bool)
        for i, k in enumerate(s.kind):
            blkm = D[r0[i] : r0[i + 1], c0[i] : c0[i + 1]]
            mask[r0[i] : r0[i + 1], c0[i] : c0[i + 1]] = True
            if k != "full":
                assert np.allclose(blkm, blkm[0, 0] * np.eye(blkm.shape[0]), atol=1e-14)
            if k == "real":
                assert np.all(blkm.imag == 0)
        assert np.all(D[~mask] == 0)
    # the upper bound's certificate: λmax(Mtᴴ Mt + j(Ĝ Mt − Mtᴴ Ĝᴴ)) ≤ upper². `.upper` is
    # recomputed from the returned scalings, so only rounding of this recomputation (1e-12)
    sc = b.scalings
    Mt = sc.D_left @ M @ np.linalg.inv(sc.D_right)
    GM = sc.G_hat @ Mt
    Bm = Mt.conj().T @ Mt + 1j * (GM - GM.conj().T)
    lam = np.linalg.eigvalsh(Bm)[-1]
    assert lam <= b.upper**2 * (1 + 1e-12) + 1e-300


# ---------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------
def test_single_full_block_is_sigma_max() -> None:
    """μ of one full block = σ̄(M); both bounds within 1e-6 (optimisation tolerance)."""
    rng = np.random.default_rng(0)
    for r, c in ((3, 3), (2, 4), (4, 1)):
        M = _rand(rng, c, r)
        b = mussv(M, [[r, c]])
        smax = np.linalg.norm(M, 2)
        assert b.upper == pytest.approx(smax, rel=1e-6)
        assert b.lower == pytest.approx(smax, rel=1e-6)
        _check_certificates(M, [[r, c]], b)


def test_complex_repeated_scalar_is_spectral_radius() -> None:
    """μ(M) for δI (δ complex) is ρ(M). Lower bound exact (1e-9); the upper bound needs a
    full D per block and is non-smooth at the optimum, so 1e-3 relative."""
    rng = np.random.default_rng(1)
    for n in (2, 3):
        M = _rand(rng, n, n)
        rho = max(abs(np.linalg.eigvals(M)))
        b = mussv(M, [[n, 0]])
        assert b.lower == pytest.approx(rho, rel=1e-9)
        assert rho * (1 - 1e-9) <= b.upper <= rho * (1 + 1e-3)
        _check_certificates(M, [[n, 0]], b)


def test_real_repeated_scalar_is_largest_real_eigenvalue() -> None:
    """μ(M) for δI (δ real) is max |λ| over real eigenvalues (0 if none)."""
    rng = np.random.default_rng(2)
    V = rng.standard_normal((3, 3))
    # eigenvalues 2 (real) and 3 ± 4j (modulus 5, not admissible for a real δ)
    J = np.array([[2.0, 0, 0], [0, 3.0, 4.0], [0, -4.0, 3.0]])
    M = V @ J @ np.linalg.inv(V)
    b = mussv(M, [[-3, 0]])
    assert b.lower == pytest.approx(2.0, rel=1e-9)  # exact: an eigenvector of M
    assert b.upper >= 2.0 * (1 - 1e-9)
    _check_certificates(M, [[-3, 0]], b)
    # rotation: no real eigenvalue, μ = 0 (the full G certificate drives the bound to 0)
    R = np.array([[0.0, 1.0], [-1.0, 0.0]])
    b = mussv(R, [[-2, 0]])
    assert b.lower == 0.0 and b.delta is None
    assert b.upper < 1e-6
    # purely imaginary scalar seen by a real parameter: μ = 0
    b = mussv(np.array([[3j]]), [[-1, 0]])
    assert b.upper == 0.0 and b.lower == 0.0


@pytest.mark.parametrize(
    "blk", [[[1, 1], [2, 2]], [[2, 1], [1, 2]], [[1, 1], [1, 1], [1, 1]], [[2, 2], [1, 3], [1, 0]]]
)
def test_up_to_three_complex_blocks_bounds_meet(blk: list[list[int]]) -> None:
    """With ≤ 3 complex full blocks the D bound equals μ (Doyle 1982), so upper = lower;
    tolerance 1e-4 relative (first-order optimisation and power-iteration convergence)."""
    rng = np.random.default_rng(3)
    s = parse_blk(blk)
    for _ in range(5):
        M = _rand(rng, int(s.cols.sum()), int(s.rows.sum()))
        b = mussv(M, blk, restarts=6)
        assert b.upper == pytest.approx(b.lower, rel=1e-4)
        _check_certificates(M, blk, b)


def _rank_one_mu(c: np.ndarray, real: np.ndarray) -> float:
    """Chen, Fan & Nett (1994): for M = a bᴴ and scalar blocks, with c_i = a_i b̄_i,
    μ = min_x Σ_real |Re c_i + x Im c_i| + Σ_complex |c_i| √(1 + x²) (convex in x)."""

    def phi(x: float) -> float:
        cr, cc = c[real], c[~real]
        return float(np.sum(np.abs(cr.real + x * cr.imag)) + np.sum(np.abs(cc)) * np.hypot(1, x))

    res = scipy.optimize.minimize_scalar(
        phi, bounds=(-1e6, 1e6), method="bounded", options={"xatol": 1e-12}
    )
    grid = np.concatenate(
        [[0.0], -c[real].real / np.where(c[real].imag == 0, np.inf, c[real].imag)]
    )
    return min([res.fun] + [phi(x) for x in grid])


def test_rank_one_mixed_matches_chen_fan_nett() -> None:
    """Rank-one M with mixed real/complex 1×1 blocks: the D-G bound is exact (Chen, Fan &
    Nett), so upper within 1e-5 relative of the closed form; lower never above it."""
    rng = np.random.default_rng(4)
    for kinds in ([-1, 1, -1], [-1, -1, -1, 1], [-1, 1, 1, -1, -1]):
        blk = [[k, 0] for k in kinds]
        real = np.array(kinds) < 0
        for _ in range(3):
            a = _rand(rng, len(kinds), 1)
            bb = _rand(rng, len(kinds), 1)
            M = a @ bb.conj().T
            mu = _rank_one_mu((a * bb.conj()).ravel(), real)
            b = mussv(M, blk)
            assert b.upper == pytest.approx(mu, rel=1e-5)
            assert b.lower <= mu * (1 + 1e-9)
            _check_certificates(M, blk, b)


# ---------------------------------------------------------------------------------------
# published values and slycot
# ---------------------------------------------------------------------------------------
def _slicot_ab13md_example() -> np.ndarray:
    """Z of SLICOT's AB13MD.dat (as in slycot's test_ab13md.py)."""
    row = [
        [-1 + 6j, 2 - 3j, 3 + 8j, 3 + 8j, -5 - 9j, -6 + 2j],
        [4 + 2j, -2 + 5j, -6 - 7j, -4 + 11j, 8 - 7j, 12 - 1j],
        [5 - 4j, -4 - 8j, 1 - 3j, -6 + 14j, 2 - 5j, 4 + 16j],
    ]
    return np.array(row + row, dtype=complex)


def test_slicot_ab13md_published_example() -> None:
    """SLICOT AB13MD example (AB13MD.res: μ upper = 41.74753408) with blocks 1 real, 1 real,
    2×2 complex, 1 complex, 1 complex; 1e-6 relative (AB13MD's own accuracy)."""
    Z = _slicot_ab13md_example()
    blk = [[-1, 0], [-1, 0], [2, 2], [1, 1], [1, 1]]
    b = mussv(Z, blk)
    assert b.upper == pytest.approx(41.74753408, rel=1e-6)
    _check_certificates(Z, blk, b)


def test_skogestad_postlethwaite_example_8_5() -> None:
    """S&P Example 8.5: M = [[2, 2], [-1, -1]]: full 2×2 block μ = σ̄ = √10 = 3.162;
    diagonal complex μ = 3.000 (the book's values, 3 digits; here to 1e-6)."""
    M = np.array([[2.0, 2.0], [-1.0, -1.0]])
    b = mussv(M, [[2, 2]])
    assert b.upper == pytest.approx(np.sqrt(10), rel=1e-6)
    assert b.lower == pytest.approx(np.sqrt(10), rel=1e-6)
    b = mussv(M, [[1, 1], [1, 1]])
    assert b.upper == pytest.approx(3.0, rel=1e-6)
    assert b.lower == pytest.approx(3.0, rel=1e-6)


def test_upper_bound_matches_slycot_ab13md_on_random_mixed() -> None:
    """AB13MD computes the same Fan–Tits–Doyle bound by a different algorithm; ours must
    be no worse than 1e-5 relative (and not below it by more than its stated accuracy, since
    both are approximations of the same optimum)."""
    rng = np.random.default_rng(5)
    blk = [[-1, 0], [-1, 0], [-1, 0], [1, 0], [1, 0], [1, 1]]
    for _ in range(10):
        M = _rand(rng, 6, 6)
        b = mussv(M, blk)
        ref = slycot.ab13md(M, np.ones(6, int), np.array([1, 1, 1, 2, 2, 2]))[0]
        assert b.upper == pytest.approx(ref, rel=1e-5)
        _check_certificates(M, blk, b)


# ---------------------------------------------------------------------------------------
# properties
# ---------------------------------------------------------------------------------------
_kinds = st.lists(
    st.sampled_from([(-1, 0), (1, 0), (1, 1), (2, 1), (2, 2), (-2, 0), (2, 0)]),
    min_size=1,
    max_size=4,
)


# derandomize: CI runs the same examples every time; 20 examples (each ~0.1-1 s), so even
# a failing run with shrinking reports within a minute
@settings(max_examples=20, deadline=None, derandomize=True)
@given(_kinds, st.integers(0, 2**31 - 1), st.floats(0.1, 10.0), st.floats(-np.pi, np.pi))
@example([(-2, 0), (-1, 0)], 0, 6.0, 0.0)  # once failed: scale changed the upper bound 0.32 %
@example([(-2, 0), (-1, 0)], 0, 6.0, -1.0)  # the same with a negative factor
def test_properties_random(
    kinds: list[tuple[int, int]], seed: int, scale: float, phase: float
) -> None:
    """lower ≤ upper; both certificates hold; μ(cM) = |c| μ(M) (c real if there are real
    blocks; upper bounds within 1e-4 relative:
    the iterations restart from scaled data); permuting blocks consistently changes nothing
    (upper within 1e-4; 3e-3 with repeated scalar blocks)."""
    blk = [list(k) for k in kinds]
    s = parse_blk(blk)
    rng = np.random.default_rng(seed)
    M = _rand(rng, int(s.cols.sum()), int(s.rows.sum()))
    b = mussv(M, blk)
    _check_certificates(M, blk, b)
    # a complex factor only without real blocks (a real δ cannot absorb a phase)
    c = scale * np.exp(1j * phase) if s.real_entries.size == 0 else scale * np.sign(phase or 1.0)
    b2 = mussv(c * M, blk)
    _check_certificates(c * M, blk, b2)
    # repeated scalar blocks use a full T (non-convex parametrisation): looser, 3e-3
    rtol = 1e-4 if s.scalar_d else 3e-3
    assert b2.upper == pytest.approx(scale * b.upper, rel=rtol, abs=1e-9)
    # a lower bound is a certified value; scaled it must stay below the scaled upper bound
    assert b2.lower <= scale * b.upper * (1 + 1e-4) + 1e-12
    # reverse the block order: permute M's rows (column partition) and columns (row partition)
    perm = list(range(len(blk)))[::-1]
    r0 = np.concatenate([[0], np.cumsum(s.rows)])
    c0 = np.concatenate([[0], np.cumsum(s.cols)])
    ridx = np.concatenate([np.arange(r0[i], r0[i + 1]) for i in perm])
    cidx = np.concatenate([np.arange(c0[i], c0[i + 1]) for i in perm])
    Mp = M[np.ix_(cidx, ridx)]
    blkp = [blk[i] for i in perm]
    b3 = mussv(Mp, blkp)
    _check_certificates(Mp, blkp, b3)
    assert b3.upper == pytest.approx(b.upper, rel=rtol, abs=1e-9)
    assert b3.lower <= b.upper * (1 + rtol) + 1e-12


# ---------------------------------------------------------------------------------------
# sweeps
# ---------------------------------------------------------------------------------------
def _stable_system(seed: int, n: int = 8, p: int = 3) -> control.StateSpace:
    """A seeded random stable n-state, p×p system (own generator, not numpy's global one,
    so every run tests the same matrices): A has spectral abscissa −0.1 rad/s."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.1) * np.eye(n)
    B, C, D = (rng.standard_normal(sh) for sh in ((n, p), (p, n), (p, p)))
    return control.ss(A, B, C, D)


_SWEEP_BLK = [[-1, 0], [1, 0], [1, 1]]


@settings(max_examples=12, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1))
@example(seed=0)
@example(seed=8)
def test_mu_sweep_upper_matches_pointwise_mussv_everywhere(seed: int) -> None:
    """Batched sweep vs cold pointwise mussv on the same matrices, at EVERY frequency: the
    sweep's certified upper bound is at most 1e-3 (relative) above mussv's. Both are local
    optima of the same D-G problem, stopped at rtol 1e-6 per stage; 1e-3 leaves room for
    different stopping points but catches a stage that quit early (the defect fixed here
    left 3-55 % gaps on ~half the seeds). The sweep may be lower than mussv (it is a
    certified bound: _check_certificates on the returned scalings)."""
    sys = _stable_system(seed)
    om = np.logspace(-1, 2, 15)
    sw = mu_sweep(sys, _SWEEP_BLK, om)
    for i, w in enumerate(om):
        Mi = np.asarray(sys(1j * w))
        ref = mussv(Mi, _SWEEP_BLK)
        assert sw.upper[i] <= ref.upper * (1 + 1e-3), (seed, w, sw.upper[i], ref.upper)
        _check_certificates(Mi, _SWEEP_BLK, sw.bounds[i])


@pytest.mark.parametrize(
    ("blk", "p", "seed"), [([[-2, 0], [1, 1]], 3, 3), ([[2, 0], [-1, 0], [1, 1]], 4, 4)]
)
def test_mu_sweep_repeated_scalars_matches_pointwise(
    blk: list[list[int]], p: int, seed: int
) -> None:
    """Structures with repeated scalar blocks are swept point by point, each warm-started
    from the previous frequency. At every frequency the sweep's certified upper bound is at
    most 2e-3 (relative) above a cold mussv's: where a point's two bounds meet within 1e-3
    no cold re-solve is made, so the allowance is that gap plus the optimisers' own
    differences. The second case caught a warm start trapped in the previous frequency's
    region (21 % above cold mussv at one frequency)."""
    sys = _stable_system(seed, p=p)
    om = np.logspace(-1, 2, 15)
    sw = mu_sweep(sys, blk, om)
    for i, w in enumerate(om):
        Mi = np.asarray(sys(1j * w))
        ref = mussv(Mi, blk)
        assert sw.upper[i] <= ref.upper * (1 + 2e-3), (w, sw.upper[i], ref.upper)
        _check_certificates(Mi, blk, sw.bounds[i])


def test_mu_sweep_matches_pointwise_and_peaks() -> None:
    """mu_sweep's warm-started bounds equal cold mussv calls at each frequency (upper within
    1e-3, see the property test above) and its peaks are those of its arrays."""
    rng = np.random.default_rng(6)
    sys = _stable_system(6)
    blk = _SWEEP_BLK
    om = np.logspace(-1, 2, 15)
    sw = mu_sweep(sys, blk, om)
    for i in rng.choice(om.size, 4, replace=False):
        Mi = np.asarray(sys(1j * om[i]))
        ref = mussv(Mi, blk)
        assert sw.upper[i] == pytest.approx(ref.upper, rel=1e-3)
        _check_certificates(Mi, blk, sw.bounds[i])
    assert sw.peak_upper == pytest.approx(sw.upper.max())
    assert sw.omega_peak == om[int(np.argmax(sw.upper))]
    assert len(sw.scalings) == om.size
    par = mu_sweep(sys, blk, om, parallel=2)
    np.testing.assert_allclose(par.upper, sw.upper, rtol=1e-4)


# ---------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------
def test_bad_input_raises_value_error_naming_the_problem() -> None:
    M = np.eye(2)
    with pytest.raises(ValueError, match="non-finite"):
        mussv(np.array([[np.nan, 0], [0, 1]]), [[1, 0], [1, 0]])
    with pytest.raises(ValueError, match="shape"):
        mussv(M, [[1, 0], [2, 0]])
    with pytest.raises(ValueError, match="unknown block kind"):
        mussv(M, [[0, 0], [1, 0]])
    with pytest.raises(ValueError, match="unknown block kind"):
        mussv(M, [[-1, 1], [1, 0]])
    with pytest.raises(ValueError, match="blk"):
        mussv(M, [[1, 0, 0]])
    sys = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ValueError, match="outputs"):
        mu_sweep(sys, [[2, 0]], [1.0])
    with pytest.raises(ValueError, match="omega"):
        mu_sweep(sys, [[1, 0]], [np.nan])
