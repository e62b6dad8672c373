"""The μ floor: a frequency-wise lower bound on μ over all LTI controllers.

What this module is for: before a D-K iteration, how low can the robust-performance μ
possibly go with *any* controller? At a frequency ω every LTI controller K, stabilising
or not, closes the loop to M(Q) = P11 + P12 Q P21 with the complex ncon × nmeas matrix
Q = K (I − P22 K)⁻¹ evaluated at jω. So

    floor(ω) = inf over all complex Q of μ_Δ(P11 + P12 Q P21)

is below μ(ω) of every controller, and max_ω floor(ω) is below every achievable μ peak.

Maths
-----
*Lower bound (certified).* μ_Δ(M) ≥ μ_{Δ_i}(M_ii) for each diagonal block (set the other
Δ's to zero), and for a complex full block μ_{Δ_i}(M_ii) = σ̄(M_ii). For one block,
inf over Q of σ̄(A + B Q C) is Parrott's theorem (the minimal-norm dilation):
max(σ̄(B⊥ᴴ A), σ̄(A C⊥)), with B⊥ an orthonormal basis of range(B)⊥ and C⊥ one of ker(C).
So lower(ω) = max over the full blocks of that closed form. Repeated scalar blocks (real
or complex, δ I_n) have μ_{Δ_i} = a spectral radius, whose minimum over Q has no closed
form; they count only where the controller cannot reach them (their rows of P12 or their
columns of P21 exactly zero at that ω), with mussv's certified lower bound of P11_ii.
Where it cannot reach the loop at all (P12 = 0 or P21 = 0 exactly), floor(ω) = μ(P11)
and mussv's certified lower bound of P11 is used for the whole structure.

*Upper estimate.* For a fixed scalar D per block, inf over Q of σ̄(D M(Q) D⁻¹) is again
Parrott's closed form, and its minimiser Q is the central dilation X = −A12 (γ²I −
A22ᴴA22)⁻¹ A22ᴴ A21 in the coordinates of range(B) and row(C). log D is optimised by
Nelder-Mead, started from D = I and from mussv's D at M(Q), alternating a few rounds; the
reported upper(ω) is mussv's certified upper bound of μ_Δ(M(Q)) at the recorded Q (real
blocks kept real there), so floor(ω) ≤ upper(ω) holds with a witness.

Not for: the achievable μ of a *stabilising* controller (the floor ignores stability and
the coupling of frequencies through K(s), so it can be far below it); the gap between
``lower`` and ``upper`` says how much the per-block bound leaves unresolved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from ..blas import single_threaded
from . import systems as _systems
from .mu import mussv
from .mu_structure import BlockStructure, MuBounds, parse_blk

__all__ = ["MuFloor", "mu_floor"]

#: Relative margin above the Parrott value at which the central dilation is evaluated
#: (at γ exactly the inverse can be singular); the recorded Q reaches at most γ(1 + this).
_GAMMA_MARGIN = 1e-9


@dataclass(frozen=True)
class MuFloor:
    """Bounds on the μ floor, inf over all LTI controllers of μ_Δ(F_l(P, K)(jω)).

    Attributes
    ----------
    omega : ndarray (N,)
        Frequencies (rad/s).
    lower : ndarray (N,)
        Certified lower bound of the floor (dimensionless): no controller, stabilising or
        not, has μ(ω) below it.
    upper : ndarray (N,)
        Upper estimate of the floor (dimensionless): mussv's certified upper bound of μ at
        the closed-loop response ``Q[i]``, so the floor is at most this.
    Q : ndarray (N, ncon, nmeas), complex
        The minimising Q = K (I − P22 K)⁻¹ per frequency (the witness of ``upper``).
    block_lower : ndarray (N, k)
        Per block of ``blk``: its own certified floor (Parrott for full blocks, mussv of
        P11_ii for scalar blocks the controller cannot reach), NaN where not bounded.
    """

    omega: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    Q: np.ndarray
    block_lower: np.ndarray

    @property
    def peak_lower(self) -> float:
        """Largest lower bound over the grid: no controller's μ peak is below it."""
        return float(np.max(self.lower))

    @property
    def omega_peak(self) -> float:
        """Frequency of the largest lower bound (rad/s)."""
        return float(self.omega[int(np.argmax(self.lower))])

    @property
    def peak_upper(self) -> float:
        """Largest upper estimate over the grid (dimensionless)."""
        return float(np.max(self.upper))


