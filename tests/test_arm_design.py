"""The arm's design problem (extender.arm.ArmProblem) against closed forms, and the
design command on a short run.

At rest (s = 0) with gravity compensated, the arm held by the person is the spring
Jᵀ K_h J: u → q is its inverse and the person's torque is τ_h = −u (the person's arm takes
the whole static load); with the environment at k_e the spring is Jᵀ K_h J + k_e c cᵀ,
c = Jᵀ n. Both checked to 1e-9 relative (a linear solve of a 3 × 3 system). The weights
are the paper's Eqs. 10 and 12, checked against their closed-form gains.

The design's claims are checked independently of μ: every sampled closed loop of the
uncertain plant (usample: random actuator Δ and k_e on the disk's diameter) is stable and
its performance gain (hinfnorm, a Hamiltonian bisection, not the μ sweep) is below 1, as
μ < 1 of robust performance implies.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from extender.arm import ArmProblem  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "arm3.toml"


@pytest.fixture(scope="module")
def prob() -> ArmProblem:
    return ArmProblem.from_toml(CONFIG)


def test_arm_and_person_at_rest_is_the_persons_spring(prob: ArmProblem) -> None:
    for pose in range(len(prob.poses)):
        lin = prob.linearization(pose)
        Kh = lin.J.T @ prob.human.K @ lin.J
        G0 = np.asarray(prob.arm_and_person(pose)(0j)).real  # (q, τ_h) × (u_a, w, τ_e)
        assert np.allclose(G0[:3, :3], np.linalg.inv(Kh), rtol=1e-9, atol=0)
        assert np.allclose(G0[3:, :3], -np.eye(3), atol=1e-9)


def test_generalized_plant_channels_and_environment(prob: ArmProblem) -> None:
    usys = prob.generalized_plant(0)
    assert usys.blk.tolist() == [[3, 3], [1, 0]]
    lin = prob.linearization(0)
    c = lin.J.T @ np.array([prob.normal[0], prob.normal[1], 0.0])
    spring = lin.J.T @ prob.human.K @ lin.J + prob.k_e * np.outer(c, c)
    # the nominal plant (Δ = 0, k_e at its centre): u → y at rest. q = spring⁻¹ u,
    # τ_h = −K_hq q, τ_e = −k_e c cᵀ q, y = τ_h − α τ_e
    P = usys.close({})
    names = list(P.input_labels)
    u_idx = [names.index(f"u[{i}]") for i in range(3)]
    y_idx = [list(P.output_labels).index(f"y[{i}]") for i in range(3)]
    G = np.asarray(P(0j)).real[np.ix_(y_idx, u_idx)]
    Kh = lin.J.T @ prob.human.K @ lin.J
    Ke = prob.k_e * np.outer(c, c)
    # y = τ_h − α f_e with f_e = −τ_e (the arm's push on the environment): the paper's
    # f_h − α f_e; both terms push the same way, so the loop's DC gain keeps its sign
    # over the whole k_e disk
    expect = (-Kh - prob.alpha * Ke) @ np.linalg.inv(spring)
    assert np.allclose(G, expect, rtol=1e-9, atol=1e-9 * np.abs(expect).max())


def test_performance_is_the_handles_relative_force_error(prob: ArmProblem) -> None:
    """d → e_p at rest with u = 0: e_p = W_pf(0) S⁻¹ J⁻ᵀ (τ_h − α f_e), the static
    spring solved by hand (1e-9 relative: a 3 × 3 solve)."""
    for pose in (0, 3):
        lin = prob.linearization(pose)
        c = lin.J.T @ np.array([prob.normal[0], prob.normal[1], 0.0])
        Kh = lin.J.T @ prob.human.K @ lin.J
        spring = Kh + prob.k_e * np.outer(c, c)
        S = np.diag(prob.intention)
        w = lin.J.T @ S  # per unit d at rest (W_d(0) = 1)
        q = np.linalg.solve(spring, w)
        tau_h, f_e = w - Kh @ q, prob.k_e * np.outer(c, c) @ q
        expect = 10.0 * np.linalg.solve(S, np.linalg.solve(lin.J.T, tau_h - prob.alpha * f_e))
        P = prob.generalized_plant(pose).close({})
        ins, outs = list(P.input_labels), list(P.output_labels)
        rows = [outs.index(f"e_p[{i}]") for i in range(3)]
        G = np.asarray(P(0j)).real[np.ix_(rows, [ins.index(f"d[{i}]") for i in range(3)])]
        assert np.allclose(G, expect, rtol=1e-9, atol=1e-9 * np.abs(expect).max())


def test_weights_are_the_papers(prob: ArmProblem) -> None:
    """W_f (Eq. 10): 0.1 at rest, → 100 far above; W_pf (Eq. 12): 10 at rest, 360/|36 −
    ω² + 8.48 jω| at ω (exact arithmetic on the coefficients, 1e-12)."""
    Wf, Wp = prob.input_weight(), prob.performance_weight()
    assert abs(complex(Wf(0j)) - 0.1) < 1e-12
    assert abs(abs(complex(Wf(1e9j))) - 100.0) < 1e-3
    assert abs(complex(Wp(0j)) - 10.0) < 1e-12
    assert abs(abs(complex(Wp(3j))) - 360.0 / abs(36.0 - 9.0 + 8.48 * 3j)) < 1e-12


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("performance_den = [1.0, 8.48, 36.0]", "performance_den = [1.0, -8.48, 36.0]",
         r"performance_den is \[1.0, -8.48, 36.0\].*expected a stable weight"),
        ("actuator_num = [100.0, 84000.0, 3.6e7]", "actuator_num = [1.0, 100.0, 84000.0, 3.6e7]",
         "actuator_num, actuator_den are .*expected the coefficients"),
        ("noise = 0.01 ", "noise = -0.01 ", "noise is -0.01; expected a finite number > 0"),
    ],
)  # fmt: skip
def test_bad_weights(tmp_path: Path, old: str, new: str, match: str) -> None:
    text = CONFIG.read_text()
    assert old in text
    (tmp_path / "arm3.urdf").write_text((ROOT / "examples" / "arm3.urdf").read_text())
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new))
    with pytest.raises(ValueError, match=match):
        ArmProblem.from_toml(bad)


def test_singular_pose_is_refused(tmp_path: Path) -> None:
    """An outstretched arm (q = 0: every joint on one line) has a singular Jacobian."""
    from dataclasses import replace

    prob = replace(ArmProblem.from_toml(CONFIG), poses=np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"pose \[0.0, 0.0, 0.0\] is singular"):
        prob.generalized_plant(0)


def test_bad_config(tmp_path: Path) -> None:
    text = CONFIG.read_text().replace("alpha = 0.1", "alpha = 1.5")
    (tmp_path / "arm3.urdf").write_text((ROOT / "examples" / "arm3.urdf").read_text())
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ValueError, match="alpha is 1.5; expected 0 < alpha <= 1"):
        ArmProblem.from_toml(bad)


def _sampled_checks(prob: ArmProblem, pose: int, K, n: int = 40) -> tuple[float, float]:
    """(largest closed-loop pole real part, largest performance H∞ norm) over ``n``
    samples of the uncertain loop at ``pose`` (seeded)."""
    from extender import uncertain as U
    from extender.robust import hinfnorm
    from extender.uncertain_ops import usample

    ucl = U.lft(prob.generalized_plant(pose), K)
    samples, _ = usample(ucl, n, seed=pose)
    worst_pole, worst_gain = -np.inf, 0.0
    for cl in samples:
        worst_pole = max(worst_pole, float(np.linalg.eigvals(cl.A).real.max()))
        worst_gain = max(worst_gain, float(hinfnorm(cl)[0]))
    return worst_pole, worst_gain


@pytest.mark.slow  # 15-45 s: with -m slow, to keep CI under its 20 min
def test_design_arm_exit_status_says_what_was_verified(tmp_path: Path, capsys) -> None:
    """A short run at one pose (two iterations on 12 frequencies, ~30 s, no refinement):
    whatever μ it reaches, the command exits 0 exactly when the summary's checks all hold
    (at the pose and on its cell, here the whole workspace), and the files carry what it
    printed."""
    from extender import load_controller
    from extender.cli import main

    rc = main(["design-arm", "--config", str(CONFIG), "--out", str(tmp_path), "--poses", "0",
               "--iterations", "2", "--omega", "0.01", "1000", "12", "--refine", "0"])  # fmt: skip
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("   0  ")).split()
    # pose, order, →, order, stable, /, stable, μ full, μ reduced, robstab, radius, ok
    stable = row[4] == "True" and row[6] == "True"
    mu_full, mu_red, margin, radius = (float(v) for v in row[7:11])
    checks = stable and mu_full < 1 and mu_red < 1 and margin > 1 and radius < 1
    assert row[11] == str(checks)
    # the cell's row: index, pose (3), points, (boundary), worst pose (3), |Δq|, 1/μ,
    # robstab, radius, ok
    lines = out.splitlines()
    cell = lines[lines.index(next(x for x in lines if x.startswith("cell  pose"))) + 1]
    cell_ok = cell.split()[-1]
    robstab_cell, radius_cell = (float(v) for v in cell.split()[-3:-1])
    assert cell_ok == str(robstab_cell >= 1 and radius_cell < 1)
    assert rc == (0 if checks and cell_ok == "True" else 1)
    ctrl = load_controller(tmp_path / "controller_reduced.json")
    assert ctrl.inputs == 3 and ctrl.outputs == 3 and ctrl.order == int(row[3])
    assert abs(ctrl.metadata["mu_reduced"] - mu_red) <= 5e-5 * max(1.0, mu_red)  # printed %.4f
    model = json.loads((tmp_path / "arm_model.json").read_text())
    assert model["schedule"] == {"rule": "nearest", "poses": [[0.8, -1.6, 0.6]],
                                 "controllers": ["controller_pose0.json"]}  # fmt: skip


@pytest.mark.slow
def test_design_arm_example_is_verified_at_every_pose(tmp_path: Path) -> None:
    """The example's design, as configured (~15 min on a loaded core): every pose
    verified, every cell of the schedule passes, and each pose's reduced loop checked
    independently by sampling (40 seeded samples: all stable, their performance H∞ norm
    < 1)."""
    from extender import load_controller
    from extender.arm.design import design_arm

    res = design_arm(CONFIG, tmp_path)
    assert res.verified, [(p.mu_full, p.mu_reduced, p.robstab_margin) for p in res.poses]
    prob = ArmProblem.from_toml(CONFIG)
    model = json.loads((tmp_path / "arm_model.json").read_text())
    assert model["schedule"]["poses"][: len(prob.poses)] == prob.poses.tolist()
    assert res.schedule is not None and res.schedule.passed
    prob = replace(prob, poses=np.array(model["schedule"]["poses"]))  # with the added poses
    for i, (p, name) in enumerate(zip(res.poses, model["schedule"]["controllers"], strict=True)):
        ctrl = load_controller(tmp_path / name)
        assert ctrl.order == p.K_reduced.nstates and ctrl.metadata["mu_reduced"] < 1
        pole, gain = _sampled_checks(prob, i, p.K_reduced)
        assert pole < 0 and gain < 1, (i, pole, gain)


@pytest.mark.slow
def test_design_arm_refines_a_failing_cell(tmp_path: Path) -> None:
    """A reduced config (the example's first two poses, short D-K, a coarse verification
    of the whole workspace): where the first check fails, the failing cells' worst poses
    (rounded to 1 mrad) are the added poses, with their own controller files, and the last
    check is the one reported; resuming from the checkpoints gives the same schedule."""
    from extender.arm.design import design_arm

    text = CONFIG.read_text().replace('urdf = "arm3.urdf"', f'urdf = "{ROOT}/examples/arm3.urdf"')
    a = text.index("poses = [")
    b = text.index("]\n", text.index("[0.605")) + 2
    text = text[:a] + "poses = [[0.800, -1.600, 0.600], [0.605, -1.198, 0.393]]\n" + text[b:]
    text = text.replace("candidates = 2000", "candidates = 300").replace(
        "interior = 8", "interior = 3"
    )
    text = text.replace("boundary = 4 ", "boundary = 1 ")
    text = text.replace(
        "verify_omega = [0.001, 10000.0, 400]", "verify_omega = [0.001, 10000.0, 80]"
    )
    cfg = tmp_path / "reduced.toml"
    cfg.write_text(text)
    res = design_arm(cfg, tmp_path / "out", iterations=1, omega=(0.01, 1000, 10), refine=1)
    assert res.schedule is not None and len(res.schedule.cells) == len(res.poses)
    assert len(res.refinements) == (1 if res.added else 0)
    if res.added:
        wanted = [np.round(c.worst_pose, 3).tolist() for c in res.refinements[0].failing]
        assert [p.pose for p in res.poses[2:]] == wanted
        assert all((tmp_path / "out" / f"controller_pose{2 + k}.json").is_file()
                   for k in range(res.added))  # fmt: skip
    model = json.loads((tmp_path / "out" / "arm_model.json").read_text())
    assert model["schedule"]["poses"] == [p.pose for p in res.poses]
    again = design_arm(cfg, tmp_path / "out", iterations=1, omega=(0.01, 1000, 10), refine=1,
                       resume=True)  # fmt: skip
    assert [p.pose for p in again.poses] == [p.pose for p in res.poses]
    assert [c.worst_robstab for c in again.schedule.cells] == [
        c.worst_robstab for c in res.schedule.cells
    ]


def test_checkpoint_key_records_the_numerics_mode(prob: ArmProblem, monkeypatch) -> None:
    """A checkpoint designed native must not be resumed into a pinned design (D-K follows
    the last bits: the published example's poses 2-4 were such a mix): the key differs."""
    from extender import reproducible
    from extender.arm import design

    om = np.logspace(-2, 3, 5)
    args = (prob, 0, om, om, 4, 12)
    keys = {}
    for mode in ("pinned", "native (started without the pins)"):
        monkeypatch.setattr(reproducible, "status", lambda m=mode: {"mode": m})
        keys[mode] = design._checkpoint_key(*args)
    assert len(set(keys.values())) == 2
    monkeypatch.setattr(reproducible, "status", lambda: {"mode": "pinned"})
    assert design._checkpoint_key(*args) == keys["pinned"]  # and it is stable
