"""The μ floor (extender.robust.mu_floor) against independent references: mussv of P11
when the controller cannot act, the closed form 0 of a scalar a + b Q c, brute-force
minimisation over Q (scipy, many starts) for one and for two full blocks, and the μ of
an H∞ controller (S&P Example 2.11) that must lie above the floor at every frequency."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest
import scipy.optimize

from extender.robust import MuFloor, hinfsyn, mu_floor, mu_sweep, mussv
from extender.robust.systems import lft


def _cplx(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.normal(size=shape) + 1j * rng.normal(size=shape)


def _frd(R: np.ndarray, omega: list[float]) -> control.FrequencyResponseData:
    """An FRD with the response R (N, outputs, inputs) at omega."""
    return control.frd(np.moveaxis(R, 0, 2), omega)


def _brute(fun, nx: int, starts: list[np.ndarray]) -> float:
    """Smallest value of fun over many Nelder-Mead starts (tight tolerances)."""
    opts = {"xatol": 1e-10, "fatol": 1e-13, "maxiter": 20000, "maxfev": 20000}
    return min(
        float(scipy.optimize.minimize(fun, x0, method="Nelder-Mead", options=opts).fun)
        for x0 in starts
    )


@pytest.mark.parametrize("zero", ["P12", "P21"])
def test_controller_cannot_act_floor_is_mu_of_p11(zero: str) -> None:
    """P12 = 0 (or P21 = 0): M(Q) = P11 for every Q, so the floor is μ(P11); compared with
    an independent mussv of P11 whose bounds meet (3 full blocks: μ = the D bound), 1e-6."""
    rng = np.random.default_rng(7)
    blk = [[1, 1], [1, 2], [2, 1]]  # M is 4 x 4
    omega = [0.1, 1.0, 10.0]
    R = _cplx(rng, 3, 5, 5)
    if zero == "P12":
        R[:, :4, 4:] = 0.0
    else:
        R[:, 4:, :4] = 0.0
    f = mu_floor(_frd(R, omega), blk, 1, 1, omega)
    for i in range(3):
        ref = mussv(R[i, :4, :4], blk, restarts=8, seed=11)
        assert ref.upper - ref.lower <= 1e-6 * ref.upper  # μ(P11) known to 1e-6
        assert f.lower[i] == pytest.approx(ref.lower, rel=1e-6)
        assert f.upper[i] == pytest.approx(ref.upper, rel=1e-6)
        assert f.lower[i] > f.block_lower[i].max()  # the whole structure, not one block


def test_scalar_loop_floor_is_zero() -> None:
    """M(Q) = a + b Q c with b, c ≠ 0 at every ω: Q = −a/(bc) gives 0 (upper ≤ 1e-9 |a|),
    and the lower bound is exactly 0 (Parrott: B and C span everything)."""
    rng = np.random.default_rng(3)
    omega = np.logspace(-2, 2, 9)
    R = _cplx(rng, 9, 2, 2)
    f = mu_floor(_frd(R, list(omega)), [[1, 1]], 1, 1, omega)
    a, b, c = R[:, 0, 0], R[:, 0, 1], R[:, 1, 0]
    assert np.all(f.lower == 0.0)
    assert np.all(f.upper <= 1e-9 * np.abs(a))
    np.testing.assert_allclose(f.Q[:, 0, 0], -a / (b * c), rtol=1e-9)


def test_one_full_block_parrott_matches_brute_force() -> None:
    """2×2 M with one full block, Q scalar: brute force over (Re Q, Im Q) from a 5×5 grid
    of starts; lower = brute to 1e-6 (Parrott is exact for one full block) and the
    recorded Q reaches it (upper − lower ≤ 1e-6 relative)."""
    rng = np.random.default_rng(5)
    omega = [0.3, 3.0]
    R = _cplx(rng, 2, 3, 3)
    f = mu_floor(_frd(R, omega), [[2, 2]], 1, 1, omega)
    grid = [np.array([x, y]) for x in np.linspace(-3, 3, 5) for y in np.linspace(-3, 3, 5)]
    for i in range(2):
        A, B, C = R[i, :2, :2], R[i, :2, 2:], R[i, 2:, :2]

        def fun(x: np.ndarray, A=A, B=B, C=C) -> float:
            return float(np.linalg.norm(A + B * complex(x[0], x[1]) @ C, 2))

        brute = _brute(fun, 2, grid)
        assert abs(f.lower[i] - brute) <= 1e-6 * brute
        assert f.lower[i] <= brute * (1 + 1e-9)
        assert brute <= f.upper[i] * (1 + 1e-6)
        assert f.upper[i] - f.lower[i] <= 1e-6 * f.lower[i]


def test_two_full_blocks_between_lower_and_upper() -> None:
    """Two full blocks (μ equals its D bound for ≤ 3 full blocks): brute force of
    min over (Q, log d) of σ̄(D M(Q) D⁻¹), 12 starts. lower ≤ brute always; the upper
    estimate is within 1e-5 of the brute-force optimum (regression of its D search)."""
    rng = np.random.default_rng(3)
    blk = [[1, 2], [2, 1]]  # M is 3 x 3: rows 2 + 1, columns 1 + 2
    R = _cplx(rng, 1, 4, 4)
    f = mu_floor(_frd(R, [1.0]), blk, 1, 1, [1.0])
    P11, P12, P21 = R[0, :3, :3], R[0, :3, 3:], R[0, 3:, :3]
    dl, dr = np.array([1, 1, 0]), np.array([1, 0, 0])  # which rows/columns block 1 owns

    def fun(x: np.ndarray) -> float:
        M = P11 + P12 * complex(x[0], x[1]) @ P21
        d = np.exp(np.clip(x[2], -30, 30))
        return float(np.linalg.norm(np.where(dl, d, 1.0)[:, None] * M / np.where(dr, d, 1), 2))

    starts = [np.array([*f.Q[0].ravel().view(float), 0.0])]
    starts += [rng.normal(size=3) for _ in range(11)]
    brute = _brute(fun, 3, starts)
    assert f.lower[0] <= brute
    assert f.upper[0] == pytest.approx(brute, rel=1e-5)


def test_hinfsyn_controller_mu_is_above_the_floor() -> None:
    """S&P Example 2.11's mixed-sensitivity plant and its H∞ controller: the closed
    loop's μ (one 1×2 performance block, μ = σ̄; mussv's upper bound) is at or above the
    floor's lower bound at every frequency, and so is γ over the grid."""
    s = control.tf([1, 0], [1])
    g = 200 / (10 * s + 1) / (0.05 * s + 1) ** 2
    w1 = (s / 1.5 + 10) / (s + 10 * 1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control's connect deprecation
        P = control.augw(g, w1, control.tf(1, 1))
    omega = np.logspace(-3, 3, 25)
    f = mu_floor(P, [[1, 2]], 1, 1, omega)
    K, CL, gam = hinfsyn(P, 1, 1)
    sw = mu_sweep(lft(P, K, 1, 1), [[1, 2]], omega)
    assert isinstance(f, MuFloor)
    assert np.all(sw.upper >= f.lower * (1 - 1e-9))
    assert gam >= f.peak_lower
    assert f.peak_lower > 0.5  # a nontrivial floor (0.765 at 17.8 rad/s)
    np.testing.assert_allclose(f.upper, f.lower, rtol=1e-6)  # one full block: exact


def test_scalar_blocks_count_only_where_unreachable() -> None:
    """A repeated complex scalar (2 × 2, δI) the controller reaches is not bounded (NaN);
    one it cannot reach (its rows of P12 zero) counts with mussv of its P11 block."""
    rng = np.random.default_rng(2)
    R = _cplx(rng, 1, 5, 5)
    R[0, 0:2, 4] = 0.0  # block 0's rows of P12
    f = mu_floor(_frd(R, [1.0]), [[2, 0], [2, 0]], 1, 1, [1.0])
    ref = mussv(R[0, 0:2, 0:2], [[2, 0]])
    assert ref.lower <= f.block_lower[0, 0] * (1 + 1e-9) <= ref.upper * (1 + 1e-9)
    assert np.isnan(f.block_lower[0, 1])
    assert f.lower[0] <= f.upper[0] * (1 + 1e-9)


def test_a_one_by_one_complex_scalar_is_a_full_block() -> None:
    """δ (1 × 1, blk [1, 0]) and a 1 × 1 full block (blk [1, 1]) are the same
    uncertainty: the same floor, by Parrott's value, reachable or not (block 0 is not:
    its floor is |P11_00|; block 1 is, and a SISO Q can null a 1 × 1 block: 0)."""
    rng = np.random.default_rng(5)
    R = _cplx(rng, 1, 3, 3)
    R[0, 0, 2] = 0.0  # block 0's row of P12
    scalar = mu_floor(_frd(R, [1.0]), [[1, 0], [1, 0]], 1, 1, [1.0])
    full = mu_floor(_frd(R, [1.0]), [[1, 1], [1, 1]], 1, 1, [1.0])
    np.testing.assert_allclose(scalar.block_lower, full.block_lower, rtol=1e-12)
    assert scalar.lower[0] == pytest.approx(abs(R[0, 0, 0]), rel=1e-12)
    assert scalar.block_lower[0, 1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"nmeas": 3}, "nmeas = 3; expected 1 <= nmeas < 3"),
        ({"ncon": 0}, "ncon = 0; expected 1 <= ncon"),
        ({"nmeas": 1.0}, "nmeas = 1.0; expected an integer"),
        ({"blk": [[1, 1]]}, r"blk = \[\[1, 1\]\] needs 1 z outputs and 1 w inputs"),
        ({"omega": [1.0, np.nan]}, "omega = .*expected a non-empty array of finite"),
        ({"omega": [-1.0]}, "omega = .*>= 0 rad/s"),
        ({"P": ([[np.nan]], [[1.0, 1.0]], [[1.0], [1.0], [1.0]], np.zeros((3, 2)))}, "P.A"),
        (
            {"P": control.ss([[0.0]], [[1.0, 1.0]], [[1.0], [1.0], [1.0]], np.zeros((3, 2)))},
            "not finite at omega = \\[0.0\\]",
        ),
    ],
)
def test_bad_input_refused(kwargs: dict, match: str) -> None:
    args = {
        "P": control.ss([], [], [], [[1.0, 1.0], [0.0, 1.0], [1.0, 0.0]]),
        "blk": [[1, 2]],
        "nmeas": 1,
        "ncon": 1,
        "omega": [0.0, 1.0],
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        mu_floor(**args)


def test_bad_type_refused() -> None:
    with pytest.raises(TypeError, match="P is str"):
        mu_floor("P", [[1, 2]], 1, 1, [1.0])