@single_threaded
def mu_floor(
    P: Any, blk: Any, nmeas: int, ncon: int, omega: Any = None, *, rounds: int = 3
) -> MuFloor:
    """Frequency-wise lower bound on μ over all LTI controllers (the μ "floor").

    Parameters
    ----------
    P : control.StateSpace, control.TransferFunction, (A, B, C, D) or FrequencyResponseData
        Generalized plant, continuous or discrete; inputs [w, u], outputs [z, y] with the
        last ``ncon`` inputs u and the last ``nmeas`` outputs y (``docs/conventions.md``).
    blk : array_like of int, shape (k, 2)
        Block structure in the ``mussv`` convention, the performance block included
        (last); it must cover the w -> z channels exactly.
    nmeas, ncon : int
        Number of measurements y and of controls u (as for ``hinfsyn``/``musyn``).
    omega : array_like (N,), optional
        Frequencies, rad/s, finite and >= 0 (default: the FRD's own frequencies, or
        :func:`~extender.robust.systems.default_grid`).
    rounds : int
        Rounds of the upper estimate's D optimisation (D from Nelder-Mead, then mussv's D
        at the resulting Q as the next start).

    Returns
    -------
    MuFloor
        ``lower`` (certified: below every controller's μ at that ω), ``upper`` (achieved
        by the recorded ``Q``), ``peak_lower`` and ``omega_peak`` (rad/s).

    Raises
    ------
    ValueError
        Non-integer or out-of-range ``nmeas``/``ncon``, a ``blk`` that does not match P's
        w -> z channels, non-finite or negative ``omega``, a non-finite P or response.
    TypeError
        P of an unsupported type.

    Examples
    --------
    z = [w + u, u], y = w: the best Q = −1/2 leaves σ̄([1 + Q; Q]) = 1/√2.

    >>> import control
    >>> P = control.ss([], [], [], [[1.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    >>> f = mu_floor(P, [[1, 2]], 1, 1, [0.0, 1.0])
    >>> np.round(f.lower, 6).tolist(), np.round(f.upper, 6).tolist()
    ([0.707107, 0.707107], [0.707107, 0.707107])
    >>> np.round(f.Q[0].real, 6).tolist()
    [[-0.5]]
    """
    s = parse_blk(blk)
    sys = _systems.as_system(P, "P")
    nz, nw = int(s.cols.sum()), int(s.rows.sum())
    _check_sizes(sys, s, nmeas, ncon, nz, nw)
    if not (isinstance(rounds, int | np.integer) and not isinstance(rounds, bool) and rounds >= 1):
        raise ValueError(f"rounds = {rounds!r}; expected an integer >= 1")
    om = _systems.default_grid(sys) if omega is None else np.asarray(omega, float).ravel()
    if om.size == 0 or not np.all(np.isfinite(om)) or np.any(om < 0):
        raise ValueError(
            f"omega = {np.asarray(omega).ravel()[:5].tolist()}...; expected a non-empty "
            "array of finite frequencies >= 0 rad/s"
        )
    R = _response(sys, om)
    if not np.all(np.isfinite(R)):
        bad = om[~np.all(np.isfinite(R), axis=(1, 2))]
        raise ValueError(
            f"P's frequency response is not finite at omega = {bad[:5].tolist()} rad/s; "
            "expected finite values (poles on the jω axis?)"
        )
    lower, upper, Qs, blocks = [], [], [], []
    for Pw in R:
        P11, P12, P21 = Pw[:nz, :nw], Pw[:nz, nw:], Pw[nz:, :nw]
        lo, per_block = _lower_at(P11, P12, P21, s)
        up, Q = _upper_at(P11, P12, P21, s, int(rounds))
        lower.append(lo)
        upper.append(up)
        Qs.append(Q)
        blocks.append(per_block)
    return MuFloor(
        omega=om,
        lower=np.array(lower),
        upper=np.array(upper),
        Q=np.array(Qs).reshape(om.size, ncon, nmeas),
        block_lower=np.array(blocks),
    )


