"""The schedule's verification (extender.arm.schedule) on a cheap case: two poses of
examples/arm3.toml, their design-arm controllers (tests/data/arm3_controller_pose{0,1}.json,
written by ``extender design-arm --config examples/arm3.toml``), a small box around their
cells' common boundary and a coarse grid.

What is checked independently of the code under test:

- the cells' geometry by brute force: every boundary point lies on the widened boundary
  |q − p_i| − |q − p_j| = h (to 1e-9 rad: a 60-step bisection on a 0.5 rad bracket
  resolves far below that), in the workspace (pinocchio's forward kinematics), and every
  checked point is in its widened cell;
- a passing cell's worst point by sampling: 30 seeded draws of the actuators' Δ and k_e
  on the disk, every continuous closed loop stable (a robust stability margin ≥ 1 implies
  it for every Δ of norm ≤ 1), and its 1 kHz loop stable by a separate discretisation
  (scipy's ZOH for the plant, bilinear for the controller, the loop closed by hand);
- a failing cell: a static gain that destabilises the sampled loop is found, by the same
  scipy loop, to have a pole outside the unit circle at the reported worst point.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import control as ct
import numpy as np
import pytest

pytest.importorskip("pinocchio")

from extender import load_controller  # noqa: E402
from extender import uncertain as U  # noqa: E402
from extender.arm import ArmProblem  # noqa: E402
from extender.arm.schedule import ScheduleCheck, verify_schedule  # noqa: E402
from extender.arm.workspace import Workspace, inverse_kinematics  # noqa: E402
from extender.robust.generalized import musyn_arguments  # noqa: E402
from extender.uncertain_ops import usample  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "arm3.toml"
DATA = ROOT / "tests" / "data"
#: A box of the tool's (x, z, θ) around the boundary between poses 0 and 1 (8 cm apart).
BOX = Workspace(np.array([0.56, -0.01, -0.21]), np.array([0.62, 0.03, -0.19]))
OMEGA = np.concatenate([[0.0], np.logspace(-3, 4, 40)])
H = 0.02


@pytest.fixture(scope="module")
def two() -> ArmProblem:
    prob = ArmProblem.from_toml(CONFIG)
    return replace(prob, poses=prob.poses[[0, 1]])


def _designed(i: int) -> ct.StateSpace:
    return ct.ss(*load_controller(DATA / f"arm3_controller_pose{i}.json").continuous)


@pytest.fixture(scope="module")
def mixed(two: ArmProblem) -> ScheduleCheck:
    """Pose 0's designed controller; at pose 1 a static gain u = −1.5 y (unstable)."""
    bad = ct.ss([], [], [], -1.5 * np.eye(3))
    return verify_schedule(
        two, [_designed(0), bad], BOX, OMEGA, hysteresis=H, candidates=150, interior=2,
        boundary=1, seed=3,
    )  # fmt: skip


def _scipy_sampled_radius(prob: ArmProblem, q: np.ndarray, K: ct.StateSpace) -> float:
    """The 1 kHz loop's spectral radius, discretised and closed by hand with scipy."""
    from scipy.signal import cont2discrete

    usys = replace(prob, poses=q[None, :]).generalized_plant(0)
    P = musyn_arguments(usys, 3, 3, None)[0]
    Ap, Bp, Cp, Dp = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    Bu, Cy, Dyu = Bp[:, -3:], Cp[-3:, :], Dp[-3:, -3:]
    Ap, Bu, Cy, Dyu, _ = cont2discrete((Ap, Bu, Cy, Dyu), 1e-3, method="zoh")
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(m, float)) for m in (K.A, K.B, K.C, K.D))
    if K.nstates:
        Ak, Bk, Ck, Dk, _ = cont2discrete((Ak, Bk, Ck, Dk), 1e-3, method="bilinear")
    nk = Ak.shape[0] if K.nstates else 0
    # u = Ck xk + Dk y, y = Cy xp + Dyu u  ⇒  u = (I − Dk Dyu)⁻¹ (Dk Cy xp + Ck xk)
    L = np.linalg.inv(np.eye(3) - Dk @ Dyu)
    u_x = np.hstack([L @ Dk @ Cy, L @ Ck if nk else np.zeros((3, 0))])
    y_x = np.hstack([Cy, np.zeros((3, nk))]) + Dyu @ u_x
    A = np.hstack([Ap, np.zeros((Ap.shape[0], nk))]) + Bu @ u_x  # the plant's rows
    if nk:  # the controller's rows
        A = np.vstack([A, np.hstack([np.zeros((nk, Ap.shape[0])), Ak]) + Bk @ y_x])
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def test_cells_geometry_by_brute_force(two: ArmProblem, mixed: ScheduleCheck) -> None:
    assert [c.points for c in mixed.cells] == [3, 3]
    assert [c.boundary_points for c in mixed.cells] == [1, 1]
    for c in mixed.cells:
        i, j = c.index, 1 - c.index
        d = np.linalg.norm(c.checked[:, None, :] - two.poses[None, :, :], axis=2)
        # every point in its widened cell, and in the box
        assert np.all(d[:, i] <= d.min(axis=1) + H + 1e-9)
        assert all(BOX.contains(two.arm.tool_pose(q)) for q in c.checked)
        # the boundary point on |q − p_i| − |q − p_j| = h
        assert abs(d[0, i] - d[0, j] - H) < 1e-9
        assert c.checked.shape == (3, 3) and c.margins.shape == (3,)


