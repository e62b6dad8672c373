"""The shortened reproduction (CI): every output exists and the claims hold.

``QUICK`` runs 1 D-K iteration on 100 frequencies and short experiments; the claims
checked here are those the full run (``make demo``) also satisfies: Table 1, the
reduced controllers' closed-loop stability, the paper-reading design's stability over
the uncertainty sweep, and every claim of the real-stiffness design (μ < 1 of the
full and the 12-state controller, < 10 % error on the spring and the wire, stable over
the sweep; one D-G-K iteration already gives μ 0.974 on this grid, 0.976 in the full
run). The d = human design of a 1-iteration run winds up under saturation, so its
sweep is not asserted. The paper's two readings do not meet μ < 1 nor the < 10 %
error in the full run (see out/claims.md), so those are checked only for being
computed and finite.
"""

from __future__ import annotations

import json
import math

import pytest

from extender.paper.reproduce import QUICK, reproduce

FIGURES = [
    "design/fig13_wf.png",
    "design/fig14_wpf.png",
    "design/fig15_mu_iterations.png",
    "design/fig16_bode_reduced.png",
    "design/fig17_mu_reduced.png",
    "fig09_identification_input.png",
    "fig11_force_estimation.png",
    "fig19_human_vs_estimated_spring.png",
    "fig20_estimated_vs_true_spring.png",
    "fig21_human_vs_estimated_wire.png",
    "fig22_estimated_vs_true_wire.png",
    "robustness_error_vs_stiffness.png",
    "robustness_error_vs_stiffness_human.png",
    "robustness_error_vs_stiffness_real.png",
    "error_vs_intention_frequency.png",
    "design_real/fig15_mu_iterations.png",
    "design_real/fig17_mu_reduced.png",
]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    summary = reproduce(out, QUICK, progress=False)
    return out, summary


def test_every_output_exists(quick_run):
    out, _ = quick_run
    for name in [
        *FIGURES,
        "claims.md",
        "summary.json",
        "design/design.json",
        "design/controller_full.json",
        "design/controller_reduced.json",
    ]:
        path = out / name
        assert path.exists() and path.stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["claims"]) >= {"spring_error_below_10pct", "wire_error_below_10pct"}


@pytest.mark.parametrize(
    "claim",
    [
        "table1_J",
        "table1_D",
        "table1_Mg",
        "table1_C",
        "reduced_stable",
        "reduced_stable_human",
        "robust_all_stable",
        "mu_full_below_1_real",
        "mu_reduced_below_1_real",
        "reduced_stable_real",
        "spring_error_below_10pct_real",
        "wire_error_below_10pct_real",
        "robust_all_stable_real",
    ],
)
def test_claims_that_the_full_run_meets(quick_run, claim):
    _, summary = quick_run
    assert summary["claims"][claim], claim


def test_unmet_claims_are_measured(quick_run):
    _, summary = quick_run
    for key in ("experiments", "experiments_human", "experiments_real"):
        for name in ("spring", "wire"):
            err = summary[key][name]["error"]
            assert math.isfinite(err) and err > 0, (key, name, err)
            assert math.isfinite(summary[key][name]["error_no_friction"])
    for key in ("intention_sweep", "intention_sweep_human", "intention_sweep_real"):
        sweep = summary[key]
        assert sweep["omega"] == list(QUICK.sweep_omegas)
        assert all(math.isfinite(e) and e > 0 for e in sweep["spring"] + sweep["wire"])
    for key in ("design", "design_human", "design_real"):
        mu = summary[key]["mu_reduced"]
        assert 0 < mu["lower_peak"] <= mu["upper_peak"] * (1 + 1e-9)


def test_resume_reuses_the_design(quick_run, capsys):
    out, first = quick_run
    again = reproduce(out, QUICK, progress=False)
    assert "reusing" in capsys.readouterr().err
    assert again["design"]["mu_reduced"] == first["design"]["mu_reduced"]