def _response(sys: Any, om: np.ndarray) -> np.ndarray:
    """P's frequency response; a singular jωI − A (a pole on the grid) gives NaN there."""
    try:
        return _systems.freqresp(sys, om)
    except np.linalg.LinAlgError:  # one batched solve failed: find the frequencies
        rows = []
        for w in om:
            try:
                rows.append(_systems.freqresp(sys, np.array([w]))[0])
            except np.linalg.LinAlgError:
                rows.append(np.full((sys.noutputs, sys.ninputs), np.nan, complex))
        return np.array(rows)


def _check_sizes(sys: Any, s: BlockStructure, nmeas: Any, ncon: Any, nz: int, nw: int) -> None:
    """nmeas, ncon: integers inside P; blk: exactly P's w -> z channels."""
    for name, v, total, side in (
        ("nmeas", nmeas, sys.noutputs, "outputs"),
        ("ncon", ncon, sys.ninputs, "inputs"),
    ):
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ValueError(f"{name} = {v!r}; expected an integer (the number of {side})")
        if not 1 <= int(v) < total:
            raise ValueError(
                f"{name} = {v}; expected 1 <= {name} < {total} (P has {total} {side}, "
                "at least one of them for the blocks)"
            )
    if (sys.noutputs - int(nmeas), sys.ninputs - int(ncon)) != (nz, nw):
        raise ValueError(
            f"blk = {s.blk.tolist()} needs {nz} z outputs and {nw} w inputs, but P with "
            f"nmeas = {nmeas}, ncon = {ncon} has {sys.noutputs - int(nmeas)} and "
            f"{sys.ninputs - int(ncon)}; expected blk to cover the w -> z channels "
            "(performance block included)"
        )


def _snorm(X: np.ndarray) -> float:
    """σ̄(X), 0 for an empty matrix."""
    return float(np.linalg.norm(X, 2)) if X.size else 0.0


