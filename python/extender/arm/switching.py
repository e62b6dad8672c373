"""The schedule's switch itself: the two controllers' 1 kHz loops and the runtime's reset.

The runtime (``crates/extender-core/src/arm_loop/schedule.rs``) holds the controller of
the design pose nearest the measured q (Euclidean, rad) and switches i → j when
|q − p_i| − |q − p_j| > h (the hysteresis margin, 0.02 rad). The switch is bumpless: the
incoming controller's state is set so that its output continues the outgoing one's,

    x_j = C_j⁺ (u_i − D_j y),   u_i = C_i x_i + D_i y,

and the plant's state is untouched. On the closed-loop state z = (x_p, x_K) that is a
linear **reset map** R_ij: x_p ↦ x_p, x_K ↦ C_j⁺ (C_i x_i + (D_i − D_j) y(z)).

For each pair of neighbouring cells, at the boundary points
:func:`~extender.arm.schedule.verify_schedule` samples (where the switch happens), the
arm is linearized there and frozen (the same generalized plant, its u → y channel sampled
by ZOH at 1 kHz as :func:`~extender.analysis.sampled_loop_spectral_radius` does) and
closed with each controller's discrete realisation (the file's matrices, what the
runtime runs): A_i, A_j. Then:

(a) **The dwell the hysteresis enforces** (:func:`hysteresis_dwell`). With
    f(q) = |q − p_i| − |q − p_j|, the switch i → j needs f > h and the switch back f < −h,
    so f must change by more than 2h. Its gradient is the difference of two unit vectors,
    ‖∇f‖ ≤ 2, so |df/dt| ≤ 2‖dq/dt‖ ≤ 2‖v‖ with v the URDF's joint velocity limits
    (rad/s). The dwell between the two switches is therefore longer than
    2h / (2‖v‖) = h / ‖v‖ s, i.e. at least N_min = ⌊h / (‖v‖ dt)⌋ + 1 samples. The runtime
    does not enforce the velocity limits (it trips on the position limits only): N_min
    holds as long as the joints stay within their rated velocities. It bounds the
    back-and-forth between two cells only: i → j → k with a third pose has no such bound.

(b) **The two-switch cycle** (:func:`dwell_certificate`): the spectral radius of the
    monodromy A_i^n R_ji A_j^m R_ij (dwell m in j, then n in i) for n, m ≥ N_min on a grid
    up to ``bound``, and a sufficient certificate for every sequence of dwells ≥ N_d.
    Per-mode Lyapunov functions V_i(x) = xᵀ P_i x, A_iᵀ P_i A_i − P_i = −I
    (``scipy.linalg.solve_discrete_lyapunov``), are nonincreasing along mode i. The
    classic bound (V_i(A_i x) ≤ γ_i V_i(x), V_j(R_ij x) ≤ μ_ij V_i(x), stable when
    μ_ij μ_ji (γ_i γ_j)^N < 1) is useless here: every loop has closed-loop modes near
    −0.001 rad/s (controller states, nearly invisible to the plant), so γ ≈ 1 − 1e-6 and
    N grows to millions of samples. The reset, though, maps those modes to nearly zero
    (x_j lies in the range of C_jᵀ), so the certificate folds the dwell into the jump:
    μ_ij(N) = max V_j(R_ij A_i^N x) / V_i(x). For a dwell n ≥ N,
    V_j(R_ij A_i^n x) ≤ μ_ij(N) V_i(A_i^{n−N} x) ≤ μ_ij(N) V_i(x), so each back-and-forth
    cycle shrinks V_i by μ_ij(N) μ_ji(N): N_d is the least N with that product < 1
    (μ(N) is nonincreasing in N, so a bisection finds it). It certifies exponential
    stability of the frozen pair under any switching between i and j with every dwell
    ≥ N_d; it says nothing about a third cell or a moving plant.

A pair is **certified** when N_min ≥ N_d at every point; otherwise, if every sampled
cycle radius is < 1, periodic back-and-forth switching at every sampled dwell pair is
stable but aperiodic switching with dwells in [N_min, N_d) is not certified.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import numpy.typing as npt
import scipy.linalg as sla

from ..blas import single_threaded
from ..export import discretize, load_controller
from ..robust.generalized import musyn_arguments
from .problem import ArmProblem, N
from .schedule import DT, _joint_samples, _tagged_cell_points

__all__ = [
    "DwellCertificate",
    "PairSwitching",
    "SwitchingCheck",
    "dwell_certificate",
    "hysteresis_dwell",
    "verify_switching",
]

Array = npt.NDArray[np.float64]
Matrices = tuple[Array, Array, Array, Array]


def hysteresis_dwell(velocity: npt.ArrayLike, hysteresis: float = 0.02, dt: float = DT) -> int:
    """The least samples between a switch i → j and the switch back (module doc, (a)).

    Parameters
    ----------
    velocity : array_like
        The joints' velocity limits, rad/s (the URDF's ``<limit velocity>``).
    hysteresis : float
        The runtime's margin h, rad.
    dt : float
        The sample period, s.

    Returns
    -------
    int
        N_min = ⌊h / (‖v‖ dt)⌋ + 1: the distance difference must move by more than 2h at
        no more than 2‖v‖ rad/s.

    Examples
    --------
    The example arm's limits (2.5, 3, 4) rad/s: ‖v‖ = 5.59 rad/s, h / ‖v‖ = 3.6 ms.

    >>> hysteresis_dwell([2.5, 3.0, 4.0], 0.02, 1e-3)
    4
    """
    v = np.asarray(velocity, float).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0.0):
        raise ValueError(f"velocity is {v.tolist()}; expected finite joint limits > 0 rad/s")
    if not (math.isfinite(hysteresis) and hysteresis >= 0.0):
        raise ValueError(f"hysteresis is {hysteresis!r}; expected a margin >= 0 rad")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt is {dt!r}; expected a sample period > 0 s")
    return int(math.floor(hysteresis / (float(np.linalg.norm(v)) * dt))) + 1


@dataclass(frozen=True)
class DwellCertificate:
    """:func:`dwell_certificate`'s result for one frozen pair (i, j).

    Attributes
    ----------
    n_min : int
        The dwell the switching rule enforces, samples.
    n_dwell : float
        N_d: the least N with μ_ij(N) μ_ji(N) < 1 (inf: none up to ``bound``, or a loop
        unstable).
    n_dwell_classic : float
        The classic bound's N (one-step decay γ and jump factor μ; inf if a loop is
        unstable).
    cycle_radius : float
        The largest spectral radius of A_i^n R_ji A_j^m R_ij on the grid, n, m ≥ n_min.
    cycle_at : tuple of int
        Its (n, m).
    jump : tuple of float
        The one-step jump factors (μ_ij, μ_ji) of the classic bound.
    decay : tuple of float
        The one-step decay factors (γ_i, γ_j) of the classic bound.
    """

    n_min: int
    n_dwell: float
    n_dwell_classic: float
    cycle_radius: float
    cycle_at: tuple[int, int]
    jump: tuple[float, float]
    decay: tuple[float, float]

    @property
    def certified(self) -> bool:
        """Whether the enforced dwell reaches the certificate's: n_min ≥ N_d."""
        return bool(self.n_min >= self.n_dwell)


