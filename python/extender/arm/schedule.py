"""The schedule's verification: each controller on the region where the runtime holds it.

The runtime holds the controller of the design pose nearest the arm (Euclidean in q, rad;
:func:`extender.arm.design.write_arm_model`'s rule ``"nearest"``) and, with a hysteresis
margin h, keeps it until another pose is nearer by more than h. So controller i is active
on its **widened Voronoi cell**

    C_i = {q in the workspace : |q − p_i| ≤ min_j |q − p_j| + h},

and that whole set, not only p_i, is what it must hold. The workspace is the config's
``[workspace]`` box of the tool's (x, z, θ) (m, m, rad), mapped into joint space by the
inverse kinematics on the nominal pose's elbow branch. In each cell the check samples
(seeded, counts from the config's ``[verify]``):

- **boundary points**: for each neighbour j, cell points moved along p_j − p_i onto the
  widened boundary |q − p_i| − |q − p_j| = h (the distance difference grows
  monotonically along that direction, so a bisection finds it), kept where they are in the
  workspace and no third pose takes them;
- **interior points**: the cell's candidate farthest from p_i and seeded others.

At each point the arm is linearized (pinocchio, as the design is: the problem's
:meth:`~extender.arm.ArmProblem.generalized_plant` at that q) and the cell's controller
checked: the 1 kHz sampled loop's spectral radius (< 1), the continuous nominal loop's
stability and the robust stability margin, 1 / peak μ of the loop's uncertainty channels
(the actuators' ``ultidyn`` and the k_e disk, the design's uncertainty) on the design's
verification grid. The worst point of each cell, and the next one if the grid puts it
within 3 % of 1, are then certified by :func:`~extender.robust.robstab` (its lower bound,
polished between grid points). A cell passes when every point's sampled loop is stable
and the least certified robstab lower bound is ≥ 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import control as ct
import numpy as np
import numpy.typing as npt

from .. import analysis
from .. import uncertain as U
from ..blas import single_threaded
from ..robust import mu_sweep, robstab
from ..robust.generalized import musyn_arguments
from .problem import ArmProblem, N
from .workspace import Workspace, inverse_kinematics

__all__ = ["CellCheck", "ScheduleCheck", "verify_schedule"]

Array = npt.NDArray[np.float64]
#: The runtime's period, s (the sampled loop's).
DT = 1e-3


@dataclass(frozen=True)
class CellCheck:
    """One controller on its cell.

    Attributes
    ----------
    index : int
        The schedule's index of the pose (and controller).
    pose : list of float
        The design pose, rad.
    points : int
        Points checked (boundary + interior).
    boundary_points : int
        Of those, on the widened boundary.
    worst_pose : list of float
        The point of least margin, rad.
    worst_margin : float
        Its robust stability margin 1 / peak μ on the grid (0: a loop unstable at that q).
    worst_robstab : float
        :func:`~extender.robust.robstab`'s lower bound at the worst point (0: unstable).
    worst_radius : float
        The largest 1 kHz sampled loop spectral radius over the points.
    worst_distance : float
        The worst point's distance from the pose, rad.
    checked : numpy.ndarray
        Every point checked, (points, 3), rad: the boundary points first.
    margins : numpy.ndarray
        Their grid margins 1 / peak μ (0: unstable), in the same order.
    """

    index: int
    pose: list[float]
    points: int
    boundary_points: int
    worst_pose: list[float]
    worst_margin: float
    worst_robstab: float
    worst_radius: float
    worst_distance: float
    checked: Array = field(default_factory=lambda: np.zeros((0, N)), repr=False)
    margins: Array = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def passed(self) -> bool:
        """Every sampled loop stable and the worst point's robstab lower bound ≥ 1."""
        return bool(self.worst_radius < 1.0 and self.worst_robstab >= 1.0)


@dataclass(frozen=True)
class ScheduleCheck:
    """:func:`verify_schedule`'s result: one :class:`CellCheck` per pose."""

    cells: list[CellCheck]
    hysteresis: float
    candidates: int
    seed: int

    @property
    def passed(self) -> bool:
        """Whether every cell passes."""
        return all(c.passed for c in self.cells)

    @property
    def failing(self) -> list[CellCheck]:
        """The cells that do not pass."""
        return [c for c in self.cells if not c.passed]


