"""Identification (Sec. 3.3.1): chirp, identify, Table 1, CLI and figures."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

import extender
from extender import ident
from extender.cli import main
from extender.paper import ident as paper_ident


def test_chirp_is_scipy_linear_chirp_with_offset() -> None:
    """Reference: scipy.signal.chirp (Hz, cosine; phi = -90 deg gives the sine) to 1e-12."""
    t, u = ident.chirp(10.0, 1e-3, 0.0, 100.0, 0.4, 0.1)
    ref = 0.1 + 0.4 * scipy.signal.chirp(t, 0.0, 10.0, 100.0 / (2 * math.pi), "linear", phi=-90)
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-9)
    assert len(t) == 10_000 and t[1] == 1e-3


def test_own_parameter_set_is_recovered() -> None:
    """A link that is not Table 1 (lighter, weaker motor, less friction, stiction 1.25 C),
    simulated with the 400 000 count/rev encoder. Done-when tolerances: 2 % J, D, Mg; 5 % C."""
    truth = {"J": 2.5, "D": 12.0, "Mg": 20.0, "C": 6.0, "E": 80.0}
    _, u = ident.chirp(40.0, 1e-3, 0.0, 100.0, amplitude=0.22, offset=0.08)
    q0 = math.asin(80.0 * 0.08 / 20.0)
    sim = extender.simulate_link(u, 1e-3, **truth, fs_max=7.5, q0=q0)
    assert sim["stuck"].any()  # the record does contain stiction
    p = ident.identify(u, sim["q"], 1e-3, E=80.0)
    for k, tol in (("J", 0.02), ("D", 0.02), ("Mg", 0.02), ("C", 0.05)):
        assert abs(getattr(p, k) / truth[k] - 1) < tol, (k, getattr(p, k))
    # The static-friction estimate is a lower bound of the truth, above C.
    assert truth["C"] <= p.fs_max <= 7.5


def test_table1_recovered_within_done_when_tolerances() -> None:
    """The issue's Done-when: J, D, Mg within 2 %, C within 5 % from simulated data."""
    tab = paper_ident.reproduce_table1()
    err = tab.relative_errors
    assert abs(err["J"]) < 0.02 and abs(err["D"]) < 0.02 and abs(err["Mg"]) < 0.02, err
    assert abs(err["C"]) < 0.05, err
    text = tab.to_markdown()
    assert "| J (N m s²/rad) | 4.48 |" in text


def test_excluding_stiction_matters() -> None:
    """Without the rest exclusion (tolerance = inf-like), stiction samples bias the fit:
    the default must be closer to the truth than the fit using every sample."""
    truth = paper_ident.PAPER_TABLE1
    _, u = ident.chirp(30.0, 1e-3, 0.0, 100.0, 0.3, 0.15)
    q0 = math.asin(truth["E"] * 0.15 / truth["Mg"])
    sim = extender.simulate_link(
        u, 1e-3, truth["J"], truth["D"], truth["Mg"], truth["C"], truth["E"], fs_max=20.0, q0=q0
    )
    good = ident.identify(u, sim["q"], 1e-3, E=118.0)
    allp = ident.identify(u, sim["q"], 1e-3, E=118.0, min_rest=10**9, rest_tolerance=1e9)
    x = np.array([truth[k] for k in ("J", "D", "Mg", "C")])
    assert np.abs(good.x / x - 1).max() < np.abs(allp.x / x - 1).max()


@pytest.mark.parametrize(
    ("u", "q", "kw", "match"),
    [
        (np.ones(10), np.ones(9), {}, "q has length 9; expected 10"),
        (np.r_[np.ones(9), np.nan], np.ones(10), {}, r"u\[9\] is nan"),
        (np.ones(10), np.r_[np.inf, np.ones(9)], {}, r"q\[0\] is inf"),
        (np.ones(10), np.ones(10), {"E": 0.0}, "E is 0.0"),
        (np.ones(10), np.ones(10), {"E": 1.0, "dt": -1.0}, "dt is -1.0"),
        (np.zeros(100), np.zeros(100), {"E": 1.0}, "usable samples is 0"),
    ],
)
def test_bad_input_raises_value_error(u, q, kw: dict, match: str) -> None:
    kw = {"E": 118.0, "dt": 1e-3, **kw}
    dt = kw.pop("dt")
    with pytest.raises(ValueError, match=match):
        ident.identify(u, q, dt, **kw)


def test_simulate_link_bad_input() -> None:
    P = paper_ident.PAPER_TABLE1
    args = (1e-3, P["J"], P["D"], P["Mg"], P["C"], P["E"])
    with pytest.raises(ValueError, match="u is NaN"):
        extender.simulate_link(np.array([0.1, np.nan]), *args)
    with pytest.raises(ValueError, match="f_ex has length 1; expected 2"):
        extender.simulate_link(np.ones(2), *args, f_ex=np.ones(1))
    with pytest.raises(ValueError, match="J is -1"):
        extender.simulate_link(np.ones(2), 1e-3, -1.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="at most one"):
        extender.simulate_link(np.ones(2), *args, f_ex=np.ones(2), spring=(1.0, 0.0))


def test_cli_identify_simulate_and_csv(tmp_path, capsys) -> None:
    assert main(["identify", "--simulate", "--duration", "20", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| Mg (N m) | 35.01 |" in out
    for name in ("table1.md", "fig9.png", "fig11.png"):
        assert (tmp_path / name).stat().st_size > 0
    # CSV round trip: a simulated record written as t,u,q.
    t, u = ident.chirp(20.0)
    P = paper_ident.PAPER_TABLE1
    sim = extender.simulate_link(u, 1e-3, P["J"], P["D"], P["Mg"], P["C"], P["E"], q0=0.1)
    csv = tmp_path / "rec.csv"
    np.savetxt(csv, np.column_stack([t, u, sim["q"]]), delimiter=",", header="t,u,q", comments="")
    assert main(["identify", "--csv", str(csv)]) == 0
    assert "| C (N m) | 14.54 |" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,1\n0.001,2\n")
    assert main(["identify", "--csv", str(bad)]) == 1