def test_a_passing_cell_holds_under_sampled_uncertainty(
    two: ArmProblem, mixed: ScheduleCheck
) -> None:
    cell = mixed.cells[0]
    assert cell.passed and 1.0 <= cell.worst_robstab <= cell.worst_margin * 1.001
    q, K = np.array(cell.worst_pose), _designed(0)
    assert _scipy_sampled_radius(two, q, K) < 1.0
    usys = replace(two, poses=q[None, :]).generalized_plant(0)
    samples, _ = usample(U.lft(usys, K), 30, seed=7)
    worst = max(float(np.linalg.eigvals(s.A).real.max()) for s in samples)
    assert worst < 0.0, worst


def test_a_failing_cell_is_reported_with_its_unstable_point(
    two: ArmProblem, mixed: ScheduleCheck
) -> None:
    assert not mixed.passed and [c.index for c in mixed.failing] == [1]
    cell = mixed.cells[1]
    assert cell.worst_radius > 1.0 and cell.worst_robstab == 0.0
    bad = ct.ss([], [], [], -1.5 * np.eye(3))
    assert _scipy_sampled_radius(two, np.array(cell.worst_pose), bad) > 1.0


def test_same_seed_same_points(two: ArmProblem) -> None:
    from extender.arm.schedule import _cell_points, _joint_samples

    a = _joint_samples(two, BOX, 50, 11)
    b = _joint_samples(two, BOX, 50, 11)
    assert np.array_equal(a, b)
    pa, _ = _cell_points(two, BOX, a, 0, H, 2, 1, 11)
    pb, _ = _cell_points(two, BOX, b, 0, H, 2, 1, 11)
    assert np.array_equal(pa, pb)


def test_inverse_kinematics_round_trip_and_refusal(two: ArmProblem) -> None:
    arm, q0 = two.arm, two.poses[0]
    for t in BOX.sample(5, 1):
        q = inverse_kinematics(arm, t, q0)
        assert np.allclose(arm.tool_pose(q), t, atol=1e-9)
    with pytest.raises(ValueError, match="target is .* out of reach"):
        inverse_kinematics(arm, [1.0, 0.0, 0.0], q0)  # 1 m: beyond the 0.74 m reach


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"x": [0.6, 0.4], "z": [0, 1], "theta": [0, 1]}, "x is .* lower < upper"),
        ({"x": [0.4, 0.6], "z": [0, 1]}, "theta is None"),
        ({"x": [0.4, 0.6], "z": [0, "a"], "theta": [0, 1]}, "z is"),
    ],
)
def test_bad_workspace(table: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Workspace.from_table(table)


def test_bad_arguments(two: ArmProblem) -> None:
    K = _designed(0)
    with pytest.raises(ValueError, match="controllers holds 1; expected one per pose"):
        verify_schedule(two, [K], BOX, OMEGA)
    with pytest.raises(ValueError, match="hysteresis is -0.1"):
        verify_schedule(two, [K, K], BOX, OMEGA, hysteresis=-0.1)
    with pytest.raises(ValueError, match="candidates is 0"):
        verify_schedule(two, [K, K], BOX, OMEGA, candidates=0)
    outside = Workspace(np.array([0.0, 0.5, -3.0]), np.array([0.05, 0.6, -2.9]))
    with pytest.raises(ValueError, match=r"\[workspace\] holds|target is"):
        verify_schedule(two, [K, K], outside, OMEGA, candidates=5)
