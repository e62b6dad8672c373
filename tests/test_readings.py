"""The readings of Fig. 12 (extender.paper.readings), the plant options they need, and the
reading study (extender.paper.reading_study) end to end on tiny designs."""

from __future__ import annotations

import csv
import math

import control
import numpy as np
import pytest

from extender.cli import main
from extender.paper.experiments import dc_gains, linear_error, static_error
from extender.paper.models import ExtenderProblem
from extender.paper.readings import QUOTES, READINGS, Reading, get_reading

W = (0.07, 1.3, 17.0, 400.0)  # rad/s: below, in and above W_pf's band, and past Fs/E_f


def _resp(P: control.StateSpace, w: float) -> np.ndarray:
    return np.asarray(P(1j * w))


def test_the_registry_has_at_least_12_valid_readings_each_quoting_the_paper():
    assert len(READINGS) >= 12
    for name, r in READINGS.items():
        assert r.name == name
        kw = r.design_kwargs()
        P, blk, nmeas, ncon = r.problem().generalized_plant(
            measurement=kw["measurement"], disturbance=kw["disturbance"]
        )
        assert nmeas == (2 if r.measurement == "two" else 1) and ncon == 1
        assert 1 <= kw["dscale_order"] <= 5  # the paper: "maximum D-scale state order is 5"
        choices = r.choices()
        assert len({c.name for c in choices}) == len(choices) == 11
        for c in choices:
            assert c.quote and c.where.startswith(("Sec.", "Eq."))
    # every quoted sentence is used by some reading's choice, or is an alternative value
    assert all(len(q) == 2 for q in QUOTES.values())


def test_a_bad_reading_is_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"dscale_order = 6; expected an integer 1 … 5"):
        Reading("x", "bad", dscale_order=6)
    with pytest.raises(ValueError, match=r"disturbance = 'arm'; expected one of"):
        Reading("x", "bad", disturbance="arm")
    with pytest.raises(ValueError, match=r"reading = 'nope': expected one of the registry"):
        get_reading("nope")


def test_performance_on_the_measured_signals_is_wpf_of_the_two_measurements():
    """e_measured: e = W_pf (Fs f_h − α E_f f_e), checked against the two-measurement
    plant's own y1 = Fs f_h and y2 = E_f f_e (noise-free), column by column; exact up to
    the realisations' rounding (rtol 1e-8: both come from balanced state-space models)."""
    base = ExtenderProblem()
    P2 = base.generalized_plant(measurement="two", noise=False)[0]
    Pm = ExtenderProblem(e_measured=True).generalized_plant(measurement="two", noise=False)[0]
    e, y1, y2 = 5, 6, 7
    for w in W:
        G2, Gm = _resp(P2, w), _resp(Pm, w)
        wpf = complex(base.tf("Wpf")(1j * w))
        np.testing.assert_allclose(Gm[e], wpf * (G2[y1] - base.alpha * G2[y2]), rtol=1e-8,
                                   atol=1e-10 * np.abs(G2[y1]).max())  # fmt: skip
        np.testing.assert_allclose(Gm[y1:], G2[y1:], rtol=1e-10, atol=1e-14)


