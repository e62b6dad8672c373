"""``mussv`` of a dynamic system (MATLAB's mussv on an frd): per-frequency bounds.

References: the matrix form of ``mussv`` on the frequency response computed here with
numpy (C (sI − A)⁻¹ B + D at s = jω or z = e^{jω dt}), and closed forms for full blocks.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from extender.robust import mu_sweep, mussv
from extender.robust.mu import MuBounds, MuSweep
from extender.robust.systems import default_grid


def _response(sys: control.StateSpace, w: float) -> np.ndarray:
    s = np.exp(1j * w * sys.dt) if sys.dt else 1j * w
    n = sys.A.shape[0]
    return sys.C @ np.linalg.solve(s * np.eye(n) - sys.A, sys.B) + sys.D


def _plant(dt: float = 0.0) -> control.StateSpace:
    """A stable 3-input, 3-output system for a mixed structure (real, complex, full)."""
    rng = np.random.default_rng(11)
    A = np.diag([-1.0, -3.0, -10.0, -0.5]) + 0.3 * rng.standard_normal((4, 4))
    G = control.ss(A, rng.standard_normal((4, 3)), rng.standard_normal((3, 4)),
                   0.2 * rng.standard_normal((3, 3)))  # fmt: skip
    return control.c2d(G, dt) if dt else G


BLK = [[-1, 0], [1, 0], [1, 1]]


@pytest.mark.parametrize("dt", [0.0, 0.05])
def test_mussv_of_a_system_is_mussv_of_its_response_at_each_frequency(dt: float) -> None:
    G = _plant(dt)
    om = np.array([0.0, 0.3, 1.0, 3.0, 20.0]) if not dt else np.linspace(0, math.pi / dt, 5)
    sw = mussv(G, BLK, omega=om)
    assert isinstance(sw, MuSweep)
    np.testing.assert_array_equal(sw.omega, om)
    for i, w in enumerate(om):
        b = mussv(_response(G, float(w)), BLK)
        assert isinstance(b, MuBounds)
        # both are certified bounds of the same μ: they bracket each other
        assert sw.lower[i] <= b.upper * (1 + 1e-6) and b.lower <= sw.upper[i] * (1 + 1e-6)
        assert sw.upper[i] == pytest.approx(b.upper, rel=2e-3)
    # it is mu_sweep's machinery, not a second implementation
    ref = mu_sweep(G, BLK, om)
    np.testing.assert_array_equal(sw.upper, ref.upper)
    np.testing.assert_array_equal(sw.lower, ref.lower)


def test_full_block_of_tf_tuple_and_frd_is_the_largest_singular_value() -> None:
    om = np.logspace(-2, 2, 15)
    exact = 2.0 / np.sqrt(1 + om**2)
    for sys in (control.tf([2.0], [1.0, 1.0]), ([[-1.0]], [[1.0]], [[2.0]], [[0.0]])):
        sw = mussv(sys, [[1, 1]], omega=om)
        np.testing.assert_allclose(sw.upper, exact, rtol=1e-6)
        np.testing.assert_allclose(sw.lower, exact, rtol=1e-6)
    G = _plant()
    frd = control.frd(np.stack([_response(G, w) for w in om], axis=-1), om)
    sw = mussv(frd, [[3, 3]])  # the FRD's own frequencies
    np.testing.assert_array_equal(sw.omega, om)
    sv = [np.linalg.norm(_response(G, w), 2) for w in om]
    np.testing.assert_allclose(sw.upper, sv, rtol=1e-6)


def test_default_grid_and_static_systems() -> None:
    G = control.tf([2.0], [1.0, 1.0])
    sw = mussv(G, [[1, 1]])
    np.testing.assert_array_equal(sw.omega, default_grid(control.ss(G)))
    M = np.array([[1.0, 2.0], [0.5, -1.0]])
    static = control.ss([], [], [], M)
    assert isinstance(mussv(static, [[2, 2]]), MuBounds)  # the matrix form, unchanged
    sw = mussv(static, [[2, 2]], omega=[0.0, 5.0])  # a (constant) sweep when asked
    np.testing.assert_allclose(sw.upper, np.linalg.norm(M, 2), rtol=1e-6)


def test_mussv_refuses_omega_with_a_matrix_and_init_with_a_system() -> None:
    with pytest.raises(ValueError, match="omega is given but M is a ndarray, one matrix"):
        mussv(np.eye(2), [[2, 2]], omega=[1.0])
    warm = mussv(np.eye(1), [[1, 1]])
    with pytest.raises(ValueError, match="init is a warm start for one matrix"):
        mussv(control.tf([1.0], [1.0, 1.0]), [[1, 1]], omega=[1.0], init=warm)
    with pytest.raises(ValueError, match="blk"):
        mussv(_plant(), [[1, 1]], omega=[1.0])
