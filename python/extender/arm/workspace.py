"""The tool's workspace: a box of (x, z, θ), and the inverse kinematics into joint space."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .pinocchio_arm import PinocchioArm

__all__ = ["Workspace", "inverse_kinematics"]

Array = npt.NDArray[np.float64]
_AXES = ("x", "z", "theta")


@dataclass(frozen=True)
class Workspace:
    """A box of the tool's (x, z, θ), m, m, rad (the config's ``[workspace]``).

    Examples
    --------
    >>> w = Workspace.from_table({"x": [0.4, 0.6], "z": [-0.1, 0.1], "theta": [-0.3, -0.1]})
    >>> w.contains([0.5, 0.0, -0.2]), w.contains([0.7, 0.0, -0.2])
    (True, False)
    """

    lower: Array
    upper: Array

    @classmethod
    def from_table(cls, table: dict[str, Any], where: str = "[workspace]") -> Workspace:
        """Read ``x``, ``z``, ``theta`` = [lower, upper] each; ``where`` names the source."""
        lo, hi = [], []
        for ax in _AXES:
            v: Any = table.get(ax)
            ok = isinstance(v, list) and len(v) == 2
            ok = ok and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
            if not ok or not (np.all(np.isfinite(v)) and float(v[0]) < float(v[1])):
                raise ValueError(
                    f"{where} {ax} is {v!r}; expected [lower, upper] finite with lower < upper "
                    "(m for x and z, rad for theta)"
                )
            lo.append(float(v[0]))
            hi.append(float(v[1]))
        return cls(np.array(lo), np.array(hi))

    def contains(self, task: npt.ArrayLike, tol: float = 1e-9) -> bool:
        """Whether a tool pose (x, z, θ) is in the box."""
        t = np.asarray(task, float)
        return bool(np.all(t >= self.lower - tol) and np.all(t <= self.upper + tol))

    def sample(self, n: int, seed: int) -> Array:
        """``n`` seeded uniform tool poses in the box, (n, 3)."""
        rng = np.random.default_rng(seed)
        return self.lower + (self.upper - self.lower) * rng.random((n, len(_AXES)))


def inverse_kinematics(
    arm: PinocchioArm, target: npt.ArrayLike, q_start: npt.ArrayLike, tol: float = 1e-10
) -> Array:
    """The joint angles (rad) that put the tool at ``target`` (x, z, θ), by Newton's
    method from ``q_start`` (so on its elbow branch).

    Hand-written: pinocchio has no inverse kinematics; for a square, well-conditioned
    planar Jacobian a few Newton steps converge quadratically.

    Raises
    ------
    ValueError
        When Newton does not converge (the target out of reach or at a singularity).

    Examples
    --------
    >>> import pytest; _ = pytest.importorskip("pinocchio")
    >>> arm = PinocchioArm("examples/arm3.urdf")
    >>> q0 = [0.8, -1.6, 0.6]
    >>> target = arm.tool_pose(q0) + [0.05, 0.0, 0.0]  # 5 cm along x
    >>> q = inverse_kinematics(arm, target, q0)
    >>> bool(np.allclose(arm.tool_pose(q), target, atol=1e-9)), q.round(3).tolist()
    (True, [0.684, -1.36, 0.477])
    """
    goal = np.asarray(target, float)
    q = np.array(q_start, dtype=float)
    for _ in range(30):
        err = goal - arm.tool_pose(q)
        if np.linalg.norm(err) < tol:
            return q
        q = q + np.linalg.lstsq(arm.jacobian(q), err, rcond=None)[0]
    raise ValueError(
        f"target is {goal.tolist()}; expected a tool pose (x, z, θ) the arm reaches from "
        f"{np.asarray(q_start).tolist()} (Newton did not converge: out of reach or singular)"
    )
