"""musyn's final polish (``final_gamma_tol``, ``dk._polish_final_k_step``): the best
iterate's K-step solved again at a tight γ tolerance, verified and kept only if no worse.

The small problem of ``test_dk`` (3 D-K iterations, one start: ~2 s a run). The reference
for the polished γ is independent of extender's γ search: python-control's ``hinfsyn``
(SLICOT SB10AD's own γ iteration, to its sqrt(eps) default) on the same D-scaled plant,
read from the checkpoint's ``best_plant``.
"""

from __future__ import annotations

import dataclasses
import json

import control
import numpy as np
import pytest
import slycot
from test_dk import BLK, OMEGA, _small_plant

from extender.robust import MusynOptions, dk
from extender.robust.dk import musyn
from extender.robust.dk_checkpoint import ss_from_json
from extender.robust.hinf import hinfnorm
from extender.robust.mu import mu_sweep
from extender.robust.systems import lft

KW = {"iterations": 3, "dscale_order": 3, "omega": OMEGA, "progress": False, "starts": (1.0,)}
TOL = 1e-6  # final_gamma_tol of these runs


def _figures(h: dk.DKIteration) -> dict:
    """A record without its wall times (the only fields two equal runs differ in)."""
    return {k: v for k, v in dataclasses.asdict(h).items() if not k.startswith("time_")}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    """(polished run, its checkpoint, the same run with the polish off)."""
    P = _small_plant()
    d = tmp_path_factory.mktemp("polish")
    ck = d / "ck.json"
    on = musyn(P, BLK, 1, 1, checkpoint=ck, final_gamma_tol=TOL, **KW)
    # with a checkpoint too: a run with one fits after its last iteration (to resume from)
    off = musyn(P, BLK, 1, 1, checkpoint=d / "off.json", final_gamma_tol=None, **KW)
    return on, json.loads(ck.read_text()), off


def test_polish_keeps_the_chain_and_replaces_only_the_best(runs):
    """The chain is the same with and without the polish (it runs after the chain: every
    other record equal), the best iterate's record is the polished one, the chain's is in
    ``unpolished``; μ is no higher and the curves are the polished K's."""
    on, _, off = runs
    assert on.best == off.best
    b = on.best
    rec = on.history[b]
    assert rec.polished and off.unpolished is None
    assert on.unpolished is not None
    assert _figures(on.unpolished) == _figures(off.history[b])
    assert [_figures(h) for i, h in enumerate(on.history) if i != b] == [
        _figures(h) for i, h in enumerate(off.history) if i != b
    ]
    assert rec.mu_upper_peak <= on.unpolished.mu_upper_peak
    assert rec.gamma <= on.unpolished.gamma
    assert float(on.upper[b].max()) == rec.mu_upper_peak
    assert on.mu_upper_peak == rec.mu_upper_peak
    assert on.K.nstates == rec.controller_order
    # no D fit was made for the polished K: its record's D-step fields are empty
    assert rec.fit_orders == [] and rec.mu_fit_peak is None and rec.fit_loss is None


def test_polished_controller_verified_independently(runs):
    """Closed loop stable; μ re-measured by mu_sweep as the μ-step runs it equals the
    record (the same computation: rtol 1e-12); its H∞ norm on the best iterate's scaled
    plant within the verified bound γ (1 + TOL)."""
    on, st, _ = runs
    P = _small_plant()
    CL = lft(P, on.K, 1, 1)
    assert np.all(np.linalg.eigvals(CL.A).real < 0)
    mu = mu_sweep(CL, np.asarray(BLK), OMEGA, polish=False).peak_upper
    np.testing.assert_allclose(mu, on.history[on.best].mu_upper_peak, rtol=1e-12)
    Ps = ss_from_json(st["best_plant"])
    rec = on.history[on.best]
    assert hinfnorm(lft(Ps, on.K, 1, 1))[0] <= rec.gamma * (1 + TOL)
    # the D-K theorem, as test_dk checks every iterate: the polished γ bounds |w(jω)| μ(ω)
    # (w the low-edge weight, closed form; 1e-6 for the μ bound's own tolerance)
    wc = OMEGA[0] / 10
    w_mag = np.sqrt((OMEGA**2 + (0.9 * wc) ** 2) / (OMEGA**2 + wc**2))
    assert np.max(w_mag * on.upper[on.best]) <= rec.gamma * (1 + TOL + 1e-6)


