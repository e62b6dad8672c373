"""Experiments and the sampled-data check, against independent closed forms.

- ``human_profile``: closed-form sinusoid/one-sided profile.
- ``force_error``: on a hand-made record where the answer is known exactly.
- ``sampled_loop_spectral_radius``: a first-order plant under a static gain k, whose
  ZOH closed-loop pole is e^{a dt} + (e^{a dt} - 1) b k / a.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from extender.paper.design import closed_loop_stable, sampled_loop_spectral_radius
from extender.paper.experiments import (
    force_error,
    human_profile,
    linear_error,
    run_experiment,
    static_error,
)
from extender.simulate import SimResult, demo_controller


def test_human_profile_closed_form():
    t, u = human_profile(5.0, amplitude=3.0, omega=2.0, ramp=0.0)
    np.testing.assert_allclose(u, 3.0 * np.sin(2.0 * t), atol=1e-12)
    t, u = human_profile(5.0, amplitude=3.0, omega=2.0, ramp=0.0, one_sided=True)
    np.testing.assert_allclose(u, 3.0 * (1 - np.cos(2.0 * t)), atol=1e-12)
    assert u.min() >= 0.0


def _record(f_h: np.ndarray, f_e_hat: np.ndarray) -> SimResult:
    n = f_h.size
    z = np.zeros(n)
    return SimResult(
        t=np.arange(n) * 1e-3, f_h=f_h, f_e=z, f_e_hat=f_e_hat, u=z, q=z,
        faults=np.zeros(n, np.uint8), q_meas=z, f_h_meas=f_h, f_h_filt=f_h, f_ex_hat=z,
        y=z, u_cmd=z, u_n=z, qd=z, fresh=np.ones(n, bool),
    )  # fmt: skip


def test_force_error_exact():
    t = np.arange(5000) * 1e-3
    f_h = 10.0 * np.sin(t)
    # alpha * f_e_hat = 0.9 f_h: the error is exactly 10 % of the peak of f_h.
    r = _record(f_h, 0.9 * f_h / 0.1)
    assert force_error(r, alpha=0.1, settle=0.0) == pytest.approx(0.1, rel=1e-12)
    with pytest.raises(ValueError, match="settle = 6.0 s leaves no samples"):
        force_error(r, alpha=0.1, settle=6.0)  # the record ends at 4.999 s


def test_sampled_loop_first_order_closed_form():
    # x' = a x + b u, y = x, u = k y: ZOH gives x+ = e^{a dt} x + (e^{a dt} - 1) b/a u.
    a, b, k, dt = -2.0, 3.0, -50.0, 1e-3
    P = control.ss([[a]], [[0.0, b]], [[0.0], [1.0]], [[0.0, 0.0], [0.0, 0.0]])
    K = control.ss([], [], [], [[k]])
    phi = math.exp(a * dt)
    expected = abs(phi + (phi - 1.0) * b / a * k)
    assert sampled_loop_spectral_radius(P, K, 1, 1, dt) == pytest.approx(expected, rel=1e-12)
    assert closed_loop_stable(P, K, 1, 1)  # continuous pole a + b k = -152
    # A gain that is stable in continuous time but not at dt = 0.1 s (|pole| > 1).
    assert sampled_loop_spectral_radius(P, K, 1, 1, 0.1) > 1.0


def test_spring_experiment_with_the_demo_controller(tmp_path):
    ctrl = demo_controller(tmp_path / "pi.json")
    r = run_experiment(ctrl, "spring", duration=6.0)
    assert r.stable
    assert 0.0 < r.error < 2.0  # the PI is no mu design: only sanity here
    assert r.peak_f_e > r.peak_f_h  # the spring is engaged (forces amplified)
    with pytest.raises(ValueError, match="name"):
        run_experiment(ctrl, "rope")


@pytest.mark.parametrize(("name", "k_env", "one_sided", "omega"), [
    ("spring", 4000.0, False, 0.5), ("spring", 4000.0, False, 2.0), ("wire", 20000.0, True, 0.5),
])  # fmt: skip
def test_linear_error_predicts_the_frictionless_simulation(tmp_path, name, k_env, one_sided, omega):
    """The 1 kHz simulation without friction, gravity and noise against the closed form.

    Tolerance 5e-3 absolute: what is left is the 1 kHz Tustin discretisation of K, the
    sensor/estimator filters and the plant integrator (observed ≤ 1.5e-3 at 2 rad/s).
    """
    s = control.tf("s")
    K = 0.03 * (s + 5) / s * 100 / (s + 100)  # the demo PI, written below from the same tf
    ctrl = demo_controller(tmp_path / "pi.json")
    period = 2 * math.pi / omega
    r = run_experiment(
        ctrl, name, omega=omega, duration=6 * period, settle=3 * period,
        friction=False, gravity=False, noise_std=0.0,
    )  # fmt: skip
    assert r.stable
    predicted = linear_error(K, omega, k_env, one_sided=one_sided)
    assert r.error == pytest.approx(predicted, abs=5e-3)
    assert 0.05 < predicted < 0.9  # a regime where the comparison means something


def test_static_error_is_the_low_frequency_limit():
    # A lag controller with finite DC gain: K(0) = -0.9 V/N.
    s = control.tf("s")
    K = -0.9 * 1 / (s + 1)
    assert linear_error(K, 1e-4, 1e6) == pytest.approx(static_error(-0.9), rel=1e-3)
    assert static_error(0.0) == pytest.approx(0.9)  # no controller: 1 − α
    # < 10 % needs |1 + α E K(0)| ≥ 10 (1 − α) = 9.
    assert static_error(8.0 / 11.8) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="k_env"):
        linear_error(K, 1.0, 0.0)
