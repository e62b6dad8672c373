"""Potter square-root RLS (extender.PotterRls) against independent references.

References: the weighted batch least-squares solution with the prior,
theta = P (sum lambda^(N-k) a_k y_k / r), P = (sum lambda^(N-k) a_k a_k^T / r + lambda^N P0^-1)^-1,
computed with numpy's dense solvers; and a textbook conventional RLS in numpy.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import extender

TRUTH = np.array([4.48, 23.2, 35.01, 14.54])


def data(n: int, seed: int, noise: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, 4))
    return A, A @ TRUTH + noise * rng.standard_normal(n)


def batch(A: np.ndarray, y: np.ndarray, lam: float, p0: float, r: float = 1.0):
    n = len(y)
    w = lam ** (n - 1 - np.arange(n)) / r
    info = (A * w[:, None]).T @ A + lam**n / p0 * np.eye(A.shape[1])
    P = np.linalg.inv(info)
    return np.linalg.solve(info, A.T @ (w * y)), P


@pytest.mark.parametrize(("lam", "r"), [(1.0, 1.0), (0.99, 1.0), (0.95, 0.25)])
def test_matches_weighted_batch_least_squares(lam: float, r: float) -> None:
    """theta to 1e-8 relative (the issue's tolerance); P to 1e-7 of its norm.

    Both are O(N eps cond) rounding differences between two exact formulas; N = 500
    and cond(info) < 1e3 here, so 1e-8 leaves two orders of margin.
    """
    A, y = data(500, 1)
    # The exact weighted LS: no trace bound (see test_forgetting_windup_is_bounded).
    rls = extender.PotterRls(4, forgetting=lam, p0=1e6, noise_variance=r, trace_bound=math.inf)
    theta = rls.fit(A, y)
    theta_ref, P_ref = batch(A, y, lam, 1e6, r)
    np.testing.assert_allclose(theta, theta_ref, rtol=1e-8)
    np.testing.assert_allclose(rls.covariance, P_ref, rtol=0, atol=1e-7 * np.abs(P_ref).max())
    P = rls.covariance
    np.testing.assert_allclose(rls.factor @ rls.factor.T, P, rtol=0, atol=1e-14 * np.abs(P).max())


def test_update_loop_equals_fit() -> None:
    """The same recursion: bit-for-bit equal theta, P and prior errors."""
    A, y = data(300, 2)
    a, b = extender.PotterRls(4, forgetting=0.98), extender.PotterRls(4, forgetting=0.98)
    errors = [a.update(row, yk) for row, yk in zip(A, y, strict=True)]
    b.fit(A, y)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    # Prior error of the first update is y0 (theta starts at 0).
    assert errors[0] == y[0]


def test_reset_restores_the_prior() -> None:
    A, y = data(50, 3)
    rls = extender.PotterRls(4, p0=100.0)
    rls.fit(A, y)
    rls.reset()
    np.testing.assert_array_equal(rls.theta, np.zeros(4))
    np.testing.assert_allclose(rls.covariance, 100.0 * np.eye(4), rtol=1e-15)


def conventional_rls(A: np.ndarray, y: np.ndarray, lam: float, p0: float, every: int):
    """Textbook RLS, P <- (I - K a^T) P / lambda, checked every `every` updates."""
    n = A.shape[1]
    P = p0 * np.eye(n)
    theta = np.zeros(n)
    eye = np.eye(n)
    worst_asym, min_eig, finite = 0.0, np.inf, True
    for k, (a, yk) in enumerate(zip(A, y, strict=True)):
        Pa = P @ a
        K = Pa / (lam + a @ Pa)
        theta = theta + K * (yk - a @ theta)
        P = (eye - np.outer(K, a)) @ P / lam
        if k % every == every - 1:
            finite &= bool(np.all(np.isfinite(P)))
            if not finite:
                break
            worst_asym = max(worst_asym, np.abs(P - P.T).max() / np.abs(P).max())
            min_eig = min(min_eig, np.linalg.eigvalsh((P + P.T) / 2).min() / np.abs(P).max())
    return finite, worst_asym, min_eig


def test_ill_conditioned_potter_stays_psd_conventional_does_not() -> None:
    """10^5 updates on nearly collinear, badly scaled regressors (lambda = 0.999).

    Potter's P = W W^T is finite, symmetric to rounding (1e-12 relative) and PSD
    (min eigenvalue > -1e-12 ||P||); conventional RLS, on the same data, is not.
    """
    rng = np.random.default_rng(4)
    n = 100_000
    x = rng.uniform(-0.5, 0.5, n)
    A = np.column_stack(
        [x, x + 1e-7 * rng.uniform(-0.5, 0.5, n), 1e-4 * rng.uniform(-0.5, 0.5, n), np.ones(n)]
    )
    y = 2.0 * A[:, 0] - A[:, 1] + 3.0 * A[:, 3]
    rls = extender.PotterRls(4, forgetting=0.999, p0=1e8)
    worst_asym, min_eig = 0.0, np.inf
    for chunk in range(0, n, 1000):
        rls.fit(A[chunk : chunk + 1000], y[chunk : chunk + 1000])
        P = rls.covariance
        assert np.all(np.isfinite(P))
        worst_asym = max(worst_asym, np.abs(P - P.T).max() / np.abs(P).max())
        min_eig = min(min_eig, np.linalg.eigvalsh((P + P.T) / 2).min() / np.abs(P).max())
    assert worst_asym < 1e-12 and min_eig > -1e-12, (worst_asym, min_eig)
    finite, c_asym, c_eig = conventional_rls(A, y, 0.999, 1e8, every=100)
    assert (not finite) or c_asym > 1e-6 or c_eig < -1e-6, (finite, c_asym, c_eig)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    lam=st.floats(0.9, 1.0),
    n=st.integers(1, 80),
    p0=st.floats(1e-2, 1e4),
)
def test_property_covariance_is_the_batch_inverse(seed: int, lam: float, n: int, p0: float) -> None:
    """Any data, lambda, p0: P = (sum lambda^(N-k) a a^T + lambda^N P0^-1)^-1 to 1e-8 of norm."""
    A, y = data(n, seed)
    rls = extender.PotterRls(4, forgetting=lam, p0=p0, trace_bound=math.inf)
    rls.fit(A, y)
    _, P_ref = batch(A, y, lam, p0)
    np.testing.assert_allclose(rls.covariance, P_ref, rtol=0, atol=1e-8 * np.abs(P_ref).max())
    assert np.linalg.eigvalsh(rls.covariance).min() > -1e-12 * np.abs(P_ref).max()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 0}, "n is 0"),
        ({"n": -2}, "n is -2"),
        ({"n": 100_000}, r"n is 100000; expected an integer in 1\.\.=1024"),
        ({"n": 2**63 - 1}, "n is 9223372036854775807"),
        ({"n": 2**200}, "n is 1606938"),
        (
            {"n": 4, "p0": 1e300},
            r"p0 is 1000000000000000000000.*; expected a value in \(0, 1e100\]",
        ),
        ({"n": 4, "trace_bound": 0.0}, "trace_bound is 0"),
        ({"n": 4, "forgetting": 0.0}, "forgetting is 0"),
        ({"n": 4, "forgetting": 1.01}, "forgetting is 1.01"),
        ({"n": 4, "forgetting": float("nan")}, "forgetting is NaN"),
        ({"n": 4, "p0": -1.0}, "p0 is -1"),
        ({"n": 4, "noise_variance": 0.0}, "noise_variance is 0"),
    ],
)
def test_bad_settings_raise_value_error(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        extender.PotterRls(**kwargs)


def test_bad_data_raises_value_error() -> None:
    rls = extender.PotterRls(4)
    with pytest.raises(ValueError, match="a has length 3; expected 4"):
        rls.update([1.0, 2.0, 3.0], 1.0)
    with pytest.raises(ValueError, match="y"):
        rls.update([1.0, 2.0, 3.0, 4.0], float("nan"))
    with pytest.raises(ValueError, match=r"A.shape, y.shape"):
        rls.fit(np.ones((5, 4)), np.ones(4))
    A = np.ones((5, 4))
    A[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"A\[9\] is NaN"):
        rls.fit(A, np.ones(5))
    # Nothing was applied by the rejected calls.
    np.testing.assert_array_equal(rls.theta, np.zeros(4))


def test_forgetting_windup_is_bounded() -> None:
    """1e6 updates at lambda = 0.99 exciting one direction only (the issue: NaN after
    ~70k). The trace bound (default n p0) keeps P finite, PSD and trace P <= n p0
    (+1e-9 relative rounding); nothing is skipped; the estimator still learns all four
    parameters once the data excites them (1 % on 2000 noisy samples)."""
    p0 = 1e3
    rls = extender.PotterRls(4, forgetting=0.99, p0=p0)
    assert rls.trace_bound == 4 * p0
    A = np.zeros((1_000_000, 4))
    A[:, 0] = 1.0
    rls.fit(A, np.full(1_000_000, 2.0))
    P = rls.covariance
    assert np.all(np.isfinite(P)) and np.trace(P) <= 4 * p0 * (1 + 1e-9)
    assert np.linalg.eigvalsh(P).min() >= -1e-12 * np.abs(P).max()
    assert rls.skipped == 0 and abs(rls.theta[0] - 2.0) < 1e-6
    A2, y2 = data(2000, 4)
    theta = rls.fit(A2, y2)
    np.testing.assert_allclose(theta, TRUTH, rtol=1e-2)
    # Without the bound the same run overflows: what the bound prevents.
    unbounded = extender.PotterRls(4, forgetting=0.99, p0=p0, trace_bound=math.inf)
    unbounded.fit(A[:100_000], np.full(100_000, 2.0))
    assert not np.all(np.isfinite(unbounded.covariance)) or unbounded.skipped > 0


def test_huge_regressors_and_overflowing_errors_never_give_nan() -> None:
    """|a| = 1e155 (one update made theta and W NaN) and 1e76 (learned nothing): the
    update is rescaled, theta matches the unscaled fit; an error at the edge of
    overflow is a counted skip that leaves theta and P unchanged."""
    A, y = data(200, 8)
    ref = extender.PotterRls(4).fit(A, y)
    for big in (1e76, 1e155):
        # (big a, big y, r) is (a, y, r / big^2): the unscaled fit up to the prior's
        # weight (p0 = 1e6 against r = 1: ~1e-6 relative), so rtol 1e-3 is loose.
        rls = extender.PotterRls(4, noise_variance=1.0)
        theta = rls.fit(A * big, y * big)
        assert np.all(np.isfinite(theta)) and np.all(np.isfinite(rls.covariance))
        if big < 1e150:
            assert rls.skipped == 0
            np.testing.assert_allclose(theta, ref, rtol=1e-3)
        else:
            # r / big^2 is subnormal: P collapses into the underflow range after ~20
            # samples and the later ones are counted skips (never NaN); theta is the
            # fit of those first samples (measured 3e-3 from ref), so 1e-2.
            assert rls.skipped > 0
            np.testing.assert_allclose(theta, ref, rtol=1e-2)
    rls = extender.PotterRls(2, p0=1e100)
    rls.update([1.0, 0.0], sys.float_info.max)
    theta, P = rls.theta.copy(), rls.covariance.copy()
    assert math.isnan(rls.update([1.0, 0.0], -sys.float_info.max))
    assert rls.skipped == 1
    np.testing.assert_array_equal(rls.theta, theta)
    np.testing.assert_array_equal(rls.covariance, P)
    # p0 = 1e100 (the largest accepted) still learns.
    rls = extender.PotterRls(2, p0=1e100)
    rls.fit(np.array([[1.0, 1.0], [1.0, -1.0]]), np.array([3.0, 1.0]))
    np.testing.assert_allclose(rls.theta, [2.0, 1.0], rtol=1e-6)
