"""The extender simulator (crates/extender-core/src/sim/) against independent references.

- The linear closed loop (friction, gravity and quantisation off, no noise) against an
  exact zero-order-hold discretisation of the same continuous plant (scipy.linalg.expm)
  with the controller and the Fs filter stepped in numpy (Fs from scipy.signal.bilinear).
- The environment-force estimate against Ef applied to the true environment force by
  scipy.signal.lsim.
- Energy/passivity of the human arm and of the environments.
"""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import extender
from extender.simulate import TABLE1_LINK

E, J, D = 118.0, 4.48, 23.2
HM, HD, HK = 2.5, 50.0, 60.0
DT = 1e-3


@pytest.fixture(scope="module")
def pi_controller(tmp_path_factory: pytest.TempPathFactory) -> extender.Controller:
    """A stabilising PI with roll-off, 0.03 (s + 5)/s · 100/(s + 100) V/N (margins ≥ 7x, 40°
    for k_e ≤ 12.5 kN/m with the human of Eq. 1; not the μ design)."""
    s = control.tf("s")
    path = tmp_path_factory.mktemp("k") / "pi.json"
    return extender.export_controller(0.03 * (s + 5) / s * 100 / (s + 100), path)


@pytest.fixture(scope="module")
def pi_controller_fh(tmp_path_factory: pytest.TempPathFactory) -> extender.Controller:
    """The same PI on the measured human force alone: a two-input controller [Fs f_h, f̂_e]
    whose f̂_e column is zero, so the loop is y = Fs f_h whatever α is (α must be in
    (0, 1]; the one-input form would mix α f̂_e in)."""
    s = control.tf("s")
    k = control.ss(0.03 * (s + 5) / s * 100 / (s + 100))
    k2 = control.ss(k.A, np.hstack([k.B, np.zeros_like(k.B)]), k.C, np.hstack([k.D, [[0.0]]]))
    path = tmp_path_factory.mktemp("k") / "pi_fh.json"
    return extender.export_controller(k2, path, inputs=[("f_h", "N"), ("f_e_hat", "N")])


def reference_linear_loop(
    ctrl: extender.Controller, k_e: float, c_e: float, amp: float, omega: float, n: int
) -> dict[str, np.ndarray]:
    """The same linear loop, integrated exactly between samples (ZOH on u).

    State [q, q̇, ξ, s1, s2]: (J+Hm) q̈ = E u + u_n − (D+Hd) q̇ − Hk (q − ξ) − k_e q − c_e q̇,
    ξ̇ = 0.2 (q − ξ), and an exosystem s1' = ω s2, s2' = −ω s1 with u_n = amp·s1, so
    u_n(t) = amp sin(ω t) is reproduced exactly by the matrix exponential.
    """
    m = J + HM
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1, :] = [-(HK + k_e) / m, -(D + HD + c_e) / m, HK / m, amp / m, 0.0]
    A[2, 0], A[2, 2] = 0.2, -0.2
    A[3, 4], A[4, 3] = omega, -omega
    B = np.zeros((5, 1))
    B[1, 0] = E / m
    M = np.zeros((6, 6))
    M[:5, :5], M[:5, 5:] = A, B
    Md = scipy.linalg.expm(M * DT)
    Ad, Bd = Md[:5, :5], Md[:5, 5]
    # Fs: 2nd-order Butterworth at 50 rad/s, bilinear without prewarping.
    wc = 50.0
    bz, az = scipy.signal.bilinear([wc**2], [1.0, math.sqrt(2) * wc, wc**2], fs=1.0 / DT)
    Ak, Bk, Ck, Dk = (np.atleast_2d(x) for x in ctrl.discrete)
    x = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    xk = np.zeros(Ak.shape[0])
    zi = np.zeros(2)
    u_prev = 0.0
    out = {k: np.zeros(n) for k in ("q", "f_h", "u", "f_e")}
    for k in range(n):
        q, qd, xi, s1, _ = x
        qdd = (E * u_prev + amp * s1 - (D + HD) * qd - HK * (q - xi) - k_e * q - c_e * qd) / m
        f_h = amp * s1 - HM * qdd - HD * qd - HK * (q - xi)
        y, zi = scipy.signal.lfilter(bz, az, [f_h], zi=zi)
        u = float((Ck @ xk + Dk[:, 0] * y[0])[0])
        xk = Ak @ xk + Bk[:, 0] * y[0]
        out["q"][k], out["f_h"][k], out["u"][k], out["f_e"][k] = q, f_h, u, k_e * q + c_e * qd
        x = Ad @ x + Bd * u
        u_prev = u
    return out