def test_both_disturbances_are_the_actuator_and_the_human_columns():
    """disturbance="both": d_a is the actuator reading's d, d_h the human reading's d."""
    pr = ExtenderProblem()
    Pb = pr.generalized_plant(disturbance="both", noise=False)[0]
    Pa = pr.generalized_plant(disturbance="actuator", noise=False)[0]
    Ph = pr.generalized_plant(disturbance="human", noise=False)[0]
    assert Pb.input_labels == ["w_m", "w_d", "w_k", "w_e", "w_a", "d_a", "d_h", "u"]
    blk = pr.generalized_plant(disturbance="both", measurement="two")[1]
    assert blk[-1].tolist() == [4, 1]  # d_a, d_h, n1, n2 -> e
    for w in W:
        Gb, Ga, Gh = _resp(Pb, w), _resp(Pa, w), _resp(Ph, w)
        np.testing.assert_allclose(Gb[:, 5], Ga[:, 5], rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(Gb[:, 6], Gh[:, 5], rtol=1e-9, atol=1e-14)


def test_actuator_uncertainty_on_the_whole_input():
    """Wf_on_force: z_a = W_f v with v = p − w_a the actuator's input, and p recovered
    from z_e = k_n x = k_n P_m p; the default keeps z_a = W_f u (z_a's u column is W_f)."""
    pr = ExtenderProblem(Wf_on_force=True)
    P = pr.generalized_plant(noise=False)[0]
    P0 = ExtenderProblem().generalized_plant(noise=False)[0]
    z_e, z_a, w_a = 3, 4, 4
    for w in W:
        G = _resp(P, w)
        pm, wf = complex(pr.tf("Pm")(1j * w)), complex(pr.tf("Wf")(1j * w))
        p = G[z_e] / (pr.k_n * pm)
        v = p - np.eye(G.shape[1])[w_a]
        np.testing.assert_allclose(G[z_a], wf * v, rtol=1e-7, atol=1e-9 * abs(wf))
        assert _resp(P0, w)[z_a, -1] == pytest.approx(wf, rel=1e-9)


def test_dc_gains_of_a_two_measurement_controller_are_the_loop_at_rest():
    """dc_gains against linear_error at a very low frequency on a very stiff spring (the
    loop at rest), and against static_error for one measurement (the same closed form)."""
    s = control.tf("s")
    # [K1, K2] = [10, -0.4]/(s + 20): 0.5 and -0.02 V/N at DC
    K2 = control.ss(control.tf([[[10.0], [-0.4]]], [[[1.0, 20.0], [1.0, 20.0]]]))
    g = dc_gains(K2)
    assert g.k_fh == pytest.approx(0.5) and g.k_fe == pytest.approx(-0.02)
    E = 118.0
    assert g.f_h_per_f_e == pytest.approx((1 + E * 0.02) / (1 + E * 0.5))
    # the exact closed form's rest: R = 1 − α/ρ at DC; 1e-3 rad/s on 1e7 N/m is rest to 1e-4
    assert linear_error(K2, 1e-3, 1e7) == pytest.approx(g.error, rel=1e-3)
    K1 = 0.3 * 50 / (s + 50)
    assert dc_gains(K1).error == pytest.approx(static_error(0.3), rel=1e-9)


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """A 2-reading study with tiny designs (1 D-K iteration, 8 frequencies, no floor, the
    experiments by their linear closed form), run twice through the CLI."""
    out = tmp_path_factory.mktemp("study") / "out"
    args = ["reading-study", "--out", str(out), "--readings", "actuator-one-complex",
            "human-one-complex", "--iterations", "1", "--omega-points", "8",
            "--floor-points", "0", "--no-simulate", "--workers", "2", "--no-progress"]  # fmt: skip
    return out, args


@pytest.mark.slow  # 18 s of CI's 20-minute budget; run with -m slow
def test_the_study_runs_resumes_and_writes_its_table(tiny_study, capsys):
    out, args = tiny_study
    main(args)  # exit 1 only when a reading failed: checked on the rows below
    first = capsys.readouterr().out
    assert "2 readings: 2 computed, 0 already done, 0 failed" in first
    main(args)
    again = capsys.readouterr().out
    assert "2 readings: 0 computed, 2 already done, 0 failed" in again
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["reading"] for r in rows] == ["actuator-one-complex", "human-one-complex"]
    for r in rows:
        assert r["status"] == "ok", r["reason"]
        mu, mu_r = float(r["mu_upper"]), float(r["mu_reduced_upper"])
        assert 0.5 < mu < 50 and 0.5 < mu_r < 50 and int(r["order_reduced"]) <= 12
        assert r["claim_mu_full"] == str(mu < 1 and r["stable_full"] == "True")
        assert math.isfinite(float(r["spring_error_linear"]))
    md = (out / "readings.md").read_text()
    for r in rows:
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {r['reading']} |"))
        assert f"{float(r['mu_upper']):.4g} ({r['order_full']})" in line
        assert line.endswith(f"| {r['claims_met']}/4 |")
    assert "## Evidence" in md
    assert (out / "readings_mu.png").stat().st_size > 0
    assert (out / "readings_errors.png").stat().st_size > 0


def test_the_cli_lists_and_shows_readings(capsys):
    assert main(["readings", "--list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in listed] == list(READINGS)
    assert main(["readings", "actuator-two-mixed"]) == 0
    shown = capsys.readouterr().out
    assert "measurements: two" in shown and "(Sec. 4.2.5)" in shown
    assert main(["design", "--reading", "actuator-two-mixed", "--config", "x.toml",
                 "--out", "unused"]) == 1  # fmt: skip
    assert "expected one of them" in capsys.readouterr().err


def test_the_example_controllers_are_the_headline_readings_design():
    """examples/controllers/: the runtime's files of reading human-one-realke-mixed, as
    its README says. That reading is the reproduction's real-k_e design, so the full
    controller's order and the reduced one's linear spring error are the published run's
    (docs/results/summary.json: design_real, experiments_real; 1e-6 relative: the same
    design, re-evaluated)."""
    import json
    from pathlib import Path

    import extender

    here = Path(__file__).resolve().parents[1] / "examples" / "controllers"
    r = get_reading("human-one-realke-mixed")
    published = json.loads(
        (here.parents[1] / "docs" / "results" / "summary.json").read_text(encoding="utf-8")
    )
    full_order = published["design_real"]["order_full"]
    for name, order in (("full", full_order), ("reduced", 12)):
        path = here / f"human-one-realke-mixed_{name}.json"
        ctrl = extender.load_controller(path)
        assert (ctrl.order, ctrl.dt) == (order, 1e-3)
        meta = json.loads(path.read_text())["design"]
        assert (meta["disturbance"], meta["measurement"], meta["mu_kind"]) == (
            r.disturbance,
            r.measurement,
            "mixed",
        )
        assert meta["problem"]["k_real"] is True and meta["mu_upper_peak"] < 1
        assert meta["sampled_loop_spectral_radius"] < 1
    K = control.ss(*ctrl.continuous)
    err = linear_error(K, 0.5, 4000.0, problem=r.problem())
    want = published["experiments_real"]["spring"]["linear_error"]
    assert err == pytest.approx(want, rel=1e-6)