def _joint_samples(prob: ArmProblem, ws: Workspace, n: int, seed: int) -> Array:
    """The workspace's seeded samples in joint space (the nominal pose's elbow branch)."""
    arm, q0 = prob.arm, prob.poses[0]
    lo = np.asarray(arm.model.lowerPositionLimit, float)
    hi = np.asarray(arm.model.upperPositionLimit, float)
    qs = []
    for t in ws.sample(n, seed):
        q = inverse_kinematics(arm, t, q0)
        if np.any(q < lo) or np.any(q > hi):
            raise ValueError(
                f"[workspace] holds the tool pose {t.round(4).tolist()}, reached at q = "
                f"{q.round(3).tolist()} rad outside the joint limits; expected a workspace "
                "inside the joint limits"
            )
        qs.append(q)
    return np.array(qs)


def _boundary_point(q: Array, pi: Array, pj: Array, h: float) -> Array:
    """q moved along pj − pi onto |q − pi| − |q − pj| = h (bisection; monotone along it)."""
    u = (pj - pi) / np.linalg.norm(pj - pi)

    def f(t: float) -> float:
        p = q + t * u
        return float(np.linalg.norm(p - pi) - np.linalg.norm(p - pj) - h)

    span = float(np.linalg.norm(pj - pi))
    a, b = -2.0 * span, 2.0 * span
    for _ in range(60):
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) < 0.0 else (a, m)
    return q + 0.5 * (a + b) * u


def _cell_points(
    prob: ArmProblem, ws: Workspace, qs: Array, i: int, h: float, n_in: int, n_bd: int, seed: int
) -> tuple[Array, int]:
    """Cell i's boundary points (per neighbour) and interior points; (points, boundary count)."""
    pts, neighbours = _tagged_cell_points(prob, ws, qs, i, h, n_in, n_bd, seed)
    return pts, len(neighbours)


def _tagged_cell_points(
    prob: ArmProblem, ws: Workspace, qs: Array, i: int, h: float, n_in: int, n_bd: int, seed: int
) -> tuple[Array, list[int]]:
    """:func:`_cell_points` with the neighbour j of each boundary point (the points where
    the runtime switches i → j): (points, neighbours of the first len(neighbours))."""
    poses = prob.poses
    d = np.linalg.norm(qs[:, None, :] - poses[None, :, :], axis=2)
    order = np.argsort(d, axis=1)
    mine = np.flatnonzero(order[:, 0] == i)
    rng = np.random.default_rng(seed + i)
    bd: list[Array] = []
    tags: list[int] = []
    for j in range(len(poses)):
        near = mine[order[mine, 1] == j] if j != i else mine[:0]
        got = 0
        for k in rng.permutation(near)[: 4 * n_bd]:  # a few tries: some land off the box
            if got == n_bd:
                break
            p = _boundary_point(qs[k], poses[i], poses[j], h)
            dp = np.linalg.norm(poses - p, axis=1)
            if dp[i] <= dp.min() + h + 1e-9 and ws.contains(prob.arm.tool_pose(p)):
                bd.append(p)
                tags.append(j)
                got += 1
    far = mine[np.argmax(d[mine, i])] if mine.size else None
    inner = [qs[far]] if far is not None else []
    rest = rng.permutation(mine[mine != far])[: max(n_in - 1, 0)]
    inner += [qs[k] for k in rest]
    pts = np.array(bd + inner).reshape(-1, N)
    return pts, tags


def _margin(prob: ArmProblem, q: Array, K: ct.StateSpace, om: Array) -> tuple[float, float]:
    """(robust stability margin 1 / peak μ on ``om`` or 0 if unstable, sampled radius)."""
    usys = replace(prob, poses=np.asarray(q, float)[None, :]).generalized_plant(0)
    P = musyn_arguments(usys, N, N, None)[0]
    rho = float(analysis.sampled_loop_spectral_radius(P, K, N, N, DT))
    if not analysis.closed_loop_stable(P, K, N, N):
        return 0.0, rho
    ucl = U.lft(usys, K)
    Pc, nw, nz = ucl.P, ucl.nw, ucl.nz
    m11 = ct.ss(Pc.A, Pc.B[:, :nw], Pc.C[:nz], Pc.D[:nz, :nw])
    # unpolished: the worst points are certified by robstab after
    peak = float(mu_sweep(m11, np.abs(ucl.blk), om, polish=False).peak_upper)
    return (np.inf if peak <= 0.0 else 1.0 / peak), rho


#: Grid margins below this are certified by robstab too (besides each cell's worst).
_CLOSE = 1.03


def _certify(prob: ArmProblem, q: Array, K: ct.StateSpace, om: Array) -> float:
    """robstab's lower bound at q (0 when the nominal loop is unstable)."""
    usys = replace(prob, poses=np.asarray(q, float)[None, :]).generalized_plant(0)
    return float(robstab(U.lft(usys, K), om).lower)