def _check_square(name: str, A: Any) -> Array:
    a = np.asarray(A, float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has shape {a.shape}; expected a finite square matrix")
    return a


def _lyapunov_factor(A: Array) -> Array | None:
    """Lᵀ with P = L Lᵀ, Aᵀ P A − P = −I (None when A is not Schur stable)."""
    if A.shape[0] == 0:
        return np.zeros((0, 0))
    if float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0:
        return None
    P = sla.solve_discrete_lyapunov(A.T, np.eye(A.shape[0]))
    return np.linalg.cholesky(0.5 * (P + P.T)).T


def _gain(X: Array, Lin: Array, Lout: Array) -> float:
    """max V_out(X x) / V_in(x) = ‖L_outᵀ X L_in⁻ᵀ‖₂²."""
    if X.size == 0:
        return 0.0
    Y = np.linalg.solve(Lin.T, (Lout @ X).T).T  # (L_outᵀ X) (L_inᵀ)⁻¹
    return float(np.linalg.norm(Y, 2) ** 2)


def _classic(Ai: Array, Aj: Array, Rij: Array, Rji: Array, Li: Array, Lj: Array) -> tuple:
    gi, gj = _gain(Ai, Li, Li), _gain(Aj, Lj, Lj)
    mij, mji = _gain(Rij, Li, Lj), _gain(Rji, Lj, Li)
    prod = mij * mji
    if prod < 1.0:
        n = 1.0
    elif gi * gj <= 0.0:
        n = 1.0
    else:
        n = float(math.floor(math.log(prod) / -math.log(gi * gj)) + 1)
    return n, (mij, mji), (gi, gj)


def _n_step_dwell(Ai: Array, Aj: Array, Rij: Array, Rji: Array, Li: Array, Lj: Array,
                  bound: int) -> float:  # fmt: skip
    """The least N ≤ bound with μ_ij(N) μ_ji(N) < 1 (inf: none); μ(N) is nonincreasing."""

    def ok(n: int) -> bool:
        mij = _gain(Rij @ np.linalg.matrix_power(Ai, n), Li, Lj)
        mji = _gain(Rji @ np.linalg.matrix_power(Aj, n), Lj, Li)
        return mij * mji < 1.0

    if not ok(bound):
        return math.inf
    lo, hi = 0, bound  # ok(hi), and N = 0 is not a dwell
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return float(hi)


def _cycle_grid(n_min: int, bound: int, exhaustive: int) -> list[int]:
    """Every dwell from n_min for ``exhaustive`` samples, then log-spaced up to bound."""
    head = list(range(n_min, min(n_min + exhaustive, bound + 1)))
    tail = np.geomspace(max(n_min + exhaustive, 1), max(bound, n_min + exhaustive), 10)
    return sorted(set(head) | {int(round(t)) for t in tail if t <= bound})


def _worst_cycle(Ai: Array, Aj: Array, Rij: Array, Rji: Array, grid: list[int]) -> tuple:
    pi = {n: np.linalg.matrix_power(Ai, n) for n in grid}
    pj = {m: Rji @ np.linalg.matrix_power(Aj, m) @ Rij for m in grid}
    worst, at = -1.0, (grid[0], grid[0])
    for n in grid:
        for m in grid:
            M = pi[n] @ pj[m]
            r = float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0
            if r > worst:
                worst, at = r, (n, m)
    return worst, at


@single_threaded
def dwell_certificate(
    A_i: npt.ArrayLike,
    A_j: npt.ArrayLike,
    R_ij: npt.ArrayLike,
    R_ji: npt.ArrayLike,
    *,
    n_min: int,
    bound: int = 4096,
    exhaustive: int = 16,
) -> DwellCertificate:
    """Two discrete loops and their reset maps: the cycle's radius and a dwell bound.

    Parameters
    ----------
    A_i, A_j : array_like
        The two closed loops' state matrices (one sample each).
    R_ij, R_ji : array_like
        The reset maps at the switches i → j (shape of A_j by A_i) and j → i.
    n_min : int
        The least dwell (samples) the switching rule enforces, ≥ 1.
    bound : int
        The largest dwell the cycle grid and the bisection for N_d look at.
    exhaustive : int
        Dwells from ``n_min`` checked one by one before the grid turns logarithmic.

    Returns
    -------
    DwellCertificate
        N_d from the dwell-folded jump factor μ_ij(N) μ_ji(N) < 1 (module doc, (b)); the
        classic bound; the worst cycle radius on the grid.

    Examples
    --------
    Scalar loops a_i = 0.5, a_j = 0.8 with resets r_ij = 4, r_ji = 5: the cycle's
    factor is 20 · 0.4^N (n = m = N), below 1 from N = 4 (20 · 0.4⁴ = 0.51), and at the
    least dwell 2 the cycle grows by 20 · 0.5² · 0.8² = 3.2:

    >>> c = dwell_certificate([[0.5]], [[0.8]], [[4.0]], [[5.0]], n_min=2, bound=64)
    >>> c.n_dwell, c.n_dwell_classic, round(c.cycle_radius, 6), c.cycle_at, c.certified
    (4.0, 4.0, 3.2, (2, 2), False)
    """
    Ai, Aj = _check_square("A_i", A_i), _check_square("A_j", A_j)
    Rij, Rji = np.asarray(R_ij, float), np.asarray(R_ji, float)
    for name, R, shape in (("R_ij", Rij, (len(Aj), len(Ai))), ("R_ji", Rji, (len(Ai), len(Aj)))):
        if R.shape != shape or not np.all(np.isfinite(R)):
            raise ValueError(f"{name} has shape {R.shape}; expected a finite {shape} matrix")
    if int(n_min) != n_min or n_min < 1:
        raise ValueError(f"n_min is {n_min!r}; expected a whole dwell >= 1 sample")
    if int(bound) != bound or bound < n_min:
        raise ValueError(f"bound is {bound!r}; expected a whole count >= n_min ({n_min})")
    n_min, bound = int(n_min), int(bound)
    radius, at = _worst_cycle(Ai, Aj, Rij, Rji, _cycle_grid(n_min, bound, int(exhaustive)))
    Li, Lj = _lyapunov_factor(Ai), _lyapunov_factor(Aj)
    if Li is None or Lj is None:  # a loop unstable on its own: no Lyapunov function
        nan2 = (math.nan, math.nan)
        return DwellCertificate(n_min, math.inf, math.inf, radius, at, nan2, nan2)
    classic, jump, decay = _classic(Ai, Aj, Rij, Rji, Li, Lj)
    n_d = _n_step_dwell(Ai, Aj, Rij, Rji, Li, Lj, bound)
    return DwellCertificate(n_min, n_d, classic, radius, at, jump, decay)


def closed_loop(G: Matrices, K: Matrices) -> tuple[Array, Array]:
    """The discrete loop of G (u → y) and u = K y on z = (x_G, x_K): (A_cl, Y) with
    y = Y z (the algebraic loop of the feedthroughs solved, as the LFT does)."""
    Ag, Bg, Cg, Dg = G
    Ak, Bk, Ck, Dk = K
    ng, nk = Ag.shape[0], Ak.shape[0]
    E = np.linalg.inv(np.eye(Dk.shape[0]) - Dk @ Dg)  # u = E (Dk Cg x_G + Ck x_K)
    U = np.hstack([E @ Dk @ Cg, E @ Ck])
    Y = np.hstack([Cg, np.zeros((Cg.shape[0], nk))]) + Dg @ U
    top = np.hstack([Ag, np.zeros((ng, nk))]) + Bg @ U
    bottom = np.hstack([np.zeros((nk, ng)), Ak]) + Bk @ Y
    return np.vstack([top, bottom]), Y


def reset_map(K_from: Matrices, K_to: Matrices, Y_from: Array, n_plant: int) -> Array:
    """R: (x_G, x_from) ↦ (x_G, C_to⁺ (C_from x_from + (D_from − D_to) y)), the runtime's
    bumpless hand-over (``ControllerBank::hand_over``; numpy's pinv for its SVD pinv)."""
    Cf, Df = K_from[2], K_from[3]
    Ct, Dt = K_to[2], K_to[3]
    nf, nt = Cf.shape[1], Ct.shape[1]
    out = np.hstack([np.zeros((Cf.shape[0], n_plant)), Cf]) + (Df - Dt) @ Y_from
    pinv = np.linalg.pinv(Ct, rcond=1e-12) if nt else np.zeros((0, Ct.shape[0]))
    keep = np.hstack([np.eye(n_plant), np.zeros((n_plant, nf))])
    return np.vstack([keep, pinv @ out])


@dataclass(frozen=True)
class PairSwitching:
    """One pair of neighbouring cells over its boundary points.

    Attributes
    ----------
    i, j : int
        The poses (i < j).
    points : int
        Boundary points checked (both sides).
    n_min : int
        The dwell the hysteresis enforces, samples.
    n_dwell : float
        The largest N_d over the points (inf: not certified at some point).
    n_dwell_classic : float
        The largest classic bound over the points.
    cycle_radius : float
        The largest cycle radius over the points and the dwell grid.
    cycle_at : tuple of int
        Its (n, m): n samples in i, m in j.
    worst_pose : list of float
        The point of that radius, rad.
    """

    i: int
    j: int
    points: int
    n_min: int
    n_dwell: float
    n_dwell_classic: float
    cycle_radius: float
    cycle_at: tuple[int, int]
    worst_pose: list[float]

    @property
    def verdict(self) -> str:
        """``"certified"`` (N_min ≥ N_d), ``"cycle-stable"`` (every sampled cycle radius
        < 1, not certified) or ``"unstable cycle"``."""
        if self.cycle_radius >= 1.0:
            return "unstable cycle"
        return "certified" if self.n_min >= self.n_dwell else "cycle-stable"


@dataclass(frozen=True)
class SwitchingCheck:
    """:func:`verify_switching`'s result: one :class:`PairSwitching` per neighbour pair."""

    pairs: list[PairSwitching]
    hysteresis: float
    n_min: int
    velocity: list[float] = field(default_factory=list)

    @property
    def certified(self) -> bool:
        """Whether every pair is certified."""
        return all(p.verdict == "certified" for p in self.pairs)


def _design_dir(path: Path, config: str | os.PathLike[str]) -> tuple[ArmProblem, list[Matrices]]:
    """The problem on the schedule's poses and each member's discrete matrices."""
    model = path / "arm_model.json"
    if not model.is_file():
        raise ValueError(f"design is {str(path)!r}; expected a design-arm directory with "
                         "arm_model.json")  # fmt: skip
    schedule = json.loads(model.read_text()).get("schedule")
    if not schedule:
        raise ValueError(f"{model} has no schedule; expected a design with one per pose")
    prob = replace(ArmProblem.from_toml(config), poses=np.array(schedule["poses"], float))
    Ks = []
    for name in schedule["controllers"]:
        c = load_controller(path / name)
        if abs(c.dt - DT) > 1e-9 * DT:
            raise ValueError(f"{path / name} has dt = {c.dt} s; expected the loop's {DT} s")
        Ks.append(tuple(np.asarray(m, float) for m in c.discrete))
    return prob, Ks  # type: ignore[return-value]


def _as_discrete(K: Any) -> Matrices:
    if not isinstance(K, ct.StateSpace):
        raise TypeError(f"a controller is {type(K).__name__}; expected control.StateSpace")
    if K.dt in (0, None):
        return discretize(K, DT, "tustin")  # what export_controller writes by default
    if abs(float(K.dt) - DT) > 1e-9 * DT:
        raise ValueError(f"a controller has dt = {K.dt} s; expected 0 or the loop's {DT} s")
    return (np.asarray(K.A), np.asarray(K.B), np.asarray(K.C), np.asarray(K.D))


def _plant_at(prob: ArmProblem, q: Array) -> Matrices:
    """The frozen arm at q: the generalized plant's u → y channel, minimal, ZOH at 1 kHz.

    Minimal: the weights' states u cannot reach or y cannot see (the intention filter
    W_d at −2 rad/s, the performance and actuator weights) are outside the loop; kept, they would
    bound every cycle's radius from below by their own decay (e^(−2 (n + m) dt)) and
    hide the loop's. They are stable (the weights are), so dropping them loses nothing.
    """
    usys = replace(prob, poses=np.asarray(q, float)[None, :]).generalized_plant(0)
    P = musyn_arguments(usys, N, N, None)[0]
    full = P[P.noutputs - N :, P.ninputs - N :]
    # minreal's default tolerance keeps weight states whose coupling is at rounding level
    # (18 of 21 kept, the 6 rigid-body states matter): 1e-8 drops them, kept only if the
    # frequency response stays within 1e-6 relative on 0.01 … 1e4 rad/s (else the default)
    Gc = ct.minreal(full, tol=1e-8, verbose=False)
    w = 1j * np.logspace(-2, 4, 61)
    ref = np.asarray(full(w))
    if np.max(np.abs(np.asarray(Gc(w)) - ref)) > 1e-6 * np.max(np.abs(ref)):
        Gc = ct.minreal(full, verbose=False)
    G = ct.sample_system(Gc, DT, method="zoh")
    return (np.asarray(G.A), np.asarray(G.B), np.asarray(G.C), np.asarray(G.D))


def _switch_points(prob: ArmProblem, h: float) -> dict[tuple[int, int], list[Array]]:
    """verify_schedule's boundary points per pair (i < j), from both cells."""
    ws = prob.workspace
    if ws is None:
        raise ValueError("the config has no [workspace]; expected one to sample the cells on")
    v: dict[str, Any] = dict(prob.verify)
    seed = int(v.get("seed", 25))
    qs = _joint_samples(prob, ws, int(v.get("candidates", 2000)), seed)
    pairs: dict[tuple[int, int], list[Array]] = {}
    for i in range(len(prob.poses)):
        pts, tags = _tagged_cell_points(prob, ws, qs, i, h, int(v.get("interior", 8)),
                                        int(v.get("boundary", 3)), seed)  # fmt: skip
        for p, j in zip(pts, tags, strict=False):
            pairs.setdefault((min(i, j), max(i, j)), []).append(p)
    return dict(sorted(pairs.items()))


def _pair(prob: ArmProblem, Ks: list[Matrices], key: tuple[int, int], pts: list[Array],
          n_min: int, bound: int) -> PairSwitching:  # fmt: skip
    i, j = key
    certs = []
    for q in pts:
        G = _plant_at(prob, q)
        Ai, Yi = closed_loop(G, Ks[i])
        Aj, Yj = closed_loop(G, Ks[j])
        ng = G[0].shape[0]
        Rij, Rji = reset_map(Ks[i], Ks[j], Yi, ng), reset_map(Ks[j], Ks[i], Yj, ng)
        certs.append(dwell_certificate(Ai, Aj, Rij, Rji, n_min=n_min, bound=bound))
    k = int(np.argmax([c.cycle_radius for c in certs]))
    return PairSwitching(
        i, j, len(pts), n_min, max(c.n_dwell for c in certs),
        max(c.n_dwell_classic for c in certs), certs[k].cycle_radius, certs[k].cycle_at,
        [float(x) for x in pts[k]],
    )  # fmt: skip


@single_threaded
def verify_switching(
    design: str | os.PathLike[str] | tuple[ArmProblem, list[ct.StateSpace]],
    *,
    config: str | os.PathLike[str] = "examples/arm3.toml",
    hysteresis: float = 0.02,
    bound: int = 4096,
) -> SwitchingCheck:
    """Verify the schedule's switches between neighbouring cells (module doc).

    Parameters
    ----------
    design : path or (ArmProblem, list of control.StateSpace)
        A ``design-arm`` output directory (its ``arm_model.json`` schedule and controller
        files: the discrete matrices the runtime runs), or a problem whose ``poses`` are
        the schedule's with one controller per pose (continuous: Tustin at 1 kHz, as
        exported; or discrete at dt = 1 ms).
    config : path
        The design's TOML config (for a directory): the arm, the person, the
        ``[workspace]`` and ``[verify]`` (the boundary points' counts and seed).
    hysteresis : float
        The runtime's margin h, rad (``--schedule-margin``).
    bound : int
        The largest dwell (samples) the cycle grid and N_d's search look at.

    Returns
    -------
    SwitchingCheck
        Per neighbour pair (sharing boundary points): N_min, N_d, the classic bound, the
        worst cycle radius and the verdict.

    Examples
    --------
    The example's first two poses with the static u = −0.5 y each (no controller
    state: the reset is the identity, the two loops the same at every point):

    >>> import pytest; _ = pytest.importorskip("pinocchio")
    >>> import numpy as np, control as ct
    >>> from dataclasses import replace
    >>> prob = ArmProblem.from_toml("examples/arm3.toml")
    >>> two = replace(prob, poses=prob.poses[[0, 1]], verify=dict(candidates=200,
    ...               interior=1, boundary=1))
    >>> K = ct.ss([], [], [], -0.5 * np.eye(3))
    >>> chk = verify_switching((two, [K, K]), bound=64)
    >>> [(p.i, p.j, p.points, p.n_min) for p in chk.pairs]
    [(0, 1, 2, 4)]
    """
    if isinstance(design, tuple):
        prob, given = design
        if len(given) != len(prob.poses):
            raise ValueError(f"design holds {len(given)} controllers; expected one per "
                             f"pose ({len(prob.poses)})")  # fmt: skip
        Ks = [_as_discrete(K) for K in given]
    else:
        prob, Ks = _design_dir(Path(design), config)
    if not (math.isfinite(hysteresis) and hysteresis >= 0.0):
        raise ValueError(f"hysteresis is {hysteresis!r}; expected a margin >= 0 rad")
    model = prob.arm.model
    velocity = [float(v) for v in np.asarray(model.velocityLimit, float)]
    n_min = hysteresis_dwell(velocity, hysteresis, DT)
    pairs = [
        _pair(prob, Ks, key, pts, n_min, int(bound))
        for key, pts in _switch_points(prob, float(hysteresis)).items()
    ]
    return SwitchingCheck(pairs, float(hysteresis), n_min, velocity)
