"""SB10YD D-scale fits (extender.robust.dfit_slicot) against closed forms, their checks,
their round trip through a D-K checkpoint, and D-K's rule for skipping the real-corner
rounds after them (dk_dstep.SLICOT_SKIP_RTOL)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_dk import BLK, OMEGA, _small_plant

from extender.robust import dk_dstep, fit_dscale, fit_dscale_sb10yd
from extender.robust.dfit import _cascade
from extender.robust.dfit_slicot import realise_roots
from extender.robust.dk_checkpoint import CheckpointError, fit_json

W = np.logspace(-1, 3, 80)


def _resonant() -> np.ndarray:
    """|D| of 2 (s + 1)(s + 3)/(s² + 18 s + 900): a ζ = 0.3 pair at 30 rad/s."""
    s = 1j * W
    return np.abs(2 * (s + 1) * (s + 3) / (s**2 + 18 * s + 900))


def test_resonant_dscale_recovered():
    """An exactly order-2 |D| with a complex pole pair: SB10YD finds its roots (poles
    within 1 % of −9 ± 28.62j: its least-squares fit of the 80 points is 0.35 % off in
    magnitude, so 1 % leaves a margin and still fails a wrong root), where the real-corner
    fit of order 2 is off by > 100 % and even of order 4 by > 50 % (the reason D-K offers
    both fits)."""
    d = _resonant()
    fit = fit_dscale_sb10yd(W, d, 2)
    assert fit is not None
    assert fit.order == 2 and fit.max_error < 0.01 and fit.converged
    exact = np.roots([1, 18, 900])
    assert np.allclose(np.sort_complex(fit.poles), np.sort_complex(exact), rtol=1e-2)
    assert np.allclose(np.sort(fit.zeros.real), [-3.0, -1.0], rtol=1e-2)
    # the model's own magnitude (DScaleFit.__call__) and the realisation agree
    resp = np.abs(np.asarray(fit.D(1j * W), complex))
    assert np.allclose(fit(W), resp, rtol=1e-10)
    inv = np.abs(np.asarray(fit.Dinv(1j * W), complex))
    assert np.allclose(resp * inv, 1.0, rtol=1e-10)
    assert np.all(np.linalg.eigvals(fit.D.A).real < 0)
    assert np.all(np.linalg.eigvals(fit.Dinv.A).real < 0)
    assert fit_dscale(W, d, max_order=2, tol=1e-6).max_error > 1.0
    assert fit_dscale(W, d, max_order=4, tol=1e-6).max_error > 0.5


def test_real_roots_realised_as_fit_dscale_does():
    """Real roots: the first-order sections of dfit, to the bit (a checkpoint's real-corner
    fits are rebuilt by realise_roots)."""
    z, p = np.array([-1.0, -20.0]), np.array([-3.0, -400.0])
    a = realise_roots(1.5, z, p)
    b = _cascade(1.5, np.sort(-z), np.sort(-p))
    for m in "ABCD":
        assert np.array_equal(getattr(a, m), getattr(b, m))


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((W, _resonant(), 0), "order is 0"),
        ((W, _resonant(), True), "order is True"),
        ((W[::-1], _resonant(), 2), "omega: expected increasing"),
        ((W, -_resonant(), 2), r"mag\[0\]"),
    ],
)
def test_errors(args, match):
    with pytest.raises(ValueError, match=match):
        fit_dscale_sb10yd(*args)


def test_complex_fit_round_trips_through_a_checkpoint(tmp_path):
    """A D-K checkpoint holding an SB10YD fit (complex roots as [re, im] pairs) resumes;
    one without a root's conjugate is refused, naming the field."""
    from test_dk import BLK, OMEGA, _small_plant

    from extender.robust.dk import musyn

    kw = {"dscale_order": 3, "omega": OMEGA, "progress": False, "stop_tol": 0.0}
    P = _small_plant()
    ck = tmp_path / "ck.json"
    musyn(P, BLK, 1, 1, iterations=1, checkpoint=ck, **kw)
    state = json.loads(ck.read_text())
    order = state["history"][-1]["fit_orders"][0]  # the order the history records
    fit = fit_dscale_sb10yd(W, _resonant(), order)
    assert fit is not None and np.iscomplexobj(fit.poles)
    state["fits"][0] = fit_json(fit)
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(state))
    r = musyn(P, BLK, 1, 1, iterations=2, checkpoint=ok, **kw)
    assert len(r.history) == 3
    state["fits"][0]["poles"][1] = state["fits"][0]["poles"][0]  # two equal, no conjugate
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match=r"fits\[0\]\.poles|fits.0.\.poles|poles"):
        musyn(P, BLK, 1, 1, iterations=2, checkpoint=bad, **kw)


@pytest.mark.parametrize(("excess", "skipped"), [(0.009, True), (0.011, False)])
def test_slicot_candidate_within_skip_rtol_skips_the_rounds(monkeypatch, excess, skipped):
    """dk_dstep.SLICOT_SKIP_RTOL (1 %): an SB10YD candidate certifying the loop 0.9 % above the
    μ peak is kept with no real-corner round fitted; at 1.1 % the rounds run and rank
    against it. The candidate and the certified bounds are stand-ins (the rule, not
    SB10YD, is under test); the sweep is a real one of the small plant's H∞ loop."""
    from extender.robust.dk_dstep import _constant_fit, _fit_block_scalings
    from extender.robust.hinf import hinfsyn
    from extender.robust.mu import freqresp, mu_sweep
    from extender.robust.systems import lft

    P = _small_plant()
    K, _, _ = hinfsyn(P, 1, 1)
    CL = lft(P, K, 1, 1)
    sweep = mu_sweep(CL, BLK, OMEGA, polish=False)
    peak = float(np.max(sweep.upper))
    cand = [_constant_fit(1.0), None]
    monkeypatch.setattr(dk_dstep, "_slicot_round", lambda *a: (cand, peak * (1 + excess)))
    rounds = []
    real_fit_blocks = dk_dstep._fit_blocks
    monkeypatch.setattr(dk_dstep, "_fit_blocks", lambda *a: rounds.append(1) or real_fit_blocks(*a))

    def certify(fits):  # the candidate's bound as given, every round's 5 % above the peak
        return peak * (1 + excess) if fits is cand else peak * 1.05

    fits = _fit_block_scalings(sweep, BLK, 3, 0.05, freqresp(CL, OMEGA), certify, slicot=True)[0]
    assert fits is cand  # kept either way: its bound is the lowest
    assert (not rounds) is skipped
    assert dk_dstep.SLICOT_SKIP_RTOL == 0.01