@pytest.mark.parametrize(("k_e", "c_e"), [(0.0, 0.0), (4000.0, 10.0), (12500.0, 0.0)])
def test_linear_loop_matches_exact_discretisation(
    pi_controller_fh: extender.Controller, k_e: float, c_e: float
) -> None:
    """RK4 with 8 substeps against the exact ZOH solution: tolerance 1e-9 of the peak.

    RK4's global error is ~(λh)⁴/120 per unit time for the fastest closed-loop mode
    (|λ| ≲ 150 rad/s, h = 0.125 ms): ~1e-12 relative (measured 1e-13 to 1e-12);
    1e-9 leaves room for float rounding over 3000 samples.
    """
    n, amp, omega = 3000, 20.0, 6.0
    env = "free" if k_e == 0 else f"spring:{k_e}:{c_e}"
    r = extender.simulate(
        pi_controller_fh, env=env, alpha=0.1, human=f"sine:{amp}:{omega}", duration=n * DT,
        noise_std=0.0, friction=False, gravity=False, counts_per_rev=0, substeps=8,
        u_sat=math.inf, u_max=1e6, slew=1e12,
    )  # fmt: skip
    ref = reference_linear_loop(pi_controller_fh, k_e, c_e, amp, omega, n)
    for name, got in (("q", r.q), ("f_h", r.f_h), ("u", r.u), ("f_e", r.f_e)):
        scale = np.abs(ref[name]).max() if np.abs(ref[name]).max() > 0 else 1.0
        err = np.abs(got - ref[name]).max() / scale
        assert err < 1e-9, f"{name}: relative error {err:.2e}"
    assert r.latched is None


def test_environment_estimate_is_ef_of_the_true_force(pi_controller: extender.Controller) -> None:
    """f̂_e = F̂_ex + Ef f_h against Ef f_e (scipy lsim), delayed by the look-ahead + 1.

    Linear plant, estimator with the true link, no noise or quantisation. The estimator
    approximates the angle between samples by a first-order hold (error ~(ωh)²/12 on
    q̈*): measured 0.07 % of the peak; the tolerance is 0.2 %, which a lag off by one
    sample already exceeds (0.4-0.5 %), so the test also pins the alignment.
    """
    n = 4000
    r = extender.simulate(
        pi_controller, env="spring:4000", alpha=0.1, human="sine:20:6", duration=n * DT,
        noise_std=0.0, friction=False, gravity=False, counts_per_rev=0, substeps=8,
    )  # fmt: skip
    ef = control.tf([1.0], [1 / 50.0, 1.0]) ** 4
    num, den = np.asarray(ef.num[0][0]), np.asarray(ef.den[0][0])
    t = r.t
    # f_e is continuous; lsim's default linear interpolation between samples matches it to O(h²).
    _, ref, _ = scipy.signal.lsim((num, den), r.f_e, t)
    lag = 3  # EstimatorConfig.lookahead (2) + 1 sample (see LinkEstimator)
    got = r.f_e_hat[lag:]
    want = ref[:-lag]
    skip = 500  # start-up of the filters
    err = np.abs(got[skip:] - want[skip:]).max()
    assert err < 0.002 * np.abs(r.f_e).max(), f"max error {err:.3f} N"


@pytest.mark.parametrize(
    "env", ["spring:4000:20", "wire:8000:0.005:30", "contact:12500:-0.003:5", "free"]
)
def test_passive_human_and_environment_dissipate(tmp_path: Path, env: str) -> None:
    """With u = 0 (controller output limited to 0) and no intention, a push makes the
    link + arm + environment ring down: the stored energy never grows.

    Energy = ½(J+Hm)q̇² + ½Hk w² + environment's ½k·deflection² with w = q − ξ (the
    washout state); it is computed here from the logged q, q̇ and an independent
    integration of ξ̇ = 0.2(q − ξ) (trapezoid). Tolerance 1e-6 of the initial energy per
    sample for numerical noise.
    """
    zero = extender.export_controller(control.tf([0.0], [1.0]), tmp_path / "zero.json")
    r = extender.simulate(
        zero, env=env, alpha=0.1, human=([0.0, 0.01, 0.02, 5.0], [0.0, 400.0, 0.0, 0.0]),
        duration=3.0, noise_std=0.0, friction=False, gravity=False, counts_per_rev=0,
        substeps=8,
    )  # fmt: skip
    q, qd = r.q, r.qd
    xi = np.zeros_like(q)
    for k in range(1, len(q)):
        a = 0.2 * DT / 2
        xi[k] = (xi[k - 1] * (1 - a) + a * (q[k] + q[k - 1])) / (1 + a)
    w = q - xi
    kind, *vals = env.split(":")
    k_e = float(vals[0]) if vals else 0.0
    if kind == "spring":
        defl = q
    elif kind == "wire":
        defl = np.maximum(q - float(vals[1]), 0.0)
    elif kind == "contact":
        defl = np.maximum(float(vals[1]) - q, 0.0)
    else:
        defl = np.zeros_like(q)
    energy = 0.5 * (J + HM) * qd**2 + 0.5 * HK * w**2 + 0.5 * k_e * defl**2
    after = energy[25:]  # after the 20 ms push
    assert after[0] > 1e-3, "the push stored energy"
    growth = np.diff(after).max()
    assert growth < 1e-6 * after[0], f"energy grew by {growth:.3e} J"
    assert after[-1] < 0.5 * after[0]


