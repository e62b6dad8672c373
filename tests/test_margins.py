"""Disk margins (extender.robust.margins) against closed forms, SLICOT, MATLAB's examples.

References and tolerances:

- closed forms: α = 2 / max_ω |(1 − L)/(1 + L)| (σ = 0) on loops whose peak is known
  analytically (first and second order, an unstable open loop): 1e-6 relative, the
  accuracy asked of the refined peak on continuous frequency;
- SLICOT AB13DD (``control.linfnorm``, tol 1e-10) for the peak where there is no closed
  form (a Padé delay, a discrete loop, a skewed disk): 1e-6 relative;
- the disk's gain and phase margins from MATLAB's documented mapping (σ = 0):
  GM = [(1 − α/2)/(1 + α/2), (1 + α/2)/(1 − α/2)], PM = ±2 atan(α/2): 1e-12 (algebra only);
- MATLAB's published ``diskmargin`` examples (MathWorks reference pages for
  ``diskmargin``, ``gm2dm`` and "Stability Analysis Using Disk Margins"): within 0.5 %,
  MATLAB printing 4 significant digits (and its multiloop figure being a μ bound);
- worst case: a dense grid over the parameter box, the nominal margin at each point:
  lower ≤ sampled minimum ≤ upper · 1.02; with dynamic uncertainty (ultidyn), the exact
  worst case by a boundary search over (ω, parameters, the phase of Δ(jω)) (upper within
  1e-4, the grid's error; lower within 1 %), and ``usample``'s samples on the boundary of
  the uncertainty set (``method="boundary"``, 200 of them): lower ≤ sampled minimum ≤
  1.02 × upper (issue 24's criterion), and over a seed sweep never below the lower bound;
  the worst perturbation substituted by ``usubs`` gives the upper bound to 1e-9 (its
  margin is computed again from scratch).
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import control
import numpy as np
import pytest

from extender import uncertain as U
from extender.robust import DiskMargin, diskmargin, dm2gm, wcdiskmargin


def _peak_ref(sys: control.StateSpace) -> float:
    """max_ω |sys| by SLICOT AB13DD (an independent algorithm: Hamiltonian eigenvalues)."""
    return float(control.linfnorm(sys, tol=1e-10)[0])


def _balanced(L: control.TransferFunction) -> control.TransferFunction:
    """(1 − L)/(1 + L) as one transfer function, its peak 2/α (σ = 0)."""
    num, den = np.asarray(L.num[0][0], float), np.asarray(L.den[0][0], float)
    n = max(num.size, den.size)
    num, den = np.pad(num, (n - num.size, 0)), np.pad(den, (n - den.size, 0))
    return control.tf(den - num, den + num, L.dt)


# --------------------------------------------------------------------------------------
# SISO: closed forms
# --------------------------------------------------------------------------------------
def test_first_order_with_feedthrough_closed_form():
    # L = k (s + z)/(s + p): (1 − L)/(1 + L) = ((1 − k)s + p − kz)/((1 + k)s + p + kz), a
    # ratio monotone in ω², so its peak is at ω = 0 or ∞
    k, z, p = 3.0, 0.2, 1.0
    dm = diskmargin(control.tf([k, k * z], [1.0, p]))
    peak = max(abs(p - k * z) / (p + k * z), abs(1 - k) / (1 + k))
    assert dm.disk_margin == pytest.approx(2 / peak, rel=1e-6)
    assert math.isinf(dm.frequency)  # the peak 0.5 is at ω → ∞
    assert dm.stable and dm.lower_bound == dm.upper_bound == dm.disk_margin


@pytest.mark.parametrize("zeta", [0.5, 0.3, 0.02])
def test_second_order_closed_form(zeta):
    # L = ωn²/(s(s + 2ζωn)): |(1 − L)/(1 + L)|² = 1 + 4/((1/x − x)² + 4ζ²), x = ω/ωn, so
    # the peak is √(1 + 1/ζ²) at ωn: α = 2ζ/√(1 + ζ²). ζ = 0.02 is a sharp resonance
    # (half-power width 0.04 ωn): the refinement has to find it between grid points.
    wn = 3.0
    dm = diskmargin(control.tf([wn**2], [1.0, 2 * zeta * wn, 0.0]))
    assert dm.disk_margin == pytest.approx(2 * zeta / math.sqrt(1 + zeta**2), rel=1e-6)
    assert dm.frequency == pytest.approx(wn, rel=1e-4)  # flat peak: ω to √(1e-6)-ish


def test_unstable_open_loop_closed_form():
    # L = k/(s − 1), k = 3: stable closed loop (pole at 1 − k), |(1 − L)/(1 + L)| =
    # |(jω − 1 − k)/(jω − 1 + k)| peaks at ω = 0 with (k + 1)/(k − 1): α = 2(k − 1)/(k + 1)
    k = 3.0
    dm = diskmargin(control.tf([k], [1.0, -1.0]))
    assert dm.disk_margin == pytest.approx(2 * (k - 1) / (k + 1), rel=1e-6)
    assert dm.frequency == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("order", [1, 3])
def test_pade_delay_loop_against_slicot(order):
    # L = 2 e^{−0.3 s}/(s + 1) with the delay as a Padé approximation: no closed form;
    # the peak of (1 − L)/(1 + L) from SLICOT's H∞ norm (AB13DD)
    num, den = control.pade(0.3, order)
    L = control.tf([2.0], [1.0, 1.0]) * control.tf(num, den)
    dm = diskmargin(L)
    assert dm.disk_margin == pytest.approx(2 / _peak_ref(control.ss(_balanced(L))), rel=1e-6)


def test_discrete_loop_against_slicot():
    # a ZOH-sampled loop (dt = 0.05 s): the grid is the unit circle up to π/dt
    L = control.c2d(control.tf([4.0], [1.0, 2.0, 0.0]), 0.05, "zoh")
    dm = diskmargin(L)
    assert dm.omega.max() == pytest.approx(math.pi / 0.05)
    assert dm.disk_margin == pytest.approx(2 / _peak_ref(control.ss(_balanced(L))), rel=1e-6)


@pytest.mark.parametrize("sigma", [-0.5, 0.7, 1.0])
def test_skewed_disk_against_slicot(sigma):
    # α = 1/‖S + (σ − 1)/2‖∞ (Seiler, Packard & Gahinet 2020); σ = 1 is the classical
    # distance from L to −1 (α = 1/‖S‖∞)
    L = control.tf([4.0], [1.0, 2.0, 0.0]) * control.tf([1.0], [0.1, 1.0])
    S = control.feedback(control.tf([1.0], [1.0]), L)
    ref = 1 / _peak_ref(control.ss(S + (sigma - 1) / 2))
    assert diskmargin(L, sigma=sigma).disk_margin == pytest.approx(ref, rel=1e-6)


def test_worst_perturbation_destabilises():
    # the reported factor f lies on the disk's boundary and 1 + L(jω) f = 0 at `frequency`
    L = control.tf([25.0], [1.0, 10.0, 10.0, 10.0])
    dm = diskmargin(L)
    (f,) = dm.worst_perturbation
    Lw = complex(L(1j * dm.frequency))
    assert abs(1 + Lw * f) < 1e-9
    delta = (f - 1) / (0.5 + 0.5 * f)  # F = (1 + δ/2)/(1 − δ/2) inverted
    assert abs(delta) == pytest.approx(dm.disk_margin, rel=1e-9)


# --------------------------------------------------------------------------------------
# gain and phase margins of the disk
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("num", [[4.0], [25.0]])
def test_gain_phase_from_disk_balanced(num):
    den = [1.0, 2.0, 0.0] if num == [4.0] else [1.0, 10.0, 10.0, 10.0]
    dm = diskmargin(control.tf(num, den))
    a = dm.disk_margin
    gm = [(1 - a / 2) / (1 + a / 2), (1 + a / 2) / (1 - a / 2)]
    np.testing.assert_allclose(dm.gain_margin, gm, rtol=1e-12)
    pm = math.degrees(2 * math.atan(a / 2))
    np.testing.assert_allclose(dm.phase_margin, [-pm, pm], rtol=1e-12)


@pytest.mark.parametrize("sigma", [-2.0, -0.6, 0.0, 0.4, 1.5])
@pytest.mark.parametrize("alpha", [0.3, 0.9, 1.6])
def test_dm2gm_intercepts_lie_on_the_disk(alpha, sigma):
    # by inversion δ = (f − 1)/(a + b f): a finite g_min, g_max and e^{±jφ} have |δ| = α
    a, b = (1 - sigma) / 2, (1 + sigma) / 2
    gm, pm = dm2gm(alpha, sigma)
    assert gm[0] < 1 < gm[1] and pm[0] == -pm[1]
    for f in [gm[0], gm[1], np.exp(1j * math.radians(pm[1]))]:
        if f == 0 or math.isinf(abs(f)) or pm[1] == 180.0:
            continue
        assert abs((f - 1) / (a + b * f)) == pytest.approx(alpha, rel=1e-9)


def test_dm2gm_matlab_gm2dm_example():
    # MATLAB's gm2dm example: a gain variation of ±6 dB is the disk α = 0.6646 (σ = 0)
    gm, _ = dm2gm(0.6646)
    assert 20 * math.log10(gm[1]) == pytest.approx(6.0, abs=1e-3)
    assert 20 * math.log10(gm[0]) == pytest.approx(-6.0, abs=1e-3)
    assert dm2gm(2.0)[0].tolist() == [0.0, math.inf]  # α >= 2: any gain change


# --------------------------------------------------------------------------------------
# MATLAB's published examples
# --------------------------------------------------------------------------------------
def test_matlab_siso_example():
    # "Stability Analysis Using Disk Margins": L = 25/(s³ + 10s² + 10s + 10), disk-based
    # GM 4.05 dB, PM 25.8°, DM 0.46 (MATLAB's printed digits)
    dm = diskmargin(control.tf(25.0, [1.0, 10.0, 10.0, 10.0]))
    assert 20 * math.log10(dm.gain_margin[1]) == pytest.approx(4.05, rel=5e-3)
    assert dm.phase_margin[1] == pytest.approx(25.8, rel=5e-3)
    assert dm.disk_margin == pytest.approx(0.46, rel=5e-3)


def _satellite(c12: float) -> control.StateSpace:
    P = control.ss([[0.0, 10.0], [-10.0, 0.0]], np.eye(2), [[1.0, c12], [-10.0, 1.0]], 0)
    return P * control.ss([], [], [], [[1.0, -2.0], [0.0, 1.0]])


def test_matlab_mimo_spinning_satellite():
    # MATLAB's diskmargin reference page, "Disk Margins of MIMO Feedback Loop": the spinning
    # satellite at the plant output, Lo = P C. Loop-at-a-time: α = 2 at ω = ∞ for both
    # channels (GM [0, Inf], PM ±90); multiloop MM.DiskMargin 0.3754 (python-control's
    # tests quote the same figure with GM 3.3 dB, PM 21.26°)
    mm = diskmargin(_satellite(10.0))
    for loop in mm.loops:
        assert loop.disk_margin == pytest.approx(2.0, rel=1e-9)
        assert math.isinf(loop.frequency)
        assert loop.phase_margin[1] == pytest.approx(90.0, rel=1e-9)
    assert mm.disk_margin == pytest.approx(0.3754, rel=5e-3)
    assert mm.phase_margin[1] == pytest.approx(21.26, rel=5e-3)
    # the μ bounds are tight here: lower and upper bound the margin within 1e-4
    assert mm.lower_bound <= mm.upper_bound <= mm.lower_bound * (1 + 1e-4)


def test_matlab_mimo_satellite_older_release():
    # an earlier release of the same page (c = [1 8; −10 1]): MM LowerBound 0.4890,
    # UpperBound 0.4899, GM [0.6071 1.6472], PM ±27.4762
    mm = diskmargin(_satellite(8.0))
    assert 0.4890 * (1 - 5e-3) <= mm.lower_bound <= mm.upper_bound <= 0.4899 * (1 + 5e-3)
    np.testing.assert_allclose(mm.gain_margin, [0.6071, 1.6472], rtol=5e-3)


def test_mimo_against_python_control_ab13md():
    # python-control's disk_margins: on a grid, 1/μ upper bound by SLICOT AB13MD (a
    # different μ algorithm); its grid minimum is within our [lower, upper] up to the grid
    L = _satellite(10.0)
    omega = np.concatenate([[0.0], np.logspace(-3, 3, 2001)])
    ref = float(control.disk_margins(L, omega, skew=0.0)[0])
    mm = diskmargin(L)
    assert mm.lower_bound * (1 - 1e-3) <= ref <= mm.upper_bound * (1 + 1e-3)


# --------------------------------------------------------------------------------------
# MIMO
# --------------------------------------------------------------------------------------
def test_diagonal_loop_multiloop_is_min_of_loops():
    # L = diag(L1, L2): the channels do not interact, μ(diag) = max |M_ii|, so the
    # multiloop margin is the smaller loop margin, each loop its SISO margin
    L1 = control.tf([4.0], [1.0, 2.0, 0.0])
    L2 = control.tf([9.0], [1.0, 1.8, 0.0])
    L = control.append(control.ss(L1), control.ss(L2))
    mm = diskmargin(L)
    siso = [diskmargin(L1).disk_margin, diskmargin(L2).disk_margin]
    np.testing.assert_allclose([d.disk_margin for d in mm.loops], siso, rtol=1e-6)
    assert mm.lower_bound == pytest.approx(min(siso), rel=1e-6)
    assert mm.upper_bound == pytest.approx(min(siso), rel=1e-6)


def test_coupled_multiloop_below_every_loop():
    rng = np.random.default_rng(1)  # a seed whose loop is stable (1.31 < 1.98, 2.00)
    G = control.ss(-np.diag([1.0, 2.0, 3.0]), rng.standard_normal((3, 2)),
                   rng.standard_normal((2, 3)), np.zeros((2, 2)))  # fmt: skip
    L = G * control.ss([], [], [], 2.0 * np.eye(2))
    mm = diskmargin(L)
    assert mm.stable
    assert mm.lower_bound <= mm.upper_bound * (1 + 1e-9)
    assert all(mm.upper_bound <= d.disk_margin * (1 + 1e-9) for d in mm.loops)


def test_two_argument_form():
    # diskmargin(P, C): input = margins of C P, output = of P C; the simultaneous input
    # and output disks include each alone, so io <= both; its worst perturbation makes
    # I + F_o P F_i C singular
    P = control.ss([[0.0, 10.0], [-10.0, 0.0]], np.eye(2), [[1.0, 10.0], [-10.0, 1.0]], 0)
    C = control.ss([], [], [], [[1.0, -2.0], [0.0, 1.0]])
    r = diskmargin(P, C)
    assert r.output.disk_margin == pytest.approx(diskmargin(P * C).disk_margin, rel=1e-9)
    assert r.input.disk_margin == pytest.approx(diskmargin(C * P).disk_margin, rel=1e-9)
    assert r.io.upper_bound <= min(r.input.lower_bound, r.output.lower_bound)
    f = r.io.worst_perturbation
    w = r.io.worst_frequency
    Pw = P(1j * w) if math.isfinite(w) else P.D
    loop = np.eye(2) + np.diag(f[2:]) @ Pw @ np.diag(f[:2]) @ np.asarray(C.D)
    assert np.linalg.svd(loop, compute_uv=False)[-1] < 1e-6


# --------------------------------------------------------------------------------------
# worst case
# --------------------------------------------------------------------------------------
def _uncertain_loop() -> U.UncertainPlant:
    # L = k/(s² + c s + 1) · 1/s... built as a diagram: ẍ = k u − c ẋ − x, y = x, a
    # PI-like integrator closing it at 1/s is not needed: k u drives a damped oscillator
    k = U.ureal("k", 2.0, percent=40)
    c = U.ureal("c", 0.8, range=(0.5, 1.2))
    G1 = control.tf([1.0], [1.0, 0.0], inputs="a", outputs="xd")
    G2 = control.tf([1.0], [1.0, 0.0], inputs="xd", outputs="y")
    parts = [G1, G2, k.block("u", "v"), c.block("xd", "cxd"),
             U.combine("a", {"v": 1.0, "cxd": -1.0, "y": -1.0})]  # fmt: skip
    return U.assemble(parts, inputs=["u"], outputs=["y"])


@pytest.mark.slow  # 15-45 s: with -m slow, to keep CI under its 20 min
def test_wcdiskmargin_brackets_dense_sampling():
    # lower <= min over a 21 x 21 grid of the box (nominal diskmargin at each point)
    # <= upper · 1.02; the upper bound is attained at its worst parameters
    L = _uncertain_loop()
    wc = wcdiskmargin(L)
    grid = np.linspace(-1.0, 1.0, 21)
    sampled = min(diskmargin(L.close({"k": a, "c": b})).disk_margin for a in grid for b in grid)
    assert wc.lower_bound <= sampled <= wc.upper_bound * 1.02
    at_worst = diskmargin(L.close(wc.worst_normalized))
    assert at_worst.disk_margin == pytest.approx(wc.upper_bound, rel=1e-9)
    assert wc.upper_bound <= wc.nominal.disk_margin
    assert set(wc.worst_perturbation) == {"k", "c"}
    k = L.elements[0]
    assert wc.worst_perturbation["k"] == pytest.approx(k.value(wc.worst_normalized["k"]))


@pytest.mark.slow  # 15-45 s: with -m slow, to keep CI under its 20 min
def test_wcdiskmargin_interior_worst_case_closed_form():
    # L = g/(s(s + 1)) with g = k(4 − k), k ∈ [1, 3.5] (a repeated real parameter): the
    # margin 2ζ/√(1 + ζ²), ζ = 1/(2√g), falls with g, and g peaks inside the box at k = 2
    # (g = 4, ζ = 1/4): α = 0.5/√1.0625 there, not at a corner. Upper bound: the worst k
    # found to 1e-6 (the margin is flat in k there, so k itself to 1e-3); lower bound within
    # 1 % (a repeated scalar's D-G bound need not be tight)
    k = U.ureal("k", 2.5, range=(1.0, 3.5))
    G = control.tf([1.0], [1.0, 1.0, 0.0], inputs="v", outputs="y")
    parts = [G, k.block(["u", "m"], ["ku", "v"]), U.combine("m", {"u": 4.0, "ku": -1.0})]
    L = U.assemble(parts, inputs=["u"], outputs=["y"])
    wc = wcdiskmargin(L, omega=np.logspace(-1, 1, 41))
    exact = 0.5 / math.sqrt(1.0625)
    assert wc.upper_bound == pytest.approx(exact, rel=1e-6)
    assert wc.worst_perturbation["k"] == pytest.approx(2.0, abs=1e-3)
    assert exact * 0.99 <= wc.lower_bound <= exact
    assert wc.critical_frequency == pytest.approx(2.0, rel=1e-4)  # √g rad/s


def test_wcdiskmargin_mimo_diagonal_is_min_of_channels():
    # diag(k/(s(s + 1)), 9/(s(s + 1.8))), k ∈ [1, 3] in channel 0 only: the channels do not
    # interact, so the worst multiloop margin is min(channel 0 at k = 3: 2ζ/√(1 + ζ²) with
    # ζ = 1/(2√3), channel 1 nominal: ζ = 0.3)
    k = U.ureal("k", 2.0, percent=50)
    G1 = control.tf([1.0], [1.0, 1.0, 0.0], inputs="v1", outputs="y[0]")
    G2 = control.tf([9.0], [1.0, 1.8, 0.0], inputs="u[1]", outputs="y[1]")
    L = U.assemble(
        [G1, G2, k.block("u[0]", "v1")], inputs=["u[0]", "u[1]"], outputs=["y[0]", "y[1]"]
    )
    wc = wcdiskmargin(L, omega=np.logspace(-1, 1.5, 40))
    z0, z1 = 1 / (2 * math.sqrt(3)), 0.3
    exact = min(2 * z0 / math.sqrt(1 + z0**2), 2 * z1 / math.sqrt(1 + z1**2))
    assert wc.upper_bound == pytest.approx(exact, rel=1e-6)
    assert exact * (1 - 1e-4) <= wc.lower_bound <= exact
    assert wc.worst_perturbation["k"] == pytest.approx(3.0, rel=1e-9)


@pytest.mark.slow  # 16 s of CI's 20-minute budget; run with -m slow
def test_wcdiskmargin_discrete_and_skewed():
    # a ZOH-sampled k/(s(s + 1)) (dt = 0.1 s, k ∈ [1, 3]) and a skewed disk (σ = 0.5): the
    # bounds bracket the minimum over 11 samples of k (the margin falls with k, so the
    # minimum is the sample k = 3)
    k = U.ureal("k", 2.0, percent=50)
    G0 = control.ss(control.c2d(control.tf([1.0], [1.0, 1.0, 0.0]), 0.1, "zoh"))
    Gd = control.ss(G0.A, G0.B, G0.C, G0.D, 0.1, inputs="v", outputs="y")
    P = U.assemble([Gd, k.block("u", "v")], inputs=["u"], outputs=["y"]).P
    # uncertain.assemble builds a continuous P from discrete parts: put the period back
    P = control.ss(P.A, P.B, P.C, P.D, 0.1, inputs=P.input_labels, outputs=P.output_labels)
    L = U.UncertainPlant(P, np.array([[-1, 0]]), (k,), ((1, 1),))
    for sigma in (0.0, 0.5):
        wc = wcdiskmargin(L, sigma=sigma)
        grid = np.linspace(-1.0, 1.0, 11)
        sampled = min(diskmargin(G0 * k.value(float(a)), sigma=sigma).disk_margin for a in grid)
        assert wc.lower_bound <= sampled <= wc.upper_bound * 1.02
        assert wc.worst_perturbation["k"] == pytest.approx(3.0, rel=1e-9)


def test_wcdiskmargin_plant_and_controller():
    # (P, C) with SISO P: the loops C P and P C are the same transfer, so the input and
    # output worst cases agree
    k = U.ureal("k", 2.0, percent=50)
    G = control.tf([1.0], [1.0, 1.0, 0.0], inputs="v", outputs="y")
    P = U.assemble([G, k.block("u", "v")], inputs=["u"], outputs=["y"])
    r = wcdiskmargin((P, control.tf([2.0, 1.0], [1.0, 4.0])), omega=np.logspace(-2, 2, 80))
    assert r.input.upper_bound == pytest.approx(r.output.upper_bound, rel=1e-6)
    assert r.input.lower_bound <= r.input.upper_bound * (1 + 1e-6)


def test_wcdiskmargin_refuses_complex_and_bad_types():
    e = U.ucomplex("e", 1.0, radius=0.2)
    G = control.tf([1.0], [1.0, 1.0], inputs="v", outputs="y")
    L = U.assemble([G, e.block("u", "v")], inputs=["u"], outputs=["y"])
    with pytest.raises(ValueError, match="'e' is complex"):
        wcdiskmargin(L)
    with pytest.raises(TypeError, match="L is TransferFunction"):
        wcdiskmargin(G)
    k = U.ureal("k", 2.0, percent=50)
    Lk = U.assemble([G, k.block("u", "v")], inputs=["u"], outputs=["y"])
    with pytest.raises(ValueError, match="kind = 'both'"):
        wcdiskmargin(Lk, "both")  # type: ignore[call-overload]
    with pytest.raises(ValueError, match="kind = 'siso' with a \\(P, C\\) pair"):
        wcdiskmargin((Lk, control.tf([1.0], [1.0])), "siso")  # type: ignore[call-overload]


# worst case over dynamic uncertainty (ultidyn), alone and mixed with ureal parameters.
# Reference: with ‖Δ‖∞ ≤ 1 every complex value e^{jθ} at one frequency is reached by a
# first-order all-pass of H∞ norm 1, and by the maximum modulus principle the disk
# channel's worst |M| over |Δ(jω)| ≤ 1 lies on |Δ(jω)| = 1; so the exact worst-case
# margin is min over (ω, k, θ) of 1 / |1/(1 + L) − 1/2| (σ = 0), brute-forced on a grid
# (which can only overestimate it, by the grid's quadratic error at a smooth minimum).
def _mixed_loop(k_percent: float = 50.0) -> U.UncertainPlant:
    # L = k (1 + 0.2 Δ)/(s(s + 1)), k = 2 ± 50 %, ‖Δ‖∞ ≤ 1
    k = U.ureal("k", 2.0, percent=k_percent)
    d = U.ultidyn("d", (1, 1), bound=0.2)
    G = control.tf([1.0], [1.0, 1.0, 0.0], inputs="v", outputs="y")
    parts = [G, k.block("u", "ku"), d.block("ku", "dk"), U.combine("v", {"ku": 1.0, "dk": 1.0})]
    return U.assemble(parts, inputs=["u"], outputs=["y"])


def _boundary_min(gains: np.ndarray, bound: float, w: np.ndarray) -> float:
    """min over (gain, ω, θ) of 1/|1/(1 + L) − 1/2|, L = g (1 + bound e^{jθ})/(jω(jω + 1))."""
    th = np.exp(1j * np.linspace(-np.pi, np.pi, 721))
    best = math.inf
    for g in gains:
        L = (g / (1j * w * (1j * w + 1)))[:, None] * (1 + bound * th[None, :])
        best = min(best, float(1.0 / np.abs(1 / (1 + L) - 0.5).max()))
    return best


def test_wcdiskmargin_mixed_ureal_ultidyn_against_boundary_search_and_usample():
    from extender.uncertain_ops import usample, usubs

    L = _mixed_loop()
    om = np.logspace(-1, 1, 41)
    wc = wcdiskmargin(L, omega=om)
    exact = _boundary_min(np.linspace(1.0, 3.0, 81), 0.2, np.linspace(0.5, 5.0, 3001))
    # bounds: certified lower ≤ the reference; the attained upper equal to it within the
    # reference grid's error (1e-4 relative); the bracket within 1 %
    assert wc.lower_bound <= exact <= wc.upper_bound * (1 + 1e-4)
    assert wc.upper_bound == pytest.approx(exact, rel=1e-4)
    assert wc.lower_bound >= 0.99 * wc.upper_bound
    # the worst perturbation is substitutable: a real k and a stable Δ(s) within its
    # bound, and the loop it gives has exactly the upper bound as its disk margin, which
    # is the lower bound to within the bracket
    worst = wc.worst_perturbation
    assert isinstance(worst["d"], control.StateSpace)
    assert control.linfnorm(worst["d"])[0] <= 0.2 * (1 + 1e-9)
    assert 1.0 <= worst["k"] <= 3.0
    Lw = usubs(L, worst)
    assert diskmargin(Lw).disk_margin == pytest.approx(wc.upper_bound, rel=1e-9)
    assert diskmargin(Lw).disk_margin == pytest.approx(wc.lower_bound, rel=1e-2)
    # sampling (usample on the ball's boundary, issue 24's criterion as stated): nothing
    # below the certified lower bound, and the best of 200 samples within 2 % of the upper
    # (measured: 1.0002 × upper; the default random draws reach only 1.2955 ×)
    samples, _ = usample(L, 200, seed=3, method="boundary", wmin=0.1, wmax=10.0)
    sampled = min(diskmargin(s, omega=om).disk_margin for s in samples)
    assert wc.lower_bound <= sampled <= 1.02 * wc.upper_bound


def test_wcdiskmargin_ultidyn_loop_at_a_time_and_multiloop():
    # diag(2 (1 + 0.2 Δ)/(s(s + 1)), 1/(s(s + 1.8))): the channels do not interact, so
    # channel 0's loop-at-a-time worst case is the SISO boundary search, channel 1's is
    # its nominal margin 2ζ/√(1 + ζ²) with ζ = 0.9, and the multiloop worst case is the
    # smaller of the two (channel 0's)
    d = U.ultidyn("d", (1, 1), bound=0.2)
    G1 = control.tf([2.0], [1.0, 1.0, 0.0], inputs="v", outputs="y[0]")
    G2 = control.tf([1.0], [1.0, 1.8, 0.0], inputs="u[1]", outputs="y[1]")
    parts = [G1, G2, d.block("u[0]", "du"), U.combine("v", {"u[0]": 1.0, "du": 1.0})]
    L = U.assemble(parts, inputs=["u[0]", "u[1]"], outputs=["y[0]", "y[1]"])
    om = np.logspace(-1, 1.5, 40)
    ch0 = _boundary_min(np.array([2.0]), 0.2, np.linspace(0.3, 5.0, 4001))
    ch1 = 2 * 0.9 / math.sqrt(1 + 0.81)
    loops = wcdiskmargin(L, "siso", omega=om)
    assert len(loops) == 2
    assert loops[0].lower_bound <= ch0 <= loops[0].upper_bound * (1 + 1e-4)
    assert loops[0].lower_bound >= 0.99 * ch0
    assert loops[1].upper_bound == pytest.approx(ch1, rel=1e-6)
    assert ch1 * (1 - 1e-4) <= loops[1].lower_bound <= ch1
    mm = wcdiskmargin(L, omega=om)
    assert mm.lower_bound <= ch0 <= mm.upper_bound * (1 + 1e-4)
    assert mm.lower_bound >= 0.99 * ch0
    # sampling on the boundary: lower ≤ sampled minimum ≤ 1.02 × upper, loop 0 and the
    # multiloop. The channels do not interact, so each sample's loop 0 margin is the SISO
    # margin of its (0, 0) entry and its multiloop margin the smaller of its two entries'
    # (μ of a diagonal M with diagonal Δ is max |M_ii|): checked against diskmargin of
    # the whole 2×2 loop on the best sample (1e-6: the refined peaks' accuracy)
    from extender.uncertain_ops import usample

    def entry(s: control.StateSpace, i: int) -> control.StateSpace:
        # the (i, i) entry without the other channel's (uncontrollable, unobservable) modes
        return control.minreal(s[i, i], verbose=False)

    samples, _ = usample(L, 200, seed=3, method="boundary", wmin=0.1, wmax=10.0)
    dm0 = [diskmargin(entry(s, 0), omega=om).disk_margin for s in samples]
    dm1 = [diskmargin(entry(s, 1), omega=om).disk_margin for s in samples]
    multi = np.minimum(dm0, dm1)
    assert loops[0].lower_bound <= min(dm0) <= 1.02 * loops[0].upper_bound
    assert mm.lower_bound <= multi.min() <= 1.02 * mm.upper_bound
    best = diskmargin(samples[int(np.argmin(dm0))], omega=om)
    assert best.loops[0].disk_margin == pytest.approx(min(dm0), rel=1e-6)
    assert best.upper_bound == pytest.approx(multi.min(), rel=1e-6)


def _full_block_loop() -> U.UncertainPlant:
    # a coupled 2×2 loop with a full 2×2 input uncertainty, L = G (I + 0.3 Δ)
    d = U.ultidyn("D", (2, 2), bound=0.3)
    G = control.ss(control.tf([[[2.0], [0.5]], [[0.4], [3.0]]],
                              [[[1.0, 1.0], [1.0, 2.0]], [[1.0, 1.5], [1.0, 3.0]]]))  # fmt: skip
    G = control.ss(G.A, G.B, G.C, G.D, inputs=["v[0]", "v[1]"], outputs=["y[0]", "y[1]"])
    parts = [G, d.block(["u[0]", "u[1]"], ["p[0]", "p[1]"]),
             U.combine("v[0]", {"u[0]": 1.0, "p[0]": 1.0}),
             U.combine("v[1]", {"u[1]": 1.0, "p[1]": 1.0})]  # fmt: skip
    return U.assemble(parts, inputs=["u[0]", "u[1]"], outputs=["y[0]", "y[1]"])


def test_wcdiskmargin_full_dynamic_block_mimo():
    # L = G (I + 0.3 Δ), Δ full 2×2: no closed form; the checks are the definitions:
    # lower ≤ upper, the substituted loop's multiloop margin (its attained μ-lower-bound
    # figure) is the upper bound, and no dynamic sample's attained margin lies below the
    # certified lower bound (issue 24's 2 % bracket on this case: the slow test below)
    from extender.uncertain_ops import usample, usubs

    L = _full_block_loop()
    om = np.logspace(-1, 1.5, 30)
    wc = wcdiskmargin(L, omega=om)
    assert 0 < wc.lower_bound <= wc.upper_bound <= wc.nominal.upper_bound
    Lw = usubs(L, wc.worst_perturbation)
    assert control.linfnorm(control.ss(wc.worst_perturbation["D"]))[0] <= 0.3 * (1 + 1e-9)
    assert diskmargin(Lw, omega=om).upper_bound == pytest.approx(wc.upper_bound, rel=1e-9)
    samples, _ = usample(L, 6, seed=5, state_dimension=1, wmax=10.0)
    assert wc.lower_bound <= min(diskmargin(s, omega=om).upper_bound for s in samples)


@pytest.mark.parametrize("method", ["random", "boundary"])
def test_usample_never_below_the_certified_lower_bound_over_seeds(method):
    # a seed sweep: 8 seeds × 25 samples of L = 2 (1 + 0.2 Δ)/(s(s + 1)) (‖Δ‖∞ ≤ 1, a
    # unit ultidyn scaled by 0.2), each sample's margin at least wcdiskmargin's certified
    # lower bound (no tolerance: the bound is a guarantee over the whole set, and every
    # sample is in it)
    from extender.uncertain_ops import usample

    d = U.ultidyn("d", (1, 1), bound=0.2)
    G = control.tf([2.0], [1.0, 1.0, 0.0], inputs="v", outputs="y")
    L = U.assemble([G, d.block("u", "du"), U.combine("v", {"u": 1.0, "du": 1.0})],
                   inputs=["u"], outputs=["y"])  # fmt: skip
    om = np.logspace(-1, 1, 41)
    lower = wcdiskmargin(L, omega=om).lower_bound
    kw = {"state_dimension": 1} if method == "random" else {"method": "boundary", "wmin": 0.1}
    for seed in range(8):
        samples, _ = usample(L, 25, seed=seed, wmax=10.0, **kw)
        assert min(diskmargin(s, omega=om).disk_margin for s in samples) >= lower


@pytest.mark.slow  # 200 multiloop (μ) disk margins of 2×2 loops: 231 s CPU (10.5 min wall, loaded)
def test_wcdiskmargin_full_dynamic_block_mimo_brackets_boundary_samples():
    # issue 24's criterion on the full-block case: lower ≤ min over 200 boundary samples
    # of each sample's multiloop margin (its attained upper bound, ≥ its true margin) ≤
    # 1.02 × upper (measured: 1.0177 × upper with seed 5, 1.0181 × with seed 6; the
    # default random draws: 1.0652 ×; 100 boundary samples reach only 1.029-1.030 ×)
    from extender.uncertain_ops import usample

    L = _full_block_loop()
    om = np.logspace(-1, 1.5, 30)
    wc = wcdiskmargin(L, omega=om)
    samples, _ = usample(L, 200, seed=5, method="boundary", wmin=0.1, wmax=10.0)
    sampled = min(diskmargin(s, omega=om).upper_bound for s in samples)
    assert wc.lower_bound <= sampled <= 1.02 * wc.upper_bound


def test_wcdiskmargin_nominally_unstable_is_zero():
    k = U.ureal("k", 2.0, percent=10)
    G = control.tf([1.0], [1.0, -5.0], inputs="v", outputs="y")  # 1/(s − 5), k ≈ 2: unstable
    L = U.assemble([G, k.block("u", "v")], inputs=["u"], outputs=["y"])
    wc = wcdiskmargin(L)
    assert not wc.stable and wc.lower_bound == wc.upper_bound == 0.0


# --------------------------------------------------------------------------------------
# bad input, unstable loops
# --------------------------------------------------------------------------------------
def test_unstable_closed_loop_reports_zero_as_matlab():
    dm = diskmargin(control.tf([1.0], [1.0, -2.0]))  # closed-loop pole at +1
    assert (dm.disk_margin, dm.stable) == (0.0, False)
    assert dm.gain_margin.tolist() == [1.0, 1.0] and dm.phase_margin.tolist() == [0.0, 0.0]
    assert math.isnan(dm.frequency)
    # MIMO: the multiloop and every loop-at-a-time margin are 0
    mm = diskmargin(control.ss(np.eye(2), np.eye(2), 0.5 * np.eye(2), np.zeros((2, 2))))
    assert isinstance(mm, DiskMargin) and mm.disk_margin == 0.0 and not mm.stable
    assert [d.disk_margin for d in mm.loops] == [0.0, 0.0]


def test_ill_posed_loop_is_unstable():
    # I + L(∞) singular: feedback(L, I) has no realisation; margin 0
    dm = diskmargin(control.tf([-1.0, 0.0], [1.0, 1.0]))
    assert (dm.disk_margin, dm.stable) == (0.0, False)


def test_bad_input_errors():
    with pytest.raises(ValueError, match="L has 1 outputs and 2 inputs"):
        diskmargin(control.ss([[-1.0]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]]))
    with pytest.raises(TypeError, match="sigma = 'a'"):
        diskmargin(control.tf([1.0], [1.0, 1.0]), sigma="a")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sigma = nan"):
        diskmargin(control.tf([1.0], [1.0, 1.0]), sigma=float("nan"))
    with pytest.raises(ValueError, match="omega has 2 entries"):
        diskmargin(control.tf([1.0], [1.0, 1.0]), omega=[-1.0, 1.0])
    Ld = control.c2d(control.tf([1.0], [1.0, 1.0]), 0.1)
    with pytest.raises(ValueError, match="beyond the Nyquist frequency"):
        diskmargin(Ld, omega=[1.0, 100.0])
    with pytest.raises(TypeError, match="L is str"):
        diskmargin("L")
    with pytest.raises(ValueError, match="alpha = -1"):
        dm2gm(-1.0)


# --------------------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------------------
def test_plot_writes_png(tmp_path):
    path = tmp_path / "dm.png"
    diskmargin(_satellite(10.0)).plot(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_margins_module_imports_matplotlib_lazily():
    src = Path(__file__).parents[1] / "python" / "extender" / "robust" / "margins.py"
    tree = ast.parse(src.read_text(encoding="utf-8"))
    top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    names = [a.name for n in top for a in n.names] + [
        n.module or "" for n in top if isinstance(n, ast.ImportFrom)
    ]
    assert not any("matplotlib" in x for x in names)
