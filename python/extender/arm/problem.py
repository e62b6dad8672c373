"""The three-joint extender's μ-synthesis problem: the arm, the person and the
environment at a pose, as an uncertain generalized plant.

The loop is the paper's (Sec. 3, Fig. 12) in joint space: the controller reads
y = τ_h − α f_e + n (N m, one per joint: the person's torque on the arm minus α times the
arm's push on the environment, f_e = −τ_e with τ_e the environment's torque on the arm;
the sign of the paper's f_h − α f_e, Sec. 2.1, and of the one-joint runtime) and commands
the joint torques u (N m). The person holds the handle with the 3 × 3 impedance Z_h and
pushes with an intention f_int = S W_d d (S the ``intention`` scale, W_d a low-pass at
``intention_bandwidth``); the environment is a spring along n whose stiffness k_e is a
complex disk [0, 2 k_0] (one scalar: K_q = k_e (Jᵀn)(Jᵀn)ᵀ is rank one; Sec. 4.2.3).

The paper's weights, per axis: the performance output is the handle's force error
e_p = W_pf S⁻¹ J⁻ᵀ (τ_h − α f_e) (Eq. 12 on each task axis x, z, θ, relative to the
intention's scale S, the scale d carries), so a unit d asks for the paper's 10 % error at
rest on every axis whatever the pose; measured in joint torques instead, the error's
weight would mix N m of a 0.3 m lever with N m of the wrist, and with the old
W_p(0) = 100 against the noise 0.01 N m the nominal problem alone had μ = 1 at ω → 0
(the noise's own floor W_p(0) · noise). The actuators carry the paper's multiplicative
uncertainty u_a = (I + W_f Δ) u (Eq. 10 on each joint), Δ a full 3 × 3 ``ultidyn``.
Gravity is compensated by the runtime (τ = u + g(q)), so ∂g/∂q is not in the loop.

Deviations from the paper, and why: the person's mass and damping are the paper's
nominal values (2.5 kg, 50 N s/m on x and z) but not uncertain (the paper's 20/30/30 %
real parameters, Sec. 4.2.2, would add nine real blocks: D-G-K on 13 × 13 loops, not
attempted), and the stiffness is 200 N/m without the wash-out s/(s + 0.2) (a spring the
person keeps at rest, so a free arm has a static position to linearize about); the
measurement is one (y, the project's reading of Fig. 12), and the force estimator's
filters (Fs, Ef) are not modelled (the arm's estimator is the runtime's, item 6).

**The pose is scheduled** (:mod:`extender.arm.design`): a controller per pose, each
designed and verified with that pose's own model. One controller designed at the first
pose leaves two of the example's five poses unstable, and a cover of the poses by a
multiplicative input uncertainty (ucover-style) does not fit either: the person's
joint-space stiffness Jᵀ K_h J is ill-conditioned (5 N m/rad in θ against 200 N/m in x,
z; condition number 70-420 over the poses), so σ̄(G₀⁻¹(G_i − G₀)) is 0.8 at rest for
poses only ±0.15 rad apart, and a weight that large leaves no room for performance.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import numpy.typing as npt

from .. import uncertain as U
from .impedance import HumanImpedance, contact_stiffness
from .pinocchio_arm import ArmLinearization, PinocchioArm
from .workspace import Workspace

__all__ = ["ArmProblem"]

Array = npt.NDArray[np.float64]
N = 3  # joints and task coordinates


def _diag_tf(gains: Array, num: list[float], den: list[float]) -> ct.StateSpace:
    """diag(g_i · num/den) as one 3 × 3 StateSpace."""
    blocks = [ct.ss(ct.tf([g * c for c in num], den)) for g in gains]
    return ct.append(*blocks)


@dataclass
class ArmProblem:
    """The arm's design problem, read from a TOML file (examples/arm3.toml).

    Examples
    --------
    >>> import pytest; _ = pytest.importorskip("pinocchio")
    >>> from extender.arm import ArmProblem
    >>> prob = ArmProblem.from_toml("examples/arm3.toml")
    >>> usys = prob.generalized_plant()
    >>> usys.blk.tolist()
    [[3, 3], [1, 0]]
    >>> usys.P.input_labels[-3:], usys.P.output_labels[-3:]
    (['u[0]', 'u[1]', 'u[2]'], ['y[0]', 'y[1]', 'y[2]'])
    """

    arm: PinocchioArm
    poses: Array
    human: HumanImpedance
    intention: Array
    intention_bandwidth: float
    k_e: float
    normal: Array
    alpha: float
    weights: dict[str, Any]
    design: dict[str, Any] = field(default_factory=dict)
    #: The tool's box the schedule is verified on (``[workspace]``; None: not declared).
    workspace: Workspace | None = None
    #: The schedule's verification settings (``[verify]``: hysteresis, counts, seed).
    verify: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_toml(cls, path: str | PathLike[str]) -> ArmProblem:
        """Read the design config; ``urdf`` is relative to the file."""
        p = Path(path)
        doc = tomllib.loads(p.read_text())

        def get(table: dict[str, Any], key: str, where: str) -> Any:
            if key not in table:
                raise ValueError(f"{p}: [{where}] has no {key!r}; expected it (examples/arm3.toml)")
            return table[key]

        h, e, w = (get(doc, k, "top level") for k in ("human", "environment", "weights"))
        poses = np.asarray(get(doc, "poses", "top level"), float)
        if poses.ndim != 2 or poses.shape[1] != N or not np.all(np.isfinite(poses)):
            raise ValueError(f"{p}: poses has shape {poses.shape}; expected (P, {N}) finite rad")
        alpha = float(get(doc, "alpha", "top level"))
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"{p}: alpha is {alpha}; expected 0 < alpha <= 1")
        arm = PinocchioArm(p.parent / get(doc, "urdf", "top level"), tool=doc.get("tool", "tool"))
        if arm.dof != N:
            raise ValueError(f"{p}: the URDF has {arm.dof} joints; this problem needs {N}")
        return cls(
            arm=arm,
            poses=poses,
            human=HumanImpedance(
                M=np.diag(get(h, "mass", "human")),
                D=np.diag(get(h, "damping", "human")),
                K=np.diag(get(h, "stiffness", "human")),
            ),
            intention=np.asarray(get(h, "intention", "human"), float),
            intention_bandwidth=float(get(h, "intention_bandwidth", "human")),
            k_e=float(get(e, "stiffness", "environment")),
            normal=np.asarray(get(e, "normal", "environment"), float),
            alpha=alpha,
            weights=_weights(p, w),
            design=dict(doc.get("design", {})),
            workspace=(
                Workspace.from_table(doc["workspace"], f"{p}: [workspace]")
                if "workspace" in doc
                else None
            ),
            verify=dict(doc.get("verify", {})),
        )

    def linearization(self, pose: int = 0) -> ArmLinearization:
        """The arm at rest at pose ``pose`` (gravity held)."""
        return self.arm.linearize(self.poses[pose])

    def arm_and_person(self, pose: int = 0) -> ct.StateSpace:
        """The arm held by the person at a pose: inputs (u_a, w, τ_e), outputs (q, τ_h).

        (M + M_hq) q̈ + (D + D_hq) q̇ + K_hq q = u_a + w + τ_e (gravity compensated by the
        runtime, τ = u_a + g(q)) with the person's
        impedance in joint space (Jᵀ Z_h J), w = Jᵀ f_int, and the person's joint torque
        τ_h = w − (M_hq q̈ + D_hq q̇ + K_hq q); states (q, q̇).
        """
        lin = self.linearization(pose)
        Mh, Dh, Kh = self.human.joint_space(lin.J)
        Mt_inv = np.linalg.inv(lin.M + Mh)
        # gravity is compensated by the runtime (τ = u + g(q), the Rust model's g), so its
        # stiffness ∂g/∂q is not in the loop the controller sees
        Dt, Kt = lin.D + Dh, Kh
        Z, I3 = np.zeros((N, N)), np.eye(N)
        # q̈ = Mt⁻¹ (u_a + w + τ_e − Dt q̇ − Kt q)
        acc_x = np.hstack([-Mt_inv @ Kt, -Mt_inv @ Dt])
        acc_u = np.hstack([Mt_inv, Mt_inv, Mt_inv])
        A = np.vstack([np.hstack([Z, I3]), acc_x])
        B = np.vstack([np.zeros((N, 3 * N)), acc_u])
        C = np.vstack([np.hstack([I3, Z]), -Mh @ acc_x - np.hstack([Kh, Dh])])
        D = np.vstack([np.zeros((N, 3 * N)), np.hstack([Z, I3, Z]) - Mh @ acc_u])
        return ct.ss(A, B, C, D)

    def input_weight(self) -> ct.StateSpace:
        """W_f: the actuators' relative uncertainty (the paper's Eq. 10, per joint), the
        config's ``actuator_num`` / ``actuator_den`` (dimensionless; 10 % at rest, 1 near
        1.9 krad/s, 100 far above), SISO; the plant uses it on each joint."""
        return _weight(self.weights, "actuator")

    def performance_weight(self) -> ct.StateSpace:
        """W_pf: the force error's weight (the paper's Eq. 12, per task axis), the config's
        ``performance_num`` / ``performance_den`` (dimensionless; 10 at rest: a 10 % error
        of the intention)."""
        return _weight(self.weights, "performance")

    def generalized_plant(self, pose: int = 0) -> U.UncertainPlant:
        """The uncertain generalized plant at pose ``pose`` (an index of :attr:`poses`):
        inputs (d, n, u), outputs (e_p, e_u, y), blocks [[3, 3] actuators, [1, 0] k_e];
        u = K y (docs/conventions.md).

        The controller's channels are joint torques (y = τ_h − α f_e + n, u, N m); the
        performance is the paper's, per task axis: e_p = W_pf S⁻¹ J⁻ᵀ (τ_h − α f_e), the
        handle's force error (N, N, N m; Eq. 12) relative to the intention's scale S
        (``intention``), the same scale that d carries (f_int = S W_d d).
        """
        Wf = self.input_weight()
        lin = self.linearization(pose)
        c = lin.J.T @ np.array([self.normal[0], self.normal[1], 0.0])  # δx_n = cᵀ δq
        contact_stiffness(self.k_e, self.normal)  # validates k_e and the normal
        to_task = np.diag(1.0 / self.intention) @ _inverse_transpose(lin.J, self.poses[pose])
        Wp = ct.append(*[self.performance_weight()] * N)
        Wd = _diag_tf(self.intention, [1.0], [1.0 / self.intention_bandwidth, 1.0])
        k_e = U.ucomplex("k_e", self.k_e, percent=100)
        din = U.ultidyn("din", (N, N))
        vec = U.vector
        parts = [
            U.named(
                self.arm_and_person(pose),
                vec("ua", N) + vec("w", N) + vec("te", N),
                vec("q", N) + vec("th", N),
            ),
            U.named(ct.append(Wf, Wf, Wf), "u", "zi"),
            din.block(vec("zi", N), vec("pi", N)),
            U.combine("ua", {"u": 1.0, "pi": 1.0}, size=N),
            U.combine("xn", {"q": c.reshape(1, N)}),
            k_e.block("xn", "fn"),
            U.combine("te", {"fn": -c.reshape(N, 1)}, size=N),
            U.named(Wd, "d", "fint"),
            U.combine("w", {"fint": lin.J.T}, size=N),
            # τ_e is the environment's torque on the arm, f_e = −τ_e the arm's push on it:
            # the paper's error f_h − α f_e (Sec. 2.1) is τ_h + α τ_e
            U.combine("err", {"th": 1.0, "te": self.alpha}, size=N),
            U.combine("ferr", {"err": to_task}, size=N),
            U.named(Wp, "ferr", "e_p"),
            U.combine("e_u", {"u": self.weights["effort"]}, size=N),
            U.combine("y", {"err": 1.0, "n": self.weights["noise"]}, size=N),
        ]
        return U.assemble(parts, inputs=["d", "n", "u"], outputs=["e_p", "e_u", "y"])


def _inverse_transpose(J: Array, q: Array) -> Array:
    """J⁻ᵀ (task forces from joint torques), refused at a singular pose."""
    if np.linalg.cond(J) > 1e8:
        raise ValueError(
            f"pose {q.tolist()} is singular (cond J = {np.linalg.cond(J):.3g}); expected a "
            "pose where the tool's Jacobian is invertible"
        )
    return np.asarray(np.linalg.inv(J.T), dtype=np.float64)


def _weight(weights: dict[str, Any], name: str) -> ct.StateSpace:
    """The weight ``name`` of the config's [weights]: ``name_num`` / ``name_den``."""
    num, den = weights[f"{name}_num"], weights[f"{name}_den"]
    return ct.ss(ct.tf(num, den))