def test_human_parameters_outside_their_range_are_rejected(
    pi_controller: extender.Controller,
) -> None:
    with pytest.raises(ValueError, match=r"hm is 3.5; expected a value in \[2, 3\]"):
        extender.simulate(pi_controller, human_params=(3.5, 50.0, 60.0), duration=0.1)
    with pytest.raises(ValueError, match="--env is `spring`"):
        extender.simulate(pi_controller, env="spring", duration=0.1)
    with pytest.raises(ValueError, match=r"dead_zone is \"bogus\"; expected 'paper'"):
        extender.simulate(pi_controller, duration=0.1, dead_zone="bogus")


def test_eq8_dead_zone_does_not_step_in_contact(pi_controller: extender.Controller) -> None:
    """Pushing a spring with a slow sinusoid, q̇ passes ±δ at every turn: the estimator's
    default dead zone (Eq. 8) passes the contact force on unchanged, so F̂_ex moves by
    filtered amounts only; the continuous one subtracts F_s^max at rest and not in motion,
    so it steps by F_s^max at each turn (the kick that excites stick-slip, see
    estimator.rs). Thresholds: 5 % and 90 % of F_s^max (measured 0.15 N m and 17.5 N m)."""
    fs_max = TABLE1_LINK[5]
    steps = {}
    for dz in ("paper", "continuous"):
        r = extender.simulate(
            pi_controller, env="spring:4000", human="sine:20:0.5", duration=20.0, dead_zone=dz
        )
        steps[dz] = float(np.max(np.abs(np.diff(r.f_ex_hat[r.t > 5.0]))))
    assert steps["paper"] < 0.05 * fs_max
    assert steps["continuous"] > 0.9 * fs_max


def test_seeded_noise_is_reproducible(pi_controller: extender.Controller) -> None:
    a = extender.simulate(pi_controller, duration=0.5, seed=3, noise_std=1.0)
    b = extender.simulate(pi_controller, duration=0.5, seed=3, noise_std=1.0)
    c = extender.simulate(pi_controller, duration=0.5, seed=4, noise_std=1.0)
    np.testing.assert_array_equal(a.f_h_meas, b.f_h_meas)
    assert np.abs(a.f_h_meas - c.f_h_meas).max() > 0.1
    # The noise is what was asked for: sensor minus truth has sd 1 N (5 % for 500 samples).
    assert abs(np.std(a.f_h_meas - a.f_h) - 1.0) < 0.15


def test_table1_link_is_the_default() -> None:
    assert TABLE1_LINK[:5] == (4.48, 23.2, 35.01, 14.54, 118.0)


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.5, math.nan])
def test_alpha_outside_0_1_is_refused(pi_controller: extender.Controller, alpha: float) -> None:
    """One α rule everywhere (ExtenderProblem, extender-rt): 0 < α <= 1."""
    with pytest.raises(ValueError, match="alpha"):
        extender.simulate(pi_controller, alpha=alpha, duration=0.01)


def test_controller_for_another_loop_is_refused(tmp_path: Path) -> None:
    """dt = 0.01 s (extender-rt refuses it too) and a position → force controller."""
    s = control.tf("s")
    slow = extender.export_controller(1 / (s + 1), tmp_path / "slow.json", dt=0.01)
    with pytest.raises(ValueError, match=r"dt = 0.01 s .*1000 Hz"):
        extender.simulate(slow, duration=0.1)
    pos = extender.export_controller(
        1 / (s + 1), tmp_path / "pos.json", inputs=[("x", "m")], outputs=[("f", "N")]
    )
    with pytest.raises(ValueError, match=r"x \[m\] to f \[N\].*motor voltage \[V\]"):
        extender.simulate(pos, duration=0.1)
