"""D-scale fitting: recover known rational D(jω), including data spanning many decades."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from extender.robust.dfit import _refine_batch, fit_dscale, fit_dscales
from extender.robust.dgfit import PhaseFit, fit_phase, min_norm_dg, psi_plant, real_channels
from extender.robust.mu import freqresp, mu_sweep, mussv

W = np.logspace(-2, 5, 150)


def _mag(gain, zeros, poles, w=W):
    s = 1j * w
    return np.abs(
        gain * np.prod([s + z for z in zeros], axis=0) / np.prod([s + p for p in poles], axis=0)
    )


def _resp(sys, w):
    return np.array([complex(np.asarray(sys(1j * wk)).ravel()[0]) for wk in w])


@pytest.fixture(params=["trf", "batch"])
def method(request):
    """Both refinements of fit_dscale must pass the recovery tests below."""
    return request.param


def test_recovers_fourteen_decade_dscale(method):
    """|D| spans ~14 decades on [0.01, 1e5] rad/s (the extender's real-channel D-scales
    spanned ~12, where naive fits missed by 50-90 %). Corners 0.02, 0.3, 5 / 2e3, 3e4, 2e5:
    the fit must find order 3 and the corners to 1e-4 relative (noise-free data)."""
    d = _mag(1e-3, [0.02, 0.3, 5.0], [2e3, 3e4, 2e5])
    assert np.log10(d.max() / d.min()) > 12
    fit = fit_dscale(W, d, tol=1e-3, method=method)
    assert fit.order == 3 and fit.converged
    np.testing.assert_allclose(np.sort(-fit.zeros), [0.02, 0.3, 5.0], rtol=1e-4)
    np.testing.assert_allclose(np.sort(-fit.poles), [2e3, 3e4, 2e5], rtol=1e-4)
    # the factored fit reproduces the data to 1e-6 relative; any state-space realisation
    # is accurate only to ~eps * max|D| absolute, so it is checked against max|D|
    np.testing.assert_allclose(fit(W), d, rtol=1e-6)
    assert np.max(np.abs(np.abs(_resp(fit.D, W)) - d)) < 1e-10 * d.max()
    assert np.max(np.abs(np.abs(_resp(fit.Dinv, W)) - 1 / d)) < 1e-10 * (1 / d).max()
    for sys in (fit.D, fit.Dinv):
        assert np.all(np.linalg.eigvals(sys.A).real < 0)


def test_close_corners_and_lowest_order(method):
    """Corners 300 and 400 rad/s nearly cancel; still order 3, and order 0 for a constant."""
    d = _mag(1e-3, [0.05, 2.0, 300.0], [400.0, 5e3, 2e4])
    fit = fit_dscale(W, d, tol=1e-3, method=method)
    assert fit.order == 3 and fit.max_error < 1e-3
    const = fit_dscale(W, np.full(W.size, 7.0), method=method)
    assert const.order == 0 and abs(const.gain - 7.0) < 1e-12


def test_noisy_data_within_tolerance(method):
    """1 % log-normal noise on a 2nd-order D: the fit stays within 5 % of the data (the
    noise alone is <= 4 %), is stable and minimum phase, and its order is <= 2 + 1."""
    rng = np.random.default_rng(3)
    d0 = _mag(50.0, [1.0, 20.0], [0.1, 800.0])
    d = d0 * np.exp(0.01 * rng.standard_normal(W.size))
    fit = fit_dscale(W, d, tol=0.05, method=method)
    assert fit.converged and fit.order <= 3
    assert np.max(np.abs(np.log(np.abs(_resp(fit.D, W)) / d0))) < 0.03
    # D * Dinv = 1 (span of 4 decades: realisations accurate to 1e-8 relative)
    np.testing.assert_allclose(_resp(fit.D * fit.Dinv, W), 1.0, rtol=1e-8)


def test_weights_ignore_unweighted_points(method):
    """Points with weight 0 may be off; the weighted ones are fitted."""
    d = _mag(1.0, [1.0], [100.0])
    bad = d.copy()
    bad[:10] *= 50.0  # outliers at the lowest frequencies
    wts = np.ones(W.size)
    wts[:10] = 0.0
    fit = fit_dscale(W, bad, weights=wts, tol=1e-3, method=method)
    assert fit.order == 1
    np.testing.assert_allclose(np.abs(_resp(fit.D, W[10:])), d[10:], rtol=2e-3)


@settings(max_examples=15, deadline=None)
@given(z=st.floats(-1.5, 4.0), gap=st.floats(0.3, 2.0), sign=st.sampled_from([-1, 1]),
       logk=st.floats(-4, 4))  # fmt: skip
def test_random_first_order_recovered(z, gap, sign, logk):
    """Random first-order lead or lag D: fitted at order 1 within 1 %."""
    d = _mag(10.0**logk, [10.0**z], [10.0 ** (z + sign * gap)])
    for method in ("trf", "batch"):
        fit = fit_dscale(W, d, tol=0.01, max_order=4, method=method)
        assert fit.converged and fit.order == 1, method


def test_init_refits_at_its_order_under_new_weights(method):
    """init= re-fits from a given fit at its order: with the exact order-2 fit of noise-free
    data as the start it stays at the same corners (to 1e-6 relative), and with a
    perturbed order-2 start (corners 30 % off) one local refinement recovers them to
    1e-4, under weights it was not fitted with (order fixed, no search)."""
    zeros, poles = [0.05, 40.0], [3.0, 2e3]
    d = _mag(0.7, zeros, poles)
    exact = fit_dscale(W, d, tol=1e-4, method=method)
    assert exact.order == 2
    wts = 1.0 + np.linspace(0, 5, W.size)
    again = fit_dscale(W, d, weights=wts, tol=1e-4, init=exact, method=method)
    assert again.order == 2
    np.testing.assert_allclose(np.sort(-again.zeros), zeros, rtol=1e-6)
    off = fit_dscale(W, _mag(0.5, [0.065, 28.0], [3.9, 1.4e3]), tol=1e-4, method=method)
    assert off.order == 2
    rec = fit_dscale(W, d, weights=wts, tol=1e-4, init=off, method=method)
    np.testing.assert_allclose(np.sort(-rec.zeros), zeros, rtol=1e-4)
    np.testing.assert_allclose(np.sort(-rec.poles), poles, rtol=1e-4)
    assert rec.converged


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((W, -np.ones(W.size)), {}, r"mag\[0\]"),
        ((W, np.ones(3)), {}, "mag has 3"),
        ((-W, np.ones(W.size)), {}, "omega"),
        ((W, np.ones(W.size)), {"max_order": -1}, "max_order"),
        ((W, np.ones(W.size)), {"tol": 0.0}, "tol"),
        ((W, np.ones(W.size)), {"weights": np.zeros(W.size)}, "weights"),
        ((W, np.ones(W.size)), {"method": "lm"}, "method = 'lm'"),
    ],
)
def test_errors(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit_dscale(*args, **kwargs)


def _noisy(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [
        _mag(3e-2, [0.04, 9.0], [2.0, 4e3]) * np.exp(0.1 * rng.standard_normal(W.size)),
        _mag(1.0, [30.0], [0.3]),
        _mag(2.0, [1.0, 100.0], [10.0, 1e3]) * np.exp(0.05 * rng.standard_normal(W.size)),
    ]


def test_fit_dscales_is_fit_dscale_per_data_set():
    """fit_dscales fits several data sets in one batch per order (D-K's D-step): the
    result is bit-identical to fitting each alone (each row's arithmetic does not depend
    on the rest of the batch), with per-set weights and per-set init (a refit from init
    next to a full search)."""
    data = _noisy(3)
    wts = [None, 1.0 + np.linspace(0, 3, W.size), None]
    many = fit_dscales(W, data, weights=wts, tol=1e-3)
    for d, wt, got in zip(data, wts, many, strict=True):
        one = fit_dscale(W, d, weights=wt, tol=1e-3)
        assert (got.order, got.gain, got.max_error) == (one.order, one.gain, one.max_error)
        assert np.array_equal(got.zeros, one.zeros) and np.array_equal(got.poles, one.poles)
    again = fit_dscales(W, data, tol=1e-3, init=[many[0], None, many[2]])
    for i, ini in ((0, many[0]), (2, many[2])):
        one = fit_dscale(W, data[i], tol=1e-3, init=ini)
        assert again[i].order == ini.order and again[i].gain == one.gain
    assert again[1].gain == fit_dscale(W, data[1], tol=1e-3).gain


def test_fit_dscales_errors_name_the_data_set():
    with pytest.raises(ValueError, match=r"mags\[1\]: mag\[0\] = -1.0"):
        fit_dscales(W, [np.ones(W.size), np.r_[-1.0, np.ones(W.size - 1)]])
    with pytest.raises(ValueError, match="one per magnitude"):
        fit_dscales(W, [np.ones(W.size)] * 2, weights=[None])
    assert fit_dscales(W, []) == []


def test_batch_refinement_without_the_separable_form():
    """The batch refinement evaluates e^{2(u − t)} as e^{2u} e^{−2t} (one product per
    corner, one logarithm per frequency) unless that could overflow; the per-element,
    overflow-free form must give the same fit from the same starts (1e-8 relative in the
    parameters: both converge to the same minimiser of noise-free data)."""
    zeros, poles = [0.05, 40.0], [3.0, 2e3]
    u, y = np.log(W), np.log(_mag(0.7, zeros, poles))
    start = np.array([[0.0, np.log(0.08), np.log(30.0), np.log(2.0), np.log(3e3)],
                      [0.5, np.log(0.02), np.log(60.0), np.log(5.0), np.log(1e3)]])  # fmt: skip
    lo, hi = u.min() - 2.3, u.max() + 2.3
    sw = np.ones(W.size)
    out = {d: _refine_batch(start.copy(), u, y, sw, 2, lo, hi, max_iter=400, ftol=1e-14,
                            xtol=1e-12, direct=d) for d in (True, False)}  # fmt: skip
    np.testing.assert_allclose(out[True], out[False], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(np.sort(np.exp(out[True][0, 1:3])), zeros, rtol=1e-6)


_FIT_IN_A_FRESH_PROCESS = """
import sys
import numpy as np
ballast = [bytearray(int(sys.argv[2])) for _ in range(50)]  # a different heap layout
from extender.robust.dfit import fit_dscale
w = np.logspace(-2, 5, 200)
rng = np.random.default_rng(7)
s = 1j * w
d = np.abs(3e-2 * (s + 0.04) * (s + 9) / ((s + 2) * (s + 4e3)))
d = d * np.exp(0.2 * rng.standard_normal(w.size))
f = fit_dscale(w, d, method=sys.argv[1], tol=1e-3)
print(repr((f.gain, f.zeros.tolist(), f.poles.tolist(), f.max_error)))
"""


@pytest.mark.parametrize("method", ["trf", "batch"])
def test_the_same_fit_in_every_process(method):
    """The same data gives bit-identical fits in processes with different heap layouts
    and hash seeds. scipy's Levenberg-Marquardt (MINPACK, ``least_squares(method="lm")``)
    did not (measured with scipy 1.17: the same x0 and the same residuals and Jacobians
    led to a different minimiser), and D-K turns such last digits into a different μ.
    Noisy data (20 %) at tol 1e-3 makes every order's search run to the end."""
    import os
    import subprocess
    import sys

    outs = set()
    for ballast, seed in ((1, "0"), (3_000_017, "1"), (40_000, "12345")):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        run = subprocess.run(
            [sys.executable, "-c", _FIT_IN_A_FRESH_PROCESS, method, str(ballast)],
            capture_output=True, text=True, env=env, check=True, timeout=120,
        )  # fmt: skip
        outs.add(run.stdout)
    assert len(outs) == 1, outs


# --------------------------------------------------------------------------------------
# D-G-K G-scales (robust.dgfit)
# --------------------------------------------------------------------------------------
def _m_with_phase(theta: float) -> PhaseFit:
    """A one-pair m(s) = (s + z)/(s + p) whose phase at ω = 1 rad/s is exactly θ."""
    a = (np.pi / 2 - abs(theta)) / 2
    big, small = a + abs(theta), a
    z, p = (
        (1 / np.tan(big), 1 / np.tan(small)) if theta > 0 else (1 / np.tan(small), 1 / np.tan(big))
    )
    return PhaseFit(np.array([z]), np.array([p]), 0.0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_psi_plant_carries_the_mixed_certificate(seed):
    """Per frequency, the mixed bound's (D, Ĝ) at level β = the bound is an exact complex
    D bound of the Ψ-transformed loop (dgfit docstring): with m_i's phase at ω = 1 set to
    atan(ĝ_i/β), the complex mussv bound of psi_plant's loop (a static M as P11) must be
    1 to 1e-3 (the mussv tolerances), and with the opposite phase it must exceed 1 by
    > 1e-3 (so the test can fail). Independent reference: mussv's own mixed certificate."""
    rng = np.random.default_rng(seed)
    blk = [[-1, 0], [-1, 0], [1, 0], [2, 1]]
    M = rng.standard_normal((4, 5)) + 1j * rng.standard_normal((4, 5))
    nz, nw = 4, 5
    # a plant whose P11(j) = M: Re M − Im M (1 − s)/(1 + s), since (1 − j)/(1 + j) = −j;
    # (1 − s)/(1 + s) = −1 + 2/(s + 1); plus one measurement y = u-free noise channel
    A = -np.eye(nw)
    B = np.hstack([np.eye(nw), np.zeros((nw, 1))])
    C = np.vstack([-2 * M.imag, np.zeros((1, nw))])
    D = np.zeros((nz + 1, nw + 1))
    D[:nz, :nw] = M.real + M.imag
    D[nz, nw] = 1.0
    P = control.ss(A, B, C, D)
    np.testing.assert_allclose(freqresp(P, np.array([1.0]))[0][:nz, :nw], M, atol=1e-12)
    b = mussv(M, blk)
    beta = b.upper
    ch = real_channels(blk)
    for sign, expect_one in ((1.0, True), (-1.0, False)):
        ms = [_m_with_phase(np.arctan(sign * b.scalings.g[i] / beta)) for i, _, _ in ch]
        Pp = psi_plant(P, blk, 1, ms, beta)
        Mp = freqresp(Pp, np.array([1.0]))[0][:nz, :nw]
        up = mussv(Mp, [[1, 0], [1, 0], [1, 0], [2, 1]]).upper
        if expect_one:
            assert abs(up - 1.0) < 1e-3
        else:
            assert up > 1.0 + 1e-3


def test_fit_phase_recovers_a_known_pair():
    """The phase of (s + 0.2)/(s + 30) on [0.01, 1e3] rad/s (a lag-free lead of up to
    1.3 rad): the fit must return the corners to 1e-4 relative (noise-free data)."""
    w = np.logspace(-2, 3, 100)
    th = np.angle((1j * w + 0.2) / (1j * w + 30.0))
    f = fit_phase(w, th, max_pairs=1)
    np.testing.assert_allclose([f.zeros[0], f.poles[0]], [0.2, 30.0], rtol=1e-4)
    assert f.max_error < 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_min_norm_dg_scalings_certify_beta(seed):
    """Every (D, Ĝ) min_norm_dg returns must satisfy the mixed-bound certificate it claims
    (independent check, the Fan-Tits-Doyle condition in scaled form):
    λ_max(M̃ᴴM̃ + j(ĜM̃ − M̃ᴴĜ)) <= β² with M̃ = D_z M D_w⁻¹, to 1e-5 relative (Clarabel's
    tolerance), and Ĝ = 0 on the complex blocks, at β 1 % above the sweep's peak."""
    blk = [[-1, 0], [-1, 0], [1, 0], [2, 1]]
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((6, 6))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(6)  # stable, margin from jω
    sys = control.ss(
        A, rng.standard_normal((6, 5)), rng.standard_normal((4, 6)), rng.standard_normal((4, 5))
    )
    om = np.logspace(-1, 1, 8)
    sw = mu_sweep(sys, blk, om)
    M = freqresp(sys, om)
    beta = 1.01 * sw.peak_upper
    d, g, ok = min_norm_dg(M, sw, blk, beta)
    assert ok.all()
    assert np.all(g[:, 2:] == 0)
    for k in range(om.size):
        dz = d[k, [0, 1, 2, 3]]
        dw = d[k, [0, 1, 2, 3, 3]]
        Mt = dz[:, None] * M[k] / dw[None, :]
        G = np.zeros((5, 4))
        G[0, 0], G[1, 1] = g[k, 0], g[k, 1]
        GM = G @ Mt
        H = Mt.conj().T @ Mt + 1j * (GM - GM.conj().T)
        assert np.linalg.eigvalsh(H)[-1] <= beta**2 * (1 + 1e-5)
