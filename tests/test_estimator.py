"""Force estimator (Eqs. 4-8) against independent references (scipy, closed forms)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

import extender
from extender import _core
from extender.paper import ident as paper_ident

P = paper_ident.PAPER_TABLE1
WC, DT = 50.0, 1e-3


def chain(wc: float) -> tuple[np.ndarray, np.ndarray]:
    A = wc * (np.eye(4, k=-1) - np.eye(4))
    B = np.array([[wc], [0.0], [0.0], [0.0]])
    return A, B


def test_filter_is_the_exact_zoh_of_ef() -> None:
    """Phi and the ZOH input vector equal scipy's expm / cont2discrete('zoh') to 1e-13."""
    phi, g0, _, c = _core.filter_matrices(WC, DT)
    A, B = chain(WC)
    np.testing.assert_allclose(phi, scipy.linalg.expm(A * DT), rtol=0, atol=1e-13)
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), DT, "zoh")
    np.testing.assert_allclose(g0, Bd[:, 0], rtol=0, atol=1e-13)
    # The output rows realise Ef, s Ef and s^2 Ef: compare transfer functions.
    for row, num in zip(c, ([WC**4], [WC**4, 0.0], [WC**4, 0.0, 0.0]), strict=True):
        tf_num, tf_den = scipy.signal.ss2tf(A, B, row[None, :], np.zeros((1, 1)))
        np.testing.assert_allclose(tf_den, np.poly([-WC] * 4), rtol=1e-12)
        padded = np.r_[np.zeros(5 - len(num)), num]
        np.testing.assert_allclose(tf_num[0], padded, rtol=0, atol=1e-9 * WC**4)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_foh_matches_scipy_lsim_linear_interpolation(seed: int) -> None:
    """The FOH chain equals scipy.signal.lsim (which interpolates the input linearly)
    of Ef, s Ef, s^2 Ef on a random input, to 1e-9 of the output scale."""
    phi, g0, g1, c = _core.filter_matrices(WC, DT)
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.standard_normal(400)) * 0.01
    x = np.zeros(4)
    out = [c @ x]
    for k in range(1, len(w)):
        x = phi @ x + g0 * w[k - 1] + g1 * (w[k] - w[k - 1])
        out.append(c @ x)
    ours = np.array(out)
    t = np.arange(len(w)) * DT
    A, B = chain(WC)
    for i in range(3):
        _, ref, _ = scipy.signal.lsim((A, B, c[i : i + 1], np.zeros((1, 1))), w, t)
        scale = np.abs(ref).max() + 1e-12
        np.testing.assert_allclose(ours[:, i], ref, rtol=0, atol=1e-9 * scale)


def test_spring_estimate_against_filtered_true_force() -> None:
    """Sec. 3.3.2 on the simulator: a 200 N m/rad spring stretched to ~100 N m by a
    sinusoidal motion. Reference: the true force through the same Ef (scipy lsim).

    Tolerance: RMS error < 0.5 % of the force range and peak < 2 % after the first
    second (start-up). What remains is sω switching at the reversals and static
    friction there (the dead zone bounds, not removes, it); measured 0.06 N m RMS,
    0.9 N m peak on a 100 N m range.
    """
    r = paper_ident.spring_experiment(T=10.0)
    ok = np.isfinite(r["f_hat"]) & (r["t"] > 1.0)
    err = r["f_hat"][ok] - r["f_ex_filtered"][ok]
    span = np.ptp(r["f_ex"])
    assert span > 50.0
    assert np.sqrt(np.mean(err**2)) < 0.005 * span
    assert np.abs(err).max() < 0.02 * span


def test_run_equals_update_loop() -> None:
    rng = np.random.default_rng(5)
    u = 0.2 + 0.1 * rng.standard_normal(300)
    q = 0.4 + np.cumsum(rng.standard_normal(300)) * 1e-3
    a = extender.ForceEstimator(4.48, 23.2, 35.01, 14.54, 118.0, fs_max=17.0)
    b = extender.ForceEstimator(4.48, 23.2, 35.01, 14.54, 118.0, fs_max=17.0)
    np.testing.assert_array_equal(a.run(u, q), [b.update(x, y) for x, y in zip(u, q, strict=True)])


@pytest.mark.parametrize("dead_zone", ["paper", "continuous"])
@pytest.mark.parametrize("load", [5.0, 30.0, -30.0])
def test_dead_zone_at_rest(dead_zone: str, load: float) -> None:
    """A link held at rest (constant u, constant external force below breakaway).

    From Eq. 2 at rest: F_m = E u - Mg sin q = F_ex + F_s. After the filters settle
    the estimate is 0 for |F_m| <= fs_max, else F_m (paper, Eq. 8 with Eq. 2's signs)
    or F_m - fs_max sgn F_m (continuous). Reference computed from u and q directly.
    """
    q0, fs = 0.5, 40.0
    hold = P["Mg"] * np.sin(q0)
    u = np.full(2000, (hold + load) / P["E"])
    sim = extender.simulate_link(
        u, DT, P["J"], P["D"], P["Mg"], P["C"], P["E"], fs_max=45.0, q0=q0, counts_per_rev=0
    )
    assert sim["stuck"].all()
    est = extender.ForceEstimator(
        P["J"], P["D"], P["Mg"], P["C"], P["E"], fs_max=fs, dead_zone=dead_zone
    )
    fhat = est.run(u, sim["q"])
    fm = P["E"] * u[-1] - P["Mg"] * np.sin(sim["q"][-1])
    if abs(fm) <= fs:
        expected = 0.0
    else:
        expected = fm if dead_zone == "paper" else fm - fs * np.sign(fm)
    np.testing.assert_allclose(fhat[-1], expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda e: e.update(float("nan"), 0.1), "u is NaN"),
        (lambda e: e.update(0.1, float("inf")), "q is inf"),
        (lambda e: e.run(np.ones(3), np.ones(4)), "q is of length 4"),
        (lambda e: e.run(np.array([1.0, np.nan]), np.ones(2)), r"u\[1\] is NaN"),
        (lambda e: e.run(np.ones((2, 2)), np.ones(2)), r"u.shape"),
    ],
)
def test_bad_samples_raise_value_error(call, match: str) -> None:
    est = extender.ForceEstimator(4.48, 23.2, 35.01, 14.54, 118.0)
    with pytest.raises(ValueError, match=match):
        call(est)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt is 0"),
        ({"cutoff": -5.0}, "cutoff is -5"),
        ({"delta": -1.0}, "delta is -1"),
        ({"fs_max": float("nan")}, "fs_max is NaN"),
        ({"lookahead": 0}, "lookahead is 0"),
        ({"dead_zone": "soft"}, 'dead_zone is "soft"'),
    ],
)
def test_bad_settings_raise_value_error(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        extender.ForceEstimator(4.48, 23.2, 35.01, 14.54, 118.0, **kwargs)
    with pytest.raises(ValueError, match="E is -1"):
        extender.ForceEstimator(4.48, 23.2, 35.01, 14.54, -1.0)