#: The [weights] keys: scalars, and the transfer functions' coefficients (descending s).
_SCALARS = ("effort", "noise")
_TFS = ("actuator", "performance")


def _weights(path: Path, table: dict[str, Any]) -> dict[str, Any]:
    """[weights] checked: finite scalars > 0, and stable, proper weights (num, den)."""
    out: dict[str, Any] = {}
    for key in _SCALARS:
        v = table.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"{path}: [weights] {key} is {v!r}; expected a finite number > 0")
        out[key] = float(v)
    for name in _TFS:
        num, den = (table.get(f"{name}_{part}") for part in ("num", "den"))
        ok = all(
            isinstance(c, list) and c and all(isinstance(x, (int, float)) for x in c)
            for c in (num, den)
        )
        if not ok or len(num) > len(den) or float(den[0]) == 0.0:  # type: ignore[arg-type,index]
            raise ValueError(
                f"{path}: [weights] {name}_num, {name}_den are {num!r}, {den!r}; expected "
                "the coefficients (descending powers of s) of a proper transfer function"
            )
        poles = np.roots(np.asarray(den, float))
        if not np.all(np.isfinite(poles)) or np.any(poles.real >= 0):
            raise ValueError(
                f"{path}: [weights] {name}_den is {den!r} (poles {poles.round(6).tolist()}); "
                "expected a stable weight (every pole in the left half plane)"
            )
        out[f"{name}_num"] = [float(x) for x in num]  # type: ignore[union-attr]
        out[f"{name}_den"] = [float(x) for x in den]  # type: ignore[union-attr]
    return out