def _split(B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Compact SVD of B and the orthonormal complement of its range: (U1, s, V1, U⊥).

    The numerical rank uses numpy's matrix_rank tolerance (max(shape)·eps·σ₁): a smaller
    tolerance would count more directions as reachable, i.e. a lower (safer) bound."""
    U, sv, Vh = np.linalg.svd(B, full_matrices=True)
    tol = max(B.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)
    r = int(np.sum(sv > tol)) if sv.size and sv[0] > 0 else 0
    return U[:, :r], sv[:r], Vh[:r].conj().T, U[:, r:]


def _parrott(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[float, np.ndarray]:
    """inf over Q of σ̄(A + B Q C) (Parrott's closed form) and a Q reaching it.

    With U1 = range(B), U⊥ its complement, W1 = row(C), W⊥ = ker(C), A + BQC has blocks
    [[A11 + X, A12], [A21, A22]] where X = U1ᴴ B Q C W1 is free; the minimum is
    γ = max(σ̄([A21 A22]), σ̄([A12; A22])), reached by the central dilation
    A11 + X = −A12 (γ²I − A22ᴴA22)⁻¹ A22ᴴ A21 (evaluated at γ(1 + _GAMMA_MARGIN))."""
    U1, sb, V1, Up = _split(B)
    # Cᴴ = Uc diag(sc) W1ᴴ: Uc spans C's row space, Wp_h = ker(C), and C = W1 diag(sc) Ucᴴ
    Uc, sc, W1, Wp_h = _split(C.conj().T)
    gamma = max(_snorm(Up.conj().T @ A), _snorm(A @ Wp_h))
    Q = np.zeros((B.shape[1], C.shape[0]), complex)
    if sb.size == 0 or sc.size == 0:
        return gamma, Q
    A11 = U1.conj().T @ A @ Uc
    A12 = U1.conj().T @ A @ Wp_h
    A21 = Up.conj().T @ A @ Uc
    A22 = Up.conj().T @ A @ Wp_h
    Xc = np.zeros_like(A11)
    if A12.size and A21.size and A22.size and gamma > 0:
        g2 = (gamma * (1 + _GAMMA_MARGIN)) ** 2
        H = g2 * np.eye(A22.shape[1]) - A22.conj().T @ A22
        Xc = -A12 @ np.linalg.solve(H, A22.conj().T @ A21)
    X = Xc - A11  # U1ᴴ B Q C Uc = diag(sb) V1ᴴ Q W1 diag(sc)
    Q = V1 @ ((X / sb[:, None]) / sc[None, :]) @ W1.conj().T
    return gamma, Q


def _bounds(M: np.ndarray, blk: np.ndarray) -> MuBounds:
    """mussv's certified bounds of one matrix."""
    b = mussv(M, blk)
    assert isinstance(b, MuBounds)  # a matrix, not a system: never a MuSweep
    return b


def _index(sizes: np.ndarray) -> list[slice]:
    edges = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _lower_at(
    P11: np.ndarray, P12: np.ndarray, P21: np.ndarray, s: BlockStructure
) -> tuple[float, np.ndarray]:
    """Certified lower bound of the floor at one frequency, and each block's own."""
    rs, cs = _index(s.cols), _index(s.rows)  # M's rows (Δ's columns), M's columns
    per = np.full(s.nblocks, math.nan)
    for i, kind in enumerate(s.kind):
        A, B, C = P11[rs[i], cs[i]], P12[rs[i]], P21[:, cs[i]]
        # a 1×1 repeated complex scalar is a 1×1 full block: Parrott's value is exact
        if kind == "full" or (kind == "complex" and A.shape == (1, 1)):
            per[i] = _parrott(A, B, C)[0]
        elif not np.any(B) or not np.any(C):  # the controller cannot reach this block
            per[i] = _bounds(A, s.blk[i : i + 1]).lower
    lo = float(np.nanmax(per)) if np.any(np.isfinite(per)) else 0.0
    if (not np.any(P12) or not np.any(P21)) and s.nblocks > 1:
        lo = max(lo, _bounds(P11, s.blk).lower)  # M(Q) = P11 for every Q
    return lo, per


def _upper_at(
    P11: np.ndarray, P12: np.ndarray, P21: np.ndarray, s: BlockStructure, rounds: int
) -> tuple[float, np.ndarray]:
    """Upper estimate of the floor at one frequency and the Q that achieves it."""
    rs, cs = _index(s.cols), _index(s.rows)
    k = s.nblocks

    def scaled(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = np.exp(np.append(np.clip(x, -30.0, 30.0), 0.0))
        dl = np.concatenate([np.full(r.stop - r.start, di) for r, di in zip(rs, d, strict=True)])
        dr = np.concatenate([np.full(c.stop - c.start, di) for c, di in zip(cs, d, strict=True)])
        return dl[:, None] * P11 / dr[None, :], dl[:, None] * P12, P21 / dr[None, :]

    def value(x: np.ndarray) -> float:
        return _parrott(*scaled(x))[0]

    def certify(x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        Q = _parrott(*scaled(x))[1]
        b = _bounds(P11 + P12 @ Q @ P21, s.blk)
        return float(b.upper), Q, np.log(np.maximum(b.scalings.d, 1e-300))

    x = np.zeros(k - 1)
    best, bestQ, logd = certify(x)
    for _ in range(rounds if k > 1 else 0):
        starts = [x, logd[:-1] - logd[-1]]
        x0 = min(starts, key=value)
        res = scipy.optimize.minimize(
            value, x0, method="Nelder-Mead", options={"maxiter": 200 * (k - 1), "xatol": 1e-6}
        )
        x = np.asarray(res.x if res.fun <= value(x0) else x0, float)
        up, Q, logd = certify(x)
        if not up < best * (1 - 1e-6):
            if up < best:
                best, bestQ = up, Q
            break
        best, bestQ = up, Q
    return best, bestQ