def _sb10ad_feasible(Ps: control.StateSpace, gamma: float) -> bool:
    """Whether SLICOT SB10AD, called directly through slycot at the fixed ``gamma``
    (job 4: no γ iteration of its own), builds a controller whose loop has norm
    <= γ (1 + TOL) (extender's verification margin at the polish's tolerance: SB10AD's
    controllers at the edge have norms up to 2e-8 above γ here)."""
    try:
        out = slycot.sb10ad(Ps.nstates, Ps.ninputs, Ps.noutputs, 1, 1, gamma, Ps.A, Ps.B,
                            Ps.C, Ps.D, job=4)  # fmt: skip
    except slycot.exceptions.SlycotError:
        return False
    K = control.ss(out[1], out[2], out[3], out[4])
    return hinfnorm(lft(Ps, K, 1, 1))[0] <= gamma * (1 + TOL)


def test_polished_gamma_is_sb10ads_edge(runs):
    """SLICOT's SB10AD called directly through slycot at fixed γ (not through extender's
    γ search or its grid) on the best iterate's D-scaled plant: it builds a verified
    controller at the polished γ (1 + TOL) (extender calls SB10AD on a rescaled plant, so
    the two differ in the last digits at the edge: directly, γ itself fails by 1e-8 here)
    and refuses one at γ (1 − 3 TOL), three grid steps below; the chain's γ
    (gamma_tol 1e-3) is higher. SB10AD is not monotone in γ (it refuses some feasible γ:
    a bisection on it stopped 2e-5 high on this plant), so this is a local check that the
    polished γ is at SB10AD's edge, not a proof of optimality."""
    on, st, _ = runs
    Ps = ss_from_json(st["best_plant"])
    g_pol, g_chain = on.history[on.best].gamma, on.unpolished.gamma
    assert _sb10ad_feasible(Ps, g_pol * (1 + TOL))
    assert not _sb10ad_feasible(Ps, g_pol * (1 - 3 * TOL))
    assert g_pol < g_chain


def test_checkpoint_holds_the_chain_and_resume_polishes_again(runs, tmp_path):
    """The checkpoint's records are the chain's (the polish is recomputed, never stored);
    a resumed run polishes to the same controller, bit for bit."""
    on, st, _ = runs
    assert not any(h["polished"] for h in st["history"])
    assert st["history"][on.best]["mu_upper_peak"] == on.unpolished.mu_upper_peak
    ck = tmp_path / "ck.json"
    ck.write_text(json.dumps(st))
    again = musyn(_small_plant(), BLK, 1, 1, checkpoint=ck, final_gamma_tol=TOL, **KW)
    for m in "ABCD":
        assert np.array_equal(getattr(again.K, m), getattr(on.K, m))
    assert [_figures(h) for h in again.history] == [_figures(h) for h in on.history]


@pytest.mark.parametrize("how", ["worse", "unstable"])
def test_a_worse_or_destabilising_polish_is_discarded(runs, monkeypatch, tmp_path, how):
    """The polish's K-step returning a worse controller (the unscaled plain H∞ design,
    μ ≈ 1.14) or one that destabilises the loop (−10 K): the chain's controller stands."""
    _, _, off = runs
    P = _small_plant()
    real = dk.k_step

    def fake(Ps, nmeas, ncon, *, gamma_tol, **kw):
        got = real(Ps, nmeas, ncon, gamma_tol=gamma_tol, **kw)
        if gamma_tol != TOL:  # the chain's K-steps
            return got
        if how == "worse":
            return real(P, nmeas, ncon, gamma_tol=1e-3)
        return got._replace(K=-10.0 * got.K)

    monkeypatch.setattr(dk, "k_step", fake)
    r = musyn(P, BLK, 1, 1, final_gamma_tol=TOL, checkpoint=tmp_path / "ck.json", **KW)
    assert r.unpolished is None and not r.history[r.best].polished
    assert [_figures(h) for h in r.history] == [_figures(h) for h in off.history]
    for m in "ABCD":
        assert np.array_equal(getattr(r.K, m), getattr(off.K, m))


def test_polish_off_when_not_tighter_or_fixed_order():
    """final_gamma_tol >= gamma_tol, or a fixed-order K-step: nothing is polished."""
    P = _small_plant()
    kw = {**KW, "iterations": 1}
    r = musyn(P, BLK, 1, 1, final_gamma_tol=1e-3, gamma_tol=1e-3, **kw)
    assert r.unpolished is None
    r = musyn(P, BLK, 1, 1, order=1, **kw)
    assert r.unpolished is None and not any(h.polished for h in r.history)


@pytest.mark.parametrize("bad", [0.0, -1e-4, 2.0, True, float("nan"), "1e-4"])
def test_bad_final_gamma_tol_raises(bad):
    with pytest.raises(ValueError, match=r"final_gamma_tol is .*; expected a relative tol"):
        MusynOptions(final_gamma_tol=bad)
    assert dataclasses.replace(MusynOptions(), final_gamma_tol=None).final_gamma_tol is None