def _check_cell(
    prob: ArmProblem, i: int, K: ct.StateSpace, pts: Array, nb: int, om: Array
) -> CellCheck:
    """Cell i's points checked on the grid; the worst ones certified by robstab."""
    if not len(pts):  # a cell without workspace points is never active: nothing to hold
        pose = [float(v) for v in prob.poses[i]]
        return CellCheck(i, pose, 0, 0, pose, np.inf, np.inf, 0.0, 0.0)
    checks = [_margin(prob, q, K, om) for q in pts]
    margins = np.array([m for m, _ in checks])
    order = np.argsort(margins)
    # robstab certifies the worst point and the next one if the grid puts it within 3 % of
    # 1 (the grid's peak can miss the true one by a few %: 0.829 on the grid, 0.815
    # certified, at the example's worst corner)
    near = [int(k) for k in order[1:2] if margins[k] < _CLOSE]
    certified = {int(k): _certify(prob, pts[k], K, om) for k in [int(order[0]), *near]}
    k = min(certified, key=lambda j: certified[j])
    return CellCheck(
        i, [float(v) for v in prob.poses[i]], len(pts), nb, [float(v) for v in pts[k]],
        float(margins[k]), float(certified[k]), max(r for _, r in checks),
        float(np.linalg.norm(pts[k] - prob.poses[i])), pts, margins,
    )  # fmt: skip


@single_threaded
def verify_schedule(
    prob: ArmProblem,
    controllers: list[ct.StateSpace],
    workspace: Workspace,
    omega: npt.ArrayLike,
    *,
    hysteresis: float = 0.02,
    candidates: int = 2000,
    interior: int = 8,
    boundary: int = 3,
    seed: int = 25,
) -> ScheduleCheck:
    """Verify each controller of a schedule on its widened Voronoi cell (module doc).

    Parameters
    ----------
    prob : ArmProblem
        The problem; its ``poses`` are the schedule's (the first: the nominal pose).
    controllers : list of control.StateSpace
        One continuous controller per pose (y → u, N m), in the poses' order.
    workspace : Workspace
        The tool's box the schedule must cover.
    omega : array_like
        The frequency grid, rad/s (the design's verification grid).
    hysteresis : float
        The runtime's switching margin h, rad.
    candidates : int
        Seeded uniform workspace samples that define the cells.
    interior, boundary : int
        Interior points per cell; boundary points per neighbouring cell.
    seed : int
        The samples' seed.

    Returns
    -------
    ScheduleCheck

    Examples
    --------
    Two poses (the example's first two, 8 cm apart along x), each with the static
    controller u = −0.5 y, on a box around the cells' common boundary, on a coarse grid:

    >>> import pytest; _ = pytest.importorskip("pinocchio")
    >>> import numpy as np, control as ct
    >>> from dataclasses import replace
    >>> prob = ArmProblem.from_toml("examples/arm3.toml")
    >>> two = replace(prob, poses=prob.poses[[0, 1]])
    >>> ws = Workspace(np.array([0.56, -0.01, -0.21]), np.array([0.62, 0.03, -0.19]))
    >>> K = ct.ss([], [], [], -0.5 * np.eye(3))
    >>> chk = verify_schedule(two, [K, K], ws, np.logspace(-2, 3, 30), candidates=200,
    ...                       interior=2, boundary=1)
    >>> [(c.points, c.boundary_points) for c in chk.cells], chk.passed
    ([(3, 1), (3, 1)], False)
    """
    om = np.asarray(omega, float)
    if len(controllers) != len(prob.poses):
        raise ValueError(
            f"controllers holds {len(controllers)}; expected one per pose ({len(prob.poses)})"
        )
    if not (np.isfinite(hysteresis) and hysteresis >= 0.0):
        raise ValueError(f"hysteresis is {hysteresis!r}; expected a margin >= 0 rad")
    for name, v in (("candidates", candidates), ("interior", interior), ("boundary", boundary)):
        if int(v) != v or v < (1 if name != "boundary" else 0):
            raise ValueError(f"{name} is {v!r}; expected a whole count >= 1")
    qs = _joint_samples(prob, workspace, int(candidates), int(seed))
    cells = []
    for i, K in enumerate(controllers):
        pts, nb = _cell_points(prob, workspace, qs, i, hysteresis, interior, boundary, seed)
        cells.append(_check_cell(prob, i, K, pts, nb, om))
    return ScheduleCheck(cells, float(hysteresis), int(candidates), int(seed))
