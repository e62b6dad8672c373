"""Balanced truncation and Hankel singular values against published values and scipy."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg as sla

from extender.robust.reduce import balreal, balred, hsvd

# SLICOT AB09AD documentation example (examples/AB09AD.dat in SLICOT-Reference):
# N=7, M=2, P=3; published Hankel singular values, and TOL=0.1 selects order 5.
AB09AD_A = np.array([
    [-0.04165, 0.0, 4.92, -4.92, 0.0, 0.0, 0.0],
    [-5.21, -12.5, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 3.33, -3.33, 0.0, 0.0, 0.0, 0.0],
    [0.545, 0.0, 0.0, 0.0, -0.545, 0.0, 0.0],
    [0.0, 0.0, 0.0, 4.92, -0.04165, 0.0, 4.92],
    [0.0, 0.0, 0.0, 0.0, -5.21, -12.5, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 3.33, -3.33],
])  # fmt: skip
AB09AD_B = np.zeros((7, 2))
AB09AD_B[1, 0] = 12.5
AB09AD_B[5, 1] = 12.5
AB09AD_C = np.zeros((3, 7))
AB09AD_C[0, 0] = AB09AD_C[1, 3] = AB09AD_C[2, 4] = 1.0
AB09AD_HSV = np.array([2.5139, 2.0846, 1.9178, 0.7666, 0.5473, 0.0253, 0.0246])


def _freq(sys: control.StateSpace, w: np.ndarray) -> np.ndarray:
    return np.array([np.asarray(sys(1j * wk)).reshape(sys.noutputs, sys.ninputs) for wk in w])


def _sr_bt(a, b, c, d, r):
    """Independent square-root balanced truncation with scipy, stable/unstable split."""
    T, Z, sdim = sla.schur(a, output="real", sort=lambda re, im: re < -1e-8)
    n = a.shape[0]
    ns = sdim
    # block-diagonalise: solve T11 X - X T22 + T12 = 0
    X = sla.solve_sylvester(T[:ns, :ns], -T[ns:, ns:], -T[:ns, ns:])
    V = Z @ np.block([[np.eye(ns), X], [np.zeros((n - ns, ns)), np.eye(n - ns)]])
    Vi = np.linalg.inv(V)
    A2, B2, C2 = Vi @ a @ V, Vi @ b, c @ V
    As, Bs, Cs = A2[:ns, :ns], B2[:ns], C2[:, :ns]
    Au, Bu, Cu = A2[ns:, ns:], B2[ns:], C2[:, ns:]
    Wc = sla.solve_continuous_lyapunov(As, -Bs @ Bs.T)
    Wo = sla.solve_continuous_lyapunov(As.T, -Cs.T @ Cs)
    Lc = np.linalg.cholesky((Wc + Wc.T) / 2)
    Lo = np.linalg.cholesky((Wo + Wo.T) / 2)
    U, sv, Vt = np.linalg.svd(Lo.T @ Lc)
    k = r - (n - ns)
    S = np.diag(sv[:k] ** -0.5)
    Tr = Lc @ Vt[:k].T @ S
    Tl = S @ U[:, :k].T @ Lo.T
    Ar = sla.block_diag(Tl @ As @ Tr, Au)
    Br = np.vstack([Tl @ Bs, Bu])
    Cr = np.hstack([Cs @ Tr, Cu])
    return control.ss(Ar, Br, Cr, d), sv


def test_hsvd_python_control_case():
    """python-control modelsimp_test.testHSVD: MATLAB gives [24.42686, 0.5731395]."""
    sys = control.ss([[1.0, -2.0], [3.0, -4.0]], [[5.0], [7.0]], [[6.0, 8.0]], [[9.0]])
    # tolerance: 7 printed digits of the MATLAB reference
    np.testing.assert_allclose(hsvd(sys), [24.42686, 0.5731395], rtol=2e-6)


def test_hsvd_slicot_ab09ad_example():
    """SLICOT AB09AD documentation example; published to 4 decimals."""
    sys = control.ss(AB09AD_A, AB09AD_B, AB09AD_C, np.zeros((3, 2)))
    np.testing.assert_allclose(hsvd(sys), AB09AD_HSV, atol=6e-5)


def test_balred_slicot_example_against_scipy():
    """Order 5 (the published TOL=0.1 choice): same transfer function as an independent
    scipy square-root truncation, and within the 2 Σ tail HSV error bound."""
    sys = control.ss(AB09AD_A, AB09AD_B, AB09AD_C, np.zeros((3, 2)))
    red = balred(sys, 5)
    ref, sv = _sr_bt(AB09AD_A, AB09AD_B, AB09AD_C, np.zeros((3, 2)), 5)
    np.testing.assert_allclose(sv, AB09AD_HSV, atol=6e-5)
    w = np.logspace(-3, 3, 200)
    # both are exact-arithmetic identical; 1e-8 relative to the peak gain covers rounding
    G, Gr, Gref = _freq(sys, w), _freq(red, w), _freq(ref, w)
    assert np.max(np.abs(Gr - Gref)) < 1e-8 * np.max(np.abs(G))
    err = max(np.linalg.norm(G[k] - Gr[k], 2) for k in range(w.size))
    assert err <= 2 * AB09AD_HSV[5:].sum() * 1.001
    assert err >= AB09AD_HSV[5] * 0.5  # the bound is not vacuous: truncation does something


def test_balred_python_control_case():
    """python-control testBalredTruncate: MATLAB's order-2 result, compared as a transfer
    function (state bases may differ by signs)."""
    A = np.array([[-15.0, -7.5, -6.25, -1.875], [8.0, 0, 0, 0], [0, 4.0, 0, 0], [0, 0, 1.0, 0]])
    B = np.array([[2.0], [0], [0], [0]])
    C = np.array([[0.5, 0.6875, 0.7031, 0.5]])
    red = balred(control.ss(A, B, C, 0), 2)
    matlab = control.ss(
        [[-1.958, -1.194], [-1.194, -0.8344]], [[0.9057], [0.4068]], [[0.9057, 0.4068]], 0
    )
    w = np.logspace(-2, 2, 50)
    # MATLAB's matrices are printed to 4 digits: 1 % agreement
    np.testing.assert_allclose(np.abs(_freq(red, w)), np.abs(_freq(matlab, w)), rtol=1e-2)
    dc = balred(control.ss(A, B, C, 0), 2, method="matchdc")
    # singular perturbation keeps the DC gain 32/60 of the stable system
    assert abs(dc(0) - 32 / 60) < 1e-10


def test_balred_keeps_unstable_part_against_scipy():
    """An integrator and an unstable pair are kept; the stable part matches scipy."""
    g = (
        control.tf([1], [1, 0])
        * control.tf([1, 3], [1, 1, 1])
        * control.tf([1], [1, -1, 5])
        * control.tf([2, 1], [1, 2, 3])
        * control.tf([1], [1, 10])
    )
    sys = control.ss(g)
    red = balred(sys, 5)
    assert red.nstates == 5
    eig = np.linalg.eigvals(red.A)
    np.testing.assert_allclose(
        np.sort_complex(eig[eig.real > -1e-9]),
        np.sort_complex(np.array([0.5 - 2.1794495j, 0.5 + 2.1794495j, 0])),
        atol=1e-6,
    )
    ref, _ = _sr_bt(sys.A, sys.B, sys.C, sys.D, 5)
    w = np.logspace(-1, 2, 60)
    np.testing.assert_allclose(_freq(red, w), _freq(ref, w), rtol=1e-7)
    assert hsvd(sys).size == 5  # 8 states, 3 of them unstable or at s = 0


def test_balreal_is_balanced():
    """Gramians of the balanced Ef (four repeated poles, Eq. 13) are equal and diagonal."""
    ef = balreal(control.tf([1], [1 / 50, 1]) ** 4)
    Wc = sla.solve_continuous_lyapunov(ef.A, -ef.B @ ef.B.T)
    Wo = sla.solve_continuous_lyapunov(ef.A.T, -ef.C.T @ ef.C)
    # balanced to rounding: 1e-9 relative to the largest HSV
    np.testing.assert_allclose(Wc, Wo, atol=1e-9 * Wc.max())
    np.testing.assert_allclose(Wc, np.diag(np.diag(Wc)), atol=1e-9 * Wc.max())
    with pytest.raises(ValueError, match="left half plane"):
        balreal(control.tf([1], [1, -1]))


@pytest.mark.parametrize(
    ("order", "kwargs", "match"),
    [(-1, {}, "order = -1"), (6, {}, "order = 6"), (0, {}, "unstable"), (2.5, {}, "integer"),
     (2, {"method": "hankel"}, "method"), (2, {"alpha": 1.0}, "alpha")],
)  # fmt: skip
def test_balred_errors(order, kwargs, match):
    sys = control.ss(
        control.tf([1], [1, 0]) * control.tf([1], [1, 1, 1]) * control.tf([1], [1, 2, 1])
    )
    with pytest.raises(ValueError, match=match):
        balred(sys, order, **kwargs)
    with pytest.raises(ValueError, match="non-finite"):
        balred(control.ss([[np.nan]], [[1.0]], [[1.0]], [[0.0]]), 1)


# --- discrete systems (dt > 0): Stein Gramians, the bound on the unit circle ----------


def _random_discrete(seed: int, n: int = 8, m: int = 2, p: int = 2, dt: float = 1e-3):
    rng = np.random.default_rng(seed)
    # well-separated Hankel singular values: modes at radii 0.3 ... 0.97
    Q = sla.qr(rng.standard_normal((n, n)))[0]
    A = Q @ np.diag(np.linspace(0.3, 0.97, n) * rng.choice([-1, 1], n)) @ Q.T
    B, C, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    return control.ss(A, B, C, D, dt)


def _discrete_hsv(sys: control.StateSpace) -> np.ndarray:
    Wc = sla.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T)
    Wo = sla.solve_discrete_lyapunov(sys.A.T, sys.C.T @ sys.C)
    return np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1]


def _unit_circle(sys: control.StateSpace, theta: np.ndarray) -> np.ndarray:
    """G(e^{jθ}) by a dense solve per point (independent of robust.systems.freqresp)."""
    n = sys.A.shape[0]
    return np.array([
        sys.C @ np.linalg.solve(np.exp(1j * t) * np.eye(n) - sys.A, sys.B) + sys.D
        for t in theta
    ])  # fmt: skip


def test_discrete_hsvd_matches_the_stein_gramians() -> None:
    sys = _random_discrete(1)
    np.testing.assert_allclose(hsvd(sys), _discrete_hsv(sys), rtol=1e-8)


@pytest.mark.parametrize("order", [2, 4, 6])
def test_discrete_balred_error_is_within_the_bound_on_the_unit_circle(order: int) -> None:
    sys = _random_discrete(2)
    hsv = _discrete_hsv(sys)
    red = balred(sys, order)
    assert red.dt == sys.dt and red.nstates == order
    assert np.all(np.abs(np.linalg.eigvals(red.A)) < 1)
    theta = np.concatenate([np.linspace(0, np.pi, 4001), np.angle(np.linalg.eigvals(sys.A))])
    theta = np.abs(theta)
    err = np.max(
        np.linalg.norm(_unit_circle(sys, theta) - _unit_circle(red, theta), 2, axis=(1, 2))
    )
    bound = 2 * hsv[order:].sum()
    # Glover's bound from above, the Hankel norm of the error (>= σ_{r+1}) from below
    assert hsv[order] * (1 - 1e-6) <= err <= bound * (1 + 1e-9), (err, hsv[order], bound)
    np.testing.assert_array_equal(red.D, sys.D)  # truncation keeps the feedthrough


def test_discrete_balred_tol_and_matchdc() -> None:
    sys = _random_discrete(3)
    hsv = _discrete_hsv(sys)
    tol = float(np.sqrt(hsv[3] * hsv[4]))  # between the 4th and 5th values
    assert balred(sys, tol=tol).nstates == 4
    red = balred(sys, 4, method="matchdc")
    # singular perturbation keeps the gain at DC, z = 1, within the same bound elsewhere
    np.testing.assert_allclose(_unit_circle(red, [0.0]), _unit_circle(sys, [0.0]), atol=1e-9)
    assert red.dt == sys.dt and np.all(np.abs(np.linalg.eigvals(red.A)) < 1)
    theta = np.linspace(0, np.pi, 2001)
    err = np.linalg.norm(_unit_circle(sys, theta) - _unit_circle(red, theta), 2, axis=(1, 2))
    assert err.max() <= 2 * hsv[4:].sum() * (1 + 1e-9)


def test_discrete_balred_keeps_the_unstable_part_and_names() -> None:
    stable = _random_discrete(4, n=5, m=1, p=1)
    A = sla.block_diag(stable.A, [[1.0]], [[1.2]])  # an integrator at z = 1 and a pole at 1.2
    B = np.vstack([stable.B, [[1.0]], [[0.5]]])
    C = np.hstack([stable.C, [[1.0, 1.0]]])
    sys = control.ss(A, B, C, stable.D, 1e-3, inputs=["e"], outputs=["f"])
    assert hsvd(sys).size == 5
    red = balred(sys, 4)
    poles = np.linalg.eigvals(red.A)
    for kept in (1.0, 1.2):
        assert np.min(np.abs(poles - kept)) < 1e-9, poles
    assert red.input_labels == ["e"] and red.output_labels == ["f"]
    with pytest.raises(ValueError, match=r"order = 1: expected 2 <= order <= 7 .*unit circle"):
        balred(sys, 1)
    with pytest.raises(ValueError, match=r"alpha = 1.5: expected a stability radius in \[0, 1\]"):
        balred(sys, 4, alpha=1.5)
    # balreal of a stable discrete system: equal, diagonal Stein Gramians
    bal = balreal(stable)
    Wc = sla.solve_discrete_lyapunov(bal.A, bal.B @ bal.B.T)
    Wo = sla.solve_discrete_lyapunov(bal.A.T, bal.C.T @ bal.C)
    np.testing.assert_allclose(Wc, Wo, atol=1e-9 * np.abs(Wc).max())
    np.testing.assert_allclose(Wc, np.diag(np.diag(Wc)), atol=1e-9 * np.abs(Wc).max())
