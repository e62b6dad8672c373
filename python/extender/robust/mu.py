"""Structured singular value (μ) bounds for a matrix, and frequency sweeps.

What this module is for: upper and lower bounds on μ_Δ(M) for block structures that mix
real repeated scalars, complex repeated scalars and (non-square) full complex blocks, in
MATLAB's ``mussv`` convention (``docs/conventions.md``), with certificates for both bounds.

Maths
-----
μ_Δ(M) = 1 / min{σ̄(Δ) : det(I − MΔ) = 0}.

*Upper bound* (Fan, Tits & Doyle 1991; Young, Newlin & Doyle 1995): μ ≤ β whenever there
are D > 0 and Hermitian G, both commuting with the structure (G nonzero on real blocks only),
with ``Mᴴ D M + j(G M − Mᴴ G) − β² D ≤ 0``. With D = Tᴴ T, M̃ = T M T⁻¹ and Ĝ = T⁻ᴴ G T⁻¹
the condition reads ``λ_max(M̃ᴴ M̃ + j(Ĝ M̃ − M̃ᴴ Ĝ)) ≤ β²``, so β²(T, Ĝ) is the largest
eigenvalue of a Hermitian matrix, quasi-convex in (D, G) and differentiable wherever that
eigenvalue is simple. It is minimised here by BFGS with a weak-Wolfe line search (Lewis &
Overton's recipe for nonsmooth eigenvalue problems) on log T (scalar-D blocks), the
upper-triangular (Cholesky) factor T_i of D_i (repeated scalars) and Ĝ, applied to a
log-sum-exp smoothing of λ_max whose sharpness grows stage by stage, from an
Osborne-balanced start or the caller's warm start. Every iterate is a valid certificate,
so stopping early only loosens the bound. Without real blocks Ĝ = 0 and this is the
classical min σ̄(T M T⁻¹). In frequency sweeps of scalar-D structures a 1×1 real block's
(log t, ĝ) are optimised in the bounded coordinates of Young, Newlin & Doyle's form
σ̄((I + G²)^(-1/4) (D M D⁻¹/β − jG) (I + G²)^(-1/4)) ≤ 1: ĝ = β tan((π/2) sin θ), with
log t shifted by ½ log cos((π/2) sin θ), so that the frequent optimum "G → ∞" (the real
parameter decouples) is the finite point θ = ±π/2 (see ``_z_to_x``).

*Lower bound*: the Packard–Doyle power iteration (complex blocks; real blocks temporarily
treated as complex) gives a structured Q with ``|Q_i| ≤ 1``; any eigenvalue λ of M Q gives
Δ = Q / λ with I − MΔ singular. With real blocks, λ must be real: a near-real eigenvalue is
driven to the real axis by Newton steps on Im λ over the real parameters and the phases
of the complex blocks (eigenvalue perturbation theory), keeping every real |q| ≤ 1. Every
candidate is verified (σ_min(I − MΔ) tiny relative to 1 + ‖MΔ‖, structure exact) and
discarded otherwise, so 0 is returned rather than a wrong lower bound.

Non-square full blocks are handled by zero padding to square blocks, which changes neither
μ nor the D bound (σ̄ of a submatrix never exceeds σ̄ of the matrix).

Not for: large structures (n ≳ 100) where an LMI/interior-point solver with sparse
structure exploitation is the better tool, or guaranteed-optimal D-G scalings (this is a
local first-order method on a quasi-convex problem; compare against an LMI when in doubt,
as ``benches/bench_mu.py`` does).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg.lapack

__all__ = ["BlockStructure", "MuBounds", "MuScalings", "MuSweep", "mussv", "mu_sweep"]

_EPS = np.finfo(float).eps


def _eigh(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All eigenvalues (ascending) and eigenvectors of a small Hermitian matrix.

    LAPACK zheevr through scipy: on the 8×8 matrices of the per-point upper bound it is
    ~30 % cheaper than numpy.linalg.eigh (zheevd plus gufunc overhead), which is ~15 % of
    an evaluation there."""
    w, z, _m, _isuppz, info = scipy.linalg.lapack.zheevr(B)
    if info != 0:
        raise np.linalg.LinAlgError(f"zheevr failed (info = {info})")
    return w, z


def _ztrtri(T: np.ndarray) -> tuple[np.ndarray, int]:
    """Inverse of an upper-triangular complex matrix (LAPACK ztrtri through scipy)."""
    inv, info = scipy.linalg.lapack.ztrtri(T, lower=0)
    return inv, int(info)


# --------------------------------------------------------------------------------------
# Block structure
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BlockStructure:
    """Parsed ``blk`` (mussv convention) with index maps of the zero-padded square problem.

    Attributes
    ----------
    blk : ndarray (k, 2) of int
        The structure as given.
    rows, cols : ndarray (k,) of int
        Rows and columns of each Δ_i (Δ is Σrows × Σcols; M is Σcols × Σrows).
    kind : tuple of str
        ``"real"``, ``"complex"`` (repeated complex scalar) or ``"full"`` per block.
    size : ndarray (k,) of int
        Side of each padded square block, ``max(rows, cols)``.
    """

    blk: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    kind: tuple[str, ...]
    size: np.ndarray
    start: np.ndarray  # start of block i in the padded n × n problem
    n: int
    row_idx: np.ndarray  # padded indices that carry Δ's rows (M's columns)
    col_idx: np.ndarray  # padded indices that carry Δ's columns (M's rows)
    entry_block: np.ndarray  # block number of each padded index
    scalar_d: bool  # every block has a scalar D (full blocks and 1x1 scalars)
    real_entries: np.ndarray  # padded indices of real blocks

    @property
    def nblocks(self) -> int:
        return len(self.kind)

    def slc(self, i: int) -> slice:
        return slice(int(self.start[i]), int(self.start[i] + self.size[i]))


def parse_blk(blk: Any) -> BlockStructure:
    """Validate ``blk`` and build the index maps; ``ValueError`` names what is wrong.

    Examples
    --------
    >>> s = parse_blk([[-1, 0], [2, 0], [1, 2]])
    >>> s.kind, int(s.rows.sum()), int(s.cols.sum())
    (('real', 'complex', 'full'), 4, 5)
    """
    a = np.asarray(blk)
    if a.ndim == 1 and a.size == 2:
        a = a.reshape(1, 2)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
        raise ValueError(
            f"blk has shape {a.shape}; expected an integer array of shape (k, 2), k >= 1"
        )
    if not np.all(np.isfinite(a.astype(float))) or not np.all(np.asarray(a, float) == np.round(a)):
        raise ValueError(f"blk = {a.tolist()} has non-integer entries; expected integers")
    a = a.astype(int)
    rows, cols, kinds = [], [], []
    for i, (r, c) in enumerate(a):
        if c == 0 and r < 0:
            kinds.append("real")
            rows.append(-r)
            cols.append(-r)
        elif c == 0 and r > 0:
            kinds.append("complex")
            rows.append(r)
            cols.append(r)
        elif r > 0 and c > 0:
            kinds.append("full")
            rows.append(r)
            cols.append(c)
        else:
            raise ValueError(
                f"blk[{i}] = [{r}, {c}] is an unknown block kind; expected [-n, 0] (real "
                "repeated scalar), [n, 0] (complex repeated scalar) or [r, c] with r, c > 0 "
                "(full complex block)"
            )
    rows_a, cols_a = np.array(rows), np.array(cols)
    size = np.maximum(rows_a, cols_a)
    start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(int)
    row_idx = np.concatenate([start[i] + np.arange(rows[i]) for i in range(len(rows))])
    col_idx = np.concatenate([start[i] + np.arange(cols[i]) for i in range(len(cols))])
    entry_block = np.repeat(np.arange(len(rows)), size)
    scalar_d = all(k == "full" or s == 1 for k, s in zip(kinds, size, strict=True))
    real_entries = np.concatenate(
        [start[i] + np.arange(size[i]) for i in range(len(kinds)) if kinds[i] == "real"]
        or [np.zeros(0, int)]
    ).astype(int)
    return BlockStructure(
        blk=a,
        rows=rows_a,
        cols=cols_a,
        kind=tuple(kinds),
        size=size,
        start=start,
        n=int(size.sum()),
        row_idx=row_idx,
        col_idx=col_idx,
        entry_block=entry_block,
        scalar_d=scalar_d,
        real_entries=real_entries,
    )


def _check_matrix(M: Any, s: BlockStructure, name: str = "M") -> np.ndarray:
    Ma = np.asarray(M)
    if Ma.ndim == 0:
        Ma = Ma.reshape(1, 1)
    if Ma.ndim != 2:
        raise ValueError(f"{name} has {Ma.ndim} dimensions; expected a 2-D matrix")
    if not np.issubdtype(Ma.dtype, np.number):
        raise ValueError(f"{name} has dtype {Ma.dtype}; expected numbers")
    Ma = Ma.astype(complex)
    if not np.all(np.isfinite(Ma)):
        raise ValueError(f"{name} has non-finite entries (NaN or inf); expected finite numbers")
    want = (int(s.cols.sum()), int(s.rows.sum()))
    if Ma.shape != want:
        raise ValueError(
            f"{name} has shape {Ma.shape} but blk = {s.blk.tolist()} needs {want} "
            "(M is sum(columns of the blocks) x sum(rows of the blocks))"
        )
    return Ma


def _pad(M: np.ndarray, s: BlockStructure) -> np.ndarray:
    Mp = np.zeros((s.n, s.n), complex)
    Mp[np.ix_(s.col_idx, s.row_idx)] = M
    return Mp


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MuScalings:
    """D and G scalings behind an upper bound (dimensionless).

    The certificate: with ``Mt = D_left @ M @ inv(D_right)``,
    ``λ_max(Mtᴴ Mt + j(G_hat Mt − Mtᴴ G_hatᴴ)) ≤ upper²``, i.e. (with D = D_leftᴴ D_left on
    M's rows, D_rightᴴ D_right on its columns, G = D_rightᴴ G_hat D_left) the Fan–Tits–Doyle
    condition ``Mᴴ D M + j(G M − Mᴴ G) ≤ β² D``.

    Attributes
    ----------
    d : ndarray (k,)
        Per-block D magnitude (|det T_i|^(1/n_i)), normalised so the last block is 1:
        what a D-K iteration fits per block.
    g : ndarray (k,)
        Per-block scaled G (Ĝ = g for a 1×1 real block; mean of the diagonal of Ĝ_i for a
        repeated real block; 0 for complex blocks).
    D_left : ndarray (Σc, Σc)
        Block-diagonal T acting on M's rows.
    D_right : ndarray (Σr, Σr)
        Block-diagonal T acting on M's columns.
    G_hat : ndarray (Σr, Σc)
        Scaled G, nonzero on real blocks only.
    x : ndarray
        Internal parameter vector; pass the whole object as ``init`` to warm-start.
    """

    d: np.ndarray
    g: np.ndarray
    D_left: np.ndarray
    D_right: np.ndarray
    G_hat: np.ndarray
    x: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class MuBounds:
    """Bounds on μ of one matrix: ``lower ≤ μ ≤ upper`` (dimensionless).

    Attributes
    ----------
    upper : float
        Upper bound (certified by ``scalings``).
    lower : float
        Lower bound (certified by ``delta``); 0 when no destabilising Δ was found.
    delta : ndarray or None
        Structured Δ (Σr × Σc) with σ̄(Δ) = 1/lower and I − MΔ singular; None if lower = 0.
    scalings : MuScalings
        The D-G scalings behind ``upper``; pass as ``init=`` to warm-start another call.
    q : ndarray or None
        Internal: the padded structured Q behind the lower bound (warm start of the
        power iteration).
    """

    upper: float
    lower: float
    delta: np.ndarray | None
    scalings: MuScalings
    q: np.ndarray | None = field(default=None, repr=False)
    hess: np.ndarray | None = field(default=None, repr=False)


# --------------------------------------------------------------------------------------
# Upper bound
# --------------------------------------------------------------------------------------
class _UpperProblem:
    """β²(x) = λ_max(M̃ᴴM̃ + j(ĜM̃ − M̃ᴴĜ)) and its gradient, for one padded M.

    Parameter vector x: for scalar-D structures, [log t_1..log t_k, ĝ of real entries];
    otherwise, per block, log t (scalar-D blocks) or the upper-triangular factor T_i of
    D_i = T_iᴴ T_i (repeated scalars: log of its positive diagonal, then Re/Im of its
    strictly upper entries), followed by ĝ (1×1 real) or the Hermitian Ĝ_i (repeated real:
    its real diagonal, then Re/Im of its strictly upper entries). The triangular (Cholesky)
    factor is unique for each D_i, so the parameters have no unitary gauge freedom (a full
    T_i has: T_i → U T_i, Ĝ_i → U Ĝ_i Uᴴ leaves β² unchanged), which BFGS converges on
    faster; every T is upper triangular, so T⁻¹ is one triangular inversion.
    Hand-written because no library provides the mixed-μ D-G bound without an LMI solver
    (slycot's AB13MD supports only 1×1 real blocks and cannot be warm-started per block).
    """

    def __init__(self, Mp: np.ndarray, s: BlockStructure):
        self.M = Mp
        self.s = s
        self.n = s.n
        self.nreal = len(s.real_entries)
        if s.scalar_d:
            self.nx = s.nblocks + self.nreal
        else:
            nx = 0
            self.layout: list[tuple[str, int, int, int]] = []  # (what, block, offset, len)
            for i, k in enumerate(s.kind):
                ni = int(s.size[i])
                if k == "full" or ni == 1:
                    self.layout.append(("logt", i, nx, 1))
                    nx += 1
                else:
                    self.layout.append(("T", i, nx, ni * ni))
                    nx += ni * ni
            for i, k in enumerate(s.kind):
                ni = int(s.size[i])
                if k != "real":
                    continue
                if ni == 1:
                    self.layout.append(("g", i, nx, 1))
                    nx += 1
                else:
                    self.layout.append(("H", i, nx, ni * ni))
                    nx += ni * ni
            self.nx = nx
            self._index_layout()

    def _index_layout(self) -> None:
        """Index arrays of the layout, so matrices() and the gradient are a few stacked
        numpy operations instead of a Python loop over blocks.

        ld: (padded diagonal entry, parameter) of every log-diagonal of T (a scalar-D
        block's entries share one parameter); tu: (row, col, Re parameter, Im parameter) of
        every strictly upper entry of a triangular T_i; gd: (diagonal entry, parameter) of
        Ĝ; gu: (row, col, Re parameter, Im parameter) of Ĝ's strictly upper entries."""
        s = self.s
        ld_e: list[int] = []
        ld_p: list[int] = []
        gd_e: list[int] = []
        gd_p: list[int] = []
        tu: list[tuple[int, int, int, int]] = []
        gu: list[tuple[int, int, int, int]] = []
        for what, i, off, _ln in self.layout:
            st = int(s.start[i])
            ni = int(s.size[i])
            if what in ("logt", "g"):
                e, p = (ld_e, ld_p) if what == "logt" else (gd_e, gd_p)
                e.extend(range(st, st + ni))
                p.extend([off] * ni)
                continue
            e, p = (ld_e, ld_p) if what == "T" else (gd_e, gd_p)
            e.extend(range(st, st + ni))
            p.extend(range(off, off + ni))
            q = off + ni
            for r in range(ni):
                for c in range(r + 1, ni):
                    (tu if what == "T" else gu).append((st + r, st + c, q, q + 1))
                    q += 2
        ii = np.intp
        self._ld_e, self._ld_p = np.array(ld_e, ii), np.array(ld_p, ii)
        self._gd_e, self._gd_p = np.array(gd_e, ii), np.array(gd_p, ii)
        tua = np.array(tu, ii).reshape(-1, 4)
        gua = np.array(gu, ii).reshape(-1, 4)
        self._tu_r, self._tu_c, self._tu_a, self._tu_b = tua.T
        self._gu_r, self._gu_c, self._gu_a, self._gu_b = gua.T
        # the same maps as dense matrices (x -> vec T without its diagonal, x -> vec Ĝ) and
        # gathers (vec [S, Qg] -> gradient), so an evaluation is a few array operations
        n, nx = self.n, self.nx
        JT = np.zeros((n * n, nx), complex)
        JT[self._tu_r * n + self._tu_c, self._tu_a] = 1.0
        JT[self._tu_r * n + self._tu_c, self._tu_b] = 1j
        JG = np.zeros((n * n, nx), complex)
        JG[self._gd_e * n + self._gd_e, self._gd_p] = 1.0
        JG[self._gu_r * n + self._gu_c, self._gu_a] = 1.0
        JG[self._gu_r * n + self._gu_c, self._gu_b] = 1j
        JG[self._gu_c * n + self._gu_r, self._gu_a] = 1.0
        JG[self._gu_c * n + self._gu_r, self._gu_b] = -1j
        self._JT, self._JG = JT, JG
        self._ld_flat = self._ld_e * (n + 1)
        nn = n * n
        # dλ = Re(c · F[i]) summed into parameter p, F = [vec S, vec Qg]:
        # log-diagonal 2 t_e S_ee (t_e filled in per call), T upper Re/Im 2 S_cr, 2j S_cr
        # (= −2 Im), Ĝ diagonal Qg_ee, Ĝ upper Re/Im 2 Qg_rc, −2j Qg_rc (= 2 Im)
        tu_i = self._tu_c * n + self._tu_r
        gu_i = nn + self._gu_r * n + self._gu_c
        self._gr_idx = np.concatenate(
            [self._ld_flat, tu_i, tu_i, nn + self._gd_e * (n + 1), gu_i, gu_i]
        )
        self._gr_par = np.concatenate(
            [self._ld_p, self._tu_a, self._tu_b, self._gd_p, self._gu_a, self._gu_b]
        )
        self._gr_coef = np.concatenate(
            [
                np.full(self._ld_p.size, 2.0 + 0j),
                np.full(self._tu_a.size, 2.0 + 0j),
                np.full(self._tu_b.size, 2.0j),
                np.ones(self._gd_p.size, complex),
                np.full(self._gu_a.size, 2.0 + 0j),
                np.full(self._gu_b.size, -2.0j),
            ]
        )

    # -- parameter <-> matrices ---------------------------------------------------------
    def x0(self) -> np.ndarray:
        """Osborne-balanced start (block norms), Ĝ = 0."""
        s = self.s
        k = s.nblocks
        A = np.abs(self.M) ** 2
        # N_ij = Frobenius norm of block (i, j) of M
        N = np.sqrt(np.add.reduceat(np.add.reduceat(A, s.start, axis=0), s.start, axis=1))
        logd = np.zeros(k)
        off = N * (1 - np.eye(k))
        for _ in range(20):
            r = np.sqrt((off**2 * np.exp(2 * (logd[:, None] - logd[None, :]))).sum(1))
            c = np.sqrt((off**2 * np.exp(2 * (logd[:, None] - logd[None, :]))).sum(0))
            ok = (r > 0) & (c > 0)
            if not ok.any():
                break
            step = np.where(ok, 0.5 * (np.log(np.where(ok, c, 1)) - np.log(np.where(ok, r, 1))), 0)
            logd += step
            if np.max(np.abs(step)) < 1e-3:
                break
        logd -= logd[-1]
        x = np.zeros(self.nx)
        if self.s.scalar_d:
            x[:k] = logd
        else:
            x[self._ld_p] = logd[s.entry_block[self._ld_e]]
        return x

    def matrices(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Block-diagonal T (n × n) and Ĝ (n × n) of the padded problem."""
        s = self.s
        n = self.n
        if s.scalar_d:
            lt = x[: s.nblocks] - x[s.nblocks - 1]
            T = np.diag(np.exp(np.clip(lt, -700, 700))[s.entry_block]).astype(complex)
            G = np.zeros((n, n), complex)
            G[s.real_entries, s.real_entries] = x[s.nblocks :]
            return T, G
        T = self._JT @ x
        # no clipping: an overflow gives inf, caught by f (no certificate there)
        T[self._ld_flat] = np.exp(x[self._ld_p])
        return T.reshape(n, n), (self._JG @ x).reshape(n, n)

    # -- objective ------------------------------------------------------------------------
    def f(self, x: np.ndarray, tau: float = math.inf) -> tuple[float, np.ndarray, float]:
        """(smoothed value, its gradient, true λ_max) at x.

        The smoothing is f_τ = λ₁ + log Σ exp(τ(λ_i − λ₁)) / τ (≥ λ₁, within log(n)/τ);
        its gradient is Σ π_i ∇λ_i with softmax weights π. τ = inf: f = λ₁. Non-finite
        intermediate values (overflowing scalings) give (inf, 0, inf): no certificate.
        """
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                out = self._f(x, tau, self.s, self.M)
            except np.linalg.LinAlgError:
                out = None
        if out is None or not (math.isfinite(out[0]) and math.isfinite(out[2])):
            return math.inf, np.zeros(self.nx), math.inf
        return out

    def _f(
        self, x: np.ndarray, tau: float, s: BlockStructure, M: np.ndarray
    ) -> tuple[float, np.ndarray, float] | None:
        if s.scalar_d:
            nb = s.nblocks
            # f is invariant to a common factor of T: measure log t against the last block
            t = np.exp(x[:nb] - x[nb - 1])[s.entry_block]
            Mt = (t[:, None] / t[None, :]) * M
            B = Mt.conj().T @ Mt
            if self.nreal:
                re = s.real_entries
                g = x[nb:]
                # j(Ĝ M̃ − M̃ᴴ Ĝ) with Ĝ real diagonal on the real entries
                GM = np.zeros_like(Mt)
                GM[re, :] = g[:, None] * Mt[re, :]
                B = B + 1j * (GM - GM.conj().T)
        else:
            T, G = self.matrices(x)
            # T is upper triangular (block-diagonal, triangular blocks): LAPACK trtri
            Tinv, info = _ztrtri(T)
            # max-entry product: within a factor n of cond₂(T), far cheaper than an SVD
            if info != 0 or not np.abs(T).max() * np.abs(Tinv).max() <= 1e12:
                return None
            Mt = T @ M @ Tinv
            GM = G @ Mt
            B = Mt.conj().T @ Mt + 1j * (GM - GM.conj().T)
        if not np.isfinite(B).all():
            return None
        lam, V = _eigh(B)
        lam1 = float(lam[-1])
        if math.isinf(tau):
            pi = np.ones(1)
            V = V[:, -1:]
            fval = lam1
        else:
            e = np.exp(tau * (lam - lam1))
            keep = e > 1e-12 * e.sum()
            e = e[keep]
            fval = lam1 + math.log(float(e.sum())) / tau
            pi = e / e.sum()
            V = V[:, keep]
        W = Mt @ V
        if s.scalar_d:
            grad = np.zeros(self.nx)
            P = Mt.conj().T @ W
            # dλ/d log t_e = 2 Re(|w_e|² − p̄_e v_e) + 2 Re(j(ū_e w_e − q̄_e v_e)), per vector
            ge = 2.0 * ((np.abs(W) ** 2 - (P.conj() * V).real) @ pi)
            if self.nreal:
                U = np.zeros_like(V)
                U[re] = g[:, None] * V[re]
                Q = Mt.conj().T @ U
                ge = ge + 2.0 * ((1j * (U.conj() * W - Q.conj() * V)).real @ pi)
                grad[nb:] = -2.0 * ((V[re].conj() * W[re]).imag @ pi)
            grad[:nb] = np.bincount(s.entry_block, weights=ge, minlength=nb)
            return fval, grad, lam1
        # dλ = 2 Re tr(dT S) with S = T⁻¹ R, R = w wᴴ − v pᴴ + j(w uᴴ − v qᴴ) (π-weighted,
        # p = M̃ᴴ w, u = Ĝ v, q = M̃ᴴ u), i.e. R = w zᴴ − v (M̃ᴴ z)ᴴ with z = w − j u;
        # dλ = tr(dĜ Qg) with Qg = j(w vᴴ − v wᴴ)
        Z = W - 1j * (G @ V)
        Wp, Vp = W * pi, V * pi
        R = Wp @ Z.conj().T - Vp @ (Z.conj().T @ Mt)
        S = Tinv @ R
        Qg = 1j * (Wp @ V.conj().T - Vp @ W.conj().T)
        # log-diagonal of T: dT_ee = t_e d(log t_e); a scalar-D block sums its entries
        c = self._gr_coef.copy()
        nld = self._ld_p.size
        c[:nld] *= T.ravel()[self._ld_flat]
        F = np.concatenate((S.ravel(), Qg.ravel()))
        gw = (c * F[self._gr_idx]).real
        return fval, np.bincount(self._gr_par, weights=gw, minlength=self.nx).astype(float), lam1


def _bfgs(
    fun: Any,
    x0: np.ndarray,
    tau: float,
    *,
    maxiter: int,
    target: float,
    rtol: float,
    H0: np.ndarray | None = None,
) -> tuple[np.ndarray, float, np.ndarray, float, np.ndarray, int]:
    """BFGS with a weak-Wolfe bisection line search (Lewis & Overton 2013) on fun(·, tau).

    Returns (final x, its smoothed value, inverse-Hessian estimate, best true λ₁ seen, the
    x of that λ₁, evaluations). Hand-written (not scipy.optimize.minimize): per-call
    overhead dominates on matrices this small, the search must track the best *certified*
    value (true λ₁) rather than the smoothed one, and the Hessian is carried between stages.
    """
    x = x0.copy()
    fx, gx, l1 = fun(x, tau)
    nev = 1
    best_l, best_x = l1, x.copy()
    n = x.size
    H = np.eye(n) if H0 is None else H0.copy()
    if not math.isfinite(fx) or best_l <= target:
        return x, fx, H, best_l, best_x, nev
    stall = 0
    for it in range(maxiter):
        gnorm = float(np.linalg.norm(gx))
        if gnorm <= 1e-13 * max(1.0, abs(fx)):
            break
        d = -H @ gx
        slope = float(gx @ d)
        if slope >= 0:
            H = np.eye(n)
            d = -gx
            slope = -(gnorm**2)
        lo, hi = 0.0, math.inf
        t = min(1.0, 1.0 / gnorm) if (it == 0 and H0 is None) else 1.0
        ok = False
        ft, gt = fx, gx
        xt = x
        for _ls in range(25):
            xt = x + t * d
            ft, gt, lt = fun(xt, tau)
            nev += 1
            if lt < best_l:
                best_l, best_x = lt, xt.copy()
            if not math.isfinite(ft) or ft > fx + 1e-4 * t * slope:
                hi = t
            elif float(gt @ d) < 0.9 * slope:
                lo = t
            else:
                ok = True
                break
            t = 0.5 * (lo + hi) if math.isfinite(hi) else min(2.0 * lo, 1e3)
        if best_l <= target:
            break
        if not ok and not (math.isfinite(ft) and ft < fx):
            break
        sk = xt - x
        yk = gt - gx
        sy = float(sk @ yk)
        decrease = fx - ft
        x, fx, gx = xt, ft, gt
        if sy > 1e-14 * float(np.linalg.norm(sk) * np.linalg.norm(yk)) and sy > 0:
            rho = 1.0 / sy
            Hy = H @ yk
            H = (
                H
                - rho * (np.outer(sk, Hy) + np.outer(Hy, sk))
                + (rho * rho * float(yk @ Hy) + rho) * np.outer(sk, sk)
            )
        if decrease <= rtol * max(abs(fx), 1e-300):
            stall += 1
            if stall >= 2:
                break
        else:
            stall = 0
    return x, fx, H, best_l, best_x, nev


# smoothing continuation: τ = κ / |λ₁(start)|; error of f_τ ≤ |λ₁| log(n) / κ
_KAPPAS_COLD = (30.0, 300.0, 3e3, 3e4, 3e5, 3e6)
_KAPPAS_WARM = (3e3, 3e4, 3e5, 3e6)
# A stage at κ stops when the smoothed value stalls to 0.01/κ relative (f_τ's minimiser is
# only within ~log(n)/κ of the true one, so polishing it further buys nothing; on the 8×8
# mixed benchmark this halves the evaluations, bounds unchanged to 1e-6), and the
# continuation ends once a whole stage improves the certified λ₁ by ≤ 10·rtol relative
# (stage improvements shrink ~10× per stage, so what is left is ~rtol). Both only stop
# iterating early: every iterate is a certificate, so the bound stays valid.
_STAGE_FRAC = 0.01
_STAGE_EXIT = 10.0


def _stage_frac(s: BlockStructure) -> float:
    """Stall tolerance of a continuation stage, relative, times κ (see _STAGE_FRAC).

    Zero (stages run to the strict tolerance) when every block is real: there the D-G
    infimum is typically approached only as the scalings grow without bound, with slow
    but steady progress that a looser stage tolerance cuts short (bounds 1-2 % loose
    instead of < 1 % on random 3×3 matrices with blocks [[-2, 0], [-1, 0]])."""
    return 0.0 if all(k == "real" for k in s.kind) else _STAGE_FRAC


def _upper(
    Mp: np.ndarray,
    s: BlockStructure,
    init: np.ndarray | None,
    lower: float,
    maxiter: int,
    rtol: float,
    H0: np.ndarray | None = None,
) -> tuple[float, np.ndarray, _UpperProblem, np.ndarray | None]:
    prob = _UpperProblem(Mp, s)
    # stop once the bound meets the certified lower bound (tolerance rtol on μ)
    if lower > 0:
        target = (lower * (1.0 + rtol)) ** 2
    else:
        target = -math.inf if s.real_entries.size == 0 else 0.0
    # cold start: Osborne balancing plus a small deterministic perturbation, which keeps
    # the start off the nonsmooth set where the top eigenvalue is multiple (unitary M, T = I)
    xc = prob.x0()
    xc = xc + 1e-2 * np.random.default_rng(12345).standard_normal(xc.size)
    kappas: tuple[float, ...] = _KAPPAS_COLD
    best_x, H = xc, None
    _, _, best_l = prob.f(xc)
    if init is not None and init.size == prob.nx and np.all(np.isfinite(init)):
        xw = np.asarray(init, float).copy()
        _, _, lw = prob.f(xw)
        if lw <= best_l:  # the previous frequency's scalings are the better start
            best_x, best_l, kappas = xw, lw, _KAPPAS_WARM
            H = H0 if (H0 is not None and H0.shape == (prob.nx, prob.nx)) else None
    if not math.isfinite(best_l):
        best_x = prob.x0()
        _, _, best_l = prob.f(best_x)
    # early stage exits only from a cold start: a warm start sits at the previous
    # frequency's (nonsmooth) optimum, where the first stages move slowly but far; with
    # early exits there, warm-started sweeps of repeated-scalar structures ended up to
    # 1.5 % above cold mussv (against 3e-4 without)
    cold = kappas is _KAPPAS_COLD
    frac = _stage_frac(s) if cold else 0.0
    for k, kappa in enumerate(kappas):
        if best_l <= target:
            break
        tau = kappa / max(abs(best_l), 1e-300)
        prev = best_l
        x, _, H, bl, bx, _ = _bfgs(
            prob.f,
            best_x,
            tau,
            maxiter=maxiter,
            target=target,
            rtol=max(rtol * 1e-2, 1e-12, frac / kappa),
            H0=H,
        )
        if bl < best_l:
            best_l, best_x = bl, bx
        if cold and k >= 1 and prev - best_l <= _STAGE_EXIT * rtol * abs(prev):
            break
    ub = math.sqrt(best_l) if best_l > 0 else 0.0
    return ub, best_x, prob, H


def _scalings(prob: _UpperProblem, x: np.ndarray, s: BlockStructure) -> MuScalings:
    T, G = prob.matrices(x)
    k = s.nblocks
    mags = np.empty(k)
    g = np.zeros(k)
    for i in range(k):
        sl = s.slc(i)
        ni = int(s.size[i])
        mags[i] = abs(np.linalg.det(T[sl, sl])) ** (1.0 / ni)
        if s.kind[i] == "real":
            g[i] = float(np.mean(np.diag(G[sl, sl]).real))
    scale = mags[-1]
    Tn = T / scale
    return MuScalings(
        d=mags / scale,
        g=g,
        D_left=Tn[np.ix_(s.col_idx, s.col_idx)],
        D_right=Tn[np.ix_(s.row_idx, s.row_idx)],
        G_hat=G[np.ix_(s.row_idx, s.col_idx)],
        x=x.copy(),
    )


# --------------------------------------------------------------------------------------
# Lower bound
# --------------------------------------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    nv = np.linalg.norm(v)
    return v / nv if nv > 0 else v


def _q_from_vectors(
    a: np.ndarray, w: np.ndarray, s: BlockStructure, real_as_complex: bool
) -> np.ndarray:
    """Structured Q (‖Q_i‖ = 1) aligned with a, w (the Packard–Doyle alignment)."""
    n = s.n
    Q = np.zeros((n, n), complex)
    for i, k in enumerate(s.kind):
        sl = s.slc(i)
        ai, wi = a[sl], w[sl]
        if k == "full":
            na, nw = np.linalg.norm(ai), np.linalg.norm(wi)
            if na > 0 and nw > 0:
                # unitary-on-the-span rank-one map a_i -> w_i |a_i| / |w_i|
                Q[sl, sl] = np.outer(wi / nw, ai.conj() / na)
            else:
                Q[sl, sl] = np.eye(int(s.size[i]))
        else:
            c = np.vdot(wi, ai)  # w_iᴴ a_i
            if abs(c) > 0:
                q = c.conjugate() / abs(c)
            else:
                q = 1.0
            if k == "real" and not real_as_complex:
                q = 1.0 if q.real >= 0 else -1.0
            Q[sl, sl] = q * np.eye(int(s.size[i]))
    return Q


def _verify(M: np.ndarray, delta: np.ndarray, s: BlockStructure, tol: float = 1e-9) -> float | None:
    """1/σ̄(Δ) if Δ has the structure and I − MΔ is singular to ``tol``, else None."""
    # structure: real blocks real scalar multiples of I, complex scalars multiples of I
    r0 = np.concatenate([[0], np.cumsum(s.rows)])
    c0 = np.concatenate([[0], np.cumsum(s.cols)])
    for i, k in enumerate(s.kind):
        blkm = delta[r0[i] : r0[i + 1], c0[i] : c0[i + 1]]
        if k != "full":
            dval = blkm[0, 0]
            if not np.allclose(
                blkm, dval * np.eye(blkm.shape[0]), rtol=0, atol=1e-14 * (1 + abs(dval))
            ):
                return None
            if k == "real" and dval.imag != 0:
                return None
    off = delta.copy()
    for i in range(s.nblocks):
        off[r0[i] : r0[i + 1], c0[i] : c0[i + 1]] = 0
    if np.any(off != 0):
        return None
    smax = float(np.linalg.norm(delta, 2))
    if not (smax > 0 and math.isfinite(smax)):
        return None
    MD = M @ delta
    sv = np.linalg.svd(np.eye(MD.shape[0]) - MD, compute_uv=False)
    if sv[-1] > tol * (1.0 + float(np.linalg.norm(MD, 2))):
        return None
    return 1.0 / smax


def _extract_delta(Qp: np.ndarray, s: BlockStructure) -> np.ndarray:
    return Qp[np.ix_(s.row_idx, s.col_idx)]


def _lower_from_q(
    M: np.ndarray, Mp: np.ndarray, Q: np.ndarray, s: BlockStructure
) -> tuple[float, np.ndarray | None, np.ndarray | None]:
    """Best verified lower bound from a structured Q, complex-only structures.

    (Structures with real blocks go through the batched refinement in ``_lower``.)
    """
    best: tuple[float, np.ndarray | None, np.ndarray | None] = (0.0, None, None)
    ev = np.linalg.eigvals(Mp @ Q)
    lam = ev[int(np.argmax(np.abs(ev)))]
    if abs(lam) == 0:
        return best
    Qd = Q / lam
    delta = _extract_delta(Qd, s)
    lb = _verify(M, delta, s)
    if lb is not None:
        best = (lb, delta, Q)
    return best


# With real blocks the complex power iteration only supplies starts for the real-eigenvalue
# refinement, and early iterates are better starts than the converged one (which
# converges to the complex relaxation's optimum): on 30 random 8×8 matrices with the
# benchmark's mixed structure, 12 iterations plus the iterates after 4 and 8 gave a mean
# lower bound 0.744 against 0.689 with 100 iterations, in less time.
_LOWER_SNAPS: tuple[int, ...] = (4, 8)
_LOWER_REAL_ITERS = 12
_LOWER_NTOP = 2  # largest eigenvalues of each candidate M Q refined (see _lower)
_LOWER_CHUNK = 8  # candidates per stacked verification
_LOWER_RQI_ITERS = 20  # Rayleigh-quotient / Newton steps per candidate eigenvalue
_LOWER_PRUNE = 0.9  # refinement stops for |λ| below this times the best converged one


def _lower(
    M: np.ndarray,
    Mp: np.ndarray,
    s: BlockStructure,
    restarts: int,
    rng: np.random.Generator,
    q0: np.ndarray | None,
    iters: int,
) -> tuple[float, np.ndarray | None, np.ndarray | None]:
    """Best verified lower bound over the starts, all starts processed as one stack.

    Candidates: the power iteration (Packard–Doyle, real blocks as complex) from the top
    singular vectors and from ``restarts`` random starts, plus the warm-start Q; with real
    blocks the iteration is cut at _LOWER_REAL_ITERS steps and its iterates after
    _LOWER_SNAPS steps are candidates too, and from each Q the real scalars are rounded to
    their sign and to their real part, plus the vertices ±I; each candidate's
    _LOWER_NTOP largest eigenvalues (and its largest real one) are driven onto the real
    axis by two-sided Rayleigh-quotient steps with a Newton step on Im λ
    (:func:`_rqi_real`). All of it runs as rows of stacked arrays, so the cost is a few
    stacked LAPACK calls instead of a Python loop per start, candidate and step.
    _LOWER_NTOP = 2 (was 3), _LOWER_RQI_ITERS = 20 (was 10, plus a re-refinement of the
    candidates those steps lost, by Newton steps on a fresh eigen-decomposition each) and
    pruning rows below _LOWER_PRUNE times the best converged |λ|: on 40 random 8×8
    matrices with the benchmark's structure (normalised to σ̄ = 1), mean lower bound 0.773
    against 0.764 (none lower by > 0.1 %), in ~35 % less time."""
    has_real = s.real_entries.size > 0
    best: tuple[float, np.ndarray | None, np.ndarray | None] = (0.0, None, None)
    n = s.n
    bt = _Batch(s)
    U, _, Vh = np.linalg.svd(Mp)
    B0 = [Vh[0].conj()]
    W0 = [U[:, 0]]
    for _ in range(restarts):
        B0.append(rng.standard_normal(n) + 1j * rng.standard_normal(n))
        W0.append(rng.standard_normal(n) + 1j * rng.standard_normal(n))
    K = len(B0)
    Mk = np.broadcast_to(Mp, (K, n, n))
    snap_out: list[tuple[np.ndarray, np.ndarray]] = []
    snaps = _LOWER_SNAPS if has_real else ()
    if has_real:
        iters = min(iters, _LOWER_REAL_ITERS)
    a, w, _beta = _power_batch(
        bt, Mk, np.array(B0), np.array(W0), iters, freeze=True, snaps=snaps, snap_out=snap_out
    )
    Qlist = list(_q_batch(bt, a, w))
    for a_, w_ in snap_out:
        Qlist.extend(_q_batch(bt, a_, w_))
    if q0 is not None and q0.shape == (n, n):
        Qlist.insert(0, q0)
    if not has_real:
        for Q in Qlist:
            r = _lower_from_q(M, Mp, Q, s)
            if r[0] > best[0]:
                best = r
        return best
    re_e = s.real_entries
    d0 = np.arange(n)
    # candidate Q stack: per start, real scalars rounded to their sign and to their real part
    cands = []
    for Q in Qlist:
        qr = Q[re_e, re_e].real
        for vals in (np.where(qr >= 0, 1.0, -1.0), qr):
            Qc = Q.copy()
            Qc[re_e, re_e] = vals
            cands.append(Qc)
    for sign in (1.0, -1.0):
        cands.append(sign * np.eye(n, dtype=complex))
    Qc = np.array(cands)
    C = Qc.shape[0]
    ev, X = np.linalg.eig(Mp @ Qc)
    # starts: the _LOWER_NTOP largest eigenvalues of each M Q, plus its largest (nearly)
    # real one when that is not among them (a real eigenvalue needs no refinement, and it
    # can sit below complex pairs of larger modulus, e.g. μ of a real repeated scalar)
    ntop = min(_LOWER_NTOP, n)
    aev = np.abs(ev)
    srt = np.argsort(-aev, axis=1)
    nearreal = np.abs(ev.imag) <= 1e-8 * aev
    kreal = np.argmax(np.where(nearreal, aev, -1.0), axis=1)
    extra = nearreal[np.arange(C), kreal] & ~np.any(srt[:, :ntop] == kreal[:, None], axis=1)
    order = np.concatenate([srt[:, :ntop], kreal[:, None]], axis=1)
    rows = np.repeat(np.arange(C), ntop + 1)
    lam0 = ev[rows, order.ravel()]
    keep = (np.abs(lam0) > 0) & np.column_stack([np.ones((C, ntop), bool), extra]).ravel()
    rows, lam0 = rows[keep], lam0[keep]
    if rows.size == 0:
        return best
    # right eigenvector of each chosen eigenvalue and its left one (row of X⁻¹), the start
    # of the two-sided Rayleigh-quotient / Newton refinement (_rqi_real: shifted solves,
    # several times cheaper than a fresh eigen-decomposition per step)
    j = order.ravel()[keep]
    Xr = X[rows]
    r_ = np.arange(rows.size)
    x0 = Xr[r_, :, j]
    rhs = np.zeros((rows.size, n, 1), complex)
    rhs[r_, j, 0] = 1.0
    try:
        y0 = np.linalg.solve(_ct(Xr), rhs)[:, :, 0]
    except np.linalg.LinAlgError:
        y0 = x0.copy()  # defective start: the Rayleigh-quotient steps recover a left vector
    Qcr = Qc[rows]
    fb = Qcr[:, s.start, s.start]
    f0 = np.where(bt.isreal_b, fb.real, 1.0).astype(complex)
    Qb = Qcr.copy()
    Qb[:, d0[bt.real_e], d0[bt.real_e]] = 1.0
    x0 = x0 / np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = y0 / np.maximum(np.linalg.norm(y0, axis=1, keepdims=True), 1e-300)
    f2, lamc, conv = _rqi_real(
        bt,
        np.broadcast_to(Mp, Qb.shape),
        Qb,
        f0,
        lam0,
        x0,
        y0,
        real=True,
        iters=_LOWER_RQI_ITERS,
        prune=_LOWER_PRUNE,
    )
    lamr = np.where(conv, lamc.real, 0.0)
    Qf = Qb * f2[:, bt.eb][:, :, None]
    # (candidates the Rayleigh-quotient steps lose are dropped: with _LOWER_RQI_ITERS
    # steps few are, and re-refining them with a fresh eigen-decomposition per step cost
    # ~20 % of the lower bound on the 8×8 benchmark without raising it on 40 random cases)
    okr = conv & (np.abs(lamr) > 1e-200)  # 1/λ must not overflow
    if not okr.any():
        return best
    Qf = Qf[okr]
    lamr = lamr[okr]
    Qd = Qf / lamr[:, None, None]
    Qd[:, d0[bt.real_e], d0[bt.real_e]] = Qd[:, d0[bt.real_e], d0[bt.real_e]].real
    deltas = Qd[:, s.row_idx][:, :, s.col_idx]
    # candidates ranked by the bound they would certify, |λ| / σ̄(Q) (Q block-diagonal:
    # σ̄ is the largest block norm), then screened in chunks of _LOWER_CHUNK by the stacked
    # check and fully checked (structure included) from the best down: most of the stack
    # never needs its SVDs, since the first chunk almost always holds the winner
    sq = np.max(np.abs(Qf[:, d0[~bt.full_e], d0[~bt.full_e]]), axis=1, initial=0.0)
    for i in bt.full_blocks:
        sl = s.slc(i)
        sq = np.maximum(sq, np.linalg.norm(Qf[:, sl, sl], 2, axis=(1, 2)))
    est = np.abs(lamr) / np.where(sq > 0, sq, np.inf)
    order = np.argsort(-est, kind="stable")
    for c0 in range(0, order.size, _LOWER_CHUNK):
        ch = order[c0 : c0 + _LOWER_CHUNK]
        v = _verify_batch(bt, np.broadcast_to(M, (ch.size,) + M.shape), deltas[ch])
        hit: tuple[float, np.ndarray | None, np.ndarray | None] = best
        for jj in np.argsort(-v, kind="stable"):
            if v[jj] <= 0:
                break
            j = ch[jj]
            lb = _verify(M, deltas[j].copy(), s)
            if lb is not None:
                hit = (lb, deltas[j].copy(), Qf[j].copy())
                break
        if hit[1] is not None:
            # a later chunk ranks lower by |λ| / σ̄(Q), which is what its verified bound is
            return hit
    return best


# --------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------
def mussv(
    M: Any,
    blk: Any,
    *,
    restarts: int = 4,
    init: MuScalings | MuBounds | None = None,
    maxiter: int = 200,
    rtol: float = 1e-6,
    seed: int | None = 0,
) -> MuBounds:
    """Upper and lower bounds on the structured singular value μ_Δ(M) (dimensionless).

    Parameters
    ----------
    M : array_like, shape (Σc_i, Σr_i)
        Complex matrix (for a frequency response: the value at one frequency).
    blk : array_like of int, shape (k, 2)
        Block structure, MATLAB ``mussv`` convention: ``[-n, 0]`` real repeated scalar,
        ``[n, 0]`` complex repeated scalar, ``[r, c]`` full complex r × c block.
    restarts : int
        Random restarts of the power iteration (lower bound), besides a deterministic start.
    init : MuScalings or MuBounds, optional
        Warm start (scalings and lower-bound Q) from a previous call on a nearby matrix.
    maxiter : int
        BFGS iterations per start for the upper bound.
    rtol : float
        The upper-bound iteration stops when it is within ``rtol`` (relative) of the lower
        bound, or when it stops improving by ``rtol/100`` relative.
    seed : int or None
        Seed of the restarts (reproducible by default).

    Returns
    -------
    MuBounds
        ``.upper`` certified by ``.scalings``, ``.lower`` certified by ``.delta``.

    Raises
    ------
    ValueError
        Non-finite M, ``blk`` not matching M's shape, or an unknown block kind.

    Examples
    --------
    A single full block: μ is the largest singular value.

    >>> import numpy as np
    >>> M = np.array([[1.0, 2.0], [0.5, -1.0j]])
    >>> b = mussv(M, [[2, 2]])
    >>> bool(abs(b.upper - np.linalg.norm(M, 2)) < 1e-6 and abs(b.lower - b.upper) < 1e-6)
    True

    A real scalar seeing a purely imaginary gain cannot destabilise: μ = 0.

    >>> mussv(np.array([[2j]]), [[-1, 0]]).upper
    0.0
    """
    from . import systems as _systems

    M = _systems.as_matrix(M, "M")  # a static StateSpace/tf is its D (robust/systems.py)
    s = parse_blk(blk)
    Mc = _check_matrix(M, s)
    if not (isinstance(restarts, int | np.integer) and restarts >= 0):
        raise ValueError(f"restarts = {restarts!r}; expected an integer >= 0")
    return _mussv(Mc, s, restarts=int(restarts), init=init, maxiter=maxiter, rtol=rtol, seed=seed)


def _g_mask(prob: _UpperProblem) -> np.ndarray:
    """Entries of the parameter vector x that are Ĝ (they scale like M; log T does not)."""
    mask = np.zeros(prob.nx, bool)
    if prob.s.scalar_d:
        mask[prob.s.nblocks :] = True
    else:
        for what, _i, off, ln in prob.layout:
            if what in ("g", "H"):
                mask[off : off + ln] = True
    return mask


def _certified_upper(M: np.ndarray, sc: MuScalings) -> float:
    """√λ_max of the certificate matrix of the *returned* scalings on the caller's M.

    Evaluated exactly as a user checks it (``D_left M D_right⁻¹``), so ``.upper`` is the
    value the scalings certify, not the optimiser's internal estimate (which used other,
    renormalised matrices and differs by rounding, more when T is badly conditioned)."""
    Mt = sc.D_left @ M @ np.linalg.inv(sc.D_right)
    GM = sc.G_hat @ Mt
    B = Mt.conj().T @ Mt + 1j * (GM - GM.conj().T)
    lam = float(np.linalg.eigvalsh(B)[-1])
    if not math.isfinite(lam):
        return math.inf
    return math.sqrt(lam) if lam > 0 else 0.0


def _certified_upper_batch(
    M: np.ndarray, D_left: np.ndarray, D_right: np.ndarray, G_hat: np.ndarray
) -> np.ndarray:
    """:func:`_certified_upper` on stacks (same formula, stacked LAPACK calls)."""
    Mt = D_left @ M @ np.linalg.inv(D_right)
    GM = G_hat @ Mt
    B = _ct(Mt) @ Mt + 1j * (GM - _ct(GM))
    lam = np.linalg.eigvalsh(B)[:, -1]
    lam = np.where(np.isfinite(lam), lam, math.inf)
    return np.sqrt(np.maximum(lam, 0.0))


def _mussv(
    Mc: np.ndarray,
    s: BlockStructure,
    *,
    restarts: int,
    init: MuScalings | MuBounds | None,
    maxiter: int,
    rtol: float,
    seed: int | None,
    iters: int = 100,
) -> MuBounds:
    # μ(cM) = |c| μ(M): compute on M / σ̄(M) so every tolerance and the optimiser's path
    # are the same whatever the size of M (exact scale invariance up to rounding), then
    # scale the bounds and certificates back.
    scale = float(np.linalg.norm(Mc, 2)) if Mc.size else 0.0
    if not (scale > 0 and math.isfinite(scale)):
        scale = 1.0
    Mn = Mc / scale
    Mp = _pad(Mn, s)
    x0, q0, H0 = None, None, None
    if isinstance(init, MuBounds):
        x0, q0, H0 = init.scalings.x, init.q, init.hess
    elif isinstance(init, MuScalings):
        x0 = init.x
    elif init is not None:
        raise ValueError(f"init is {type(init).__name__}; expected MuScalings, MuBounds or None")
    rng = np.random.default_rng(seed)
    lbn, delta, Q = _lower(Mn, Mp, s, restarts, rng, q0, iters)
    lb = 0.0
    if delta is not None and lbn > 0:
        delta = delta / scale
        v = _verify(Mc, delta, s)  # re-verified on the caller's M
        if v is not None:
            lb = v
        else:
            delta, Q = None, None
    else:
        delta, Q = None, None
    prob = _UpperProblem(Mp, s)
    gm = _g_mask(prob)
    if x0 is not None:
        x0 = np.asarray(x0, float).copy()
        if x0.size == prob.nx:
            x0[gm] /= scale  # stored in the caller's units of M
    _, x, prob, H = _upper(Mp, s, x0, lb / scale, maxiter, rtol, H0)
    sc = _scalings(prob, x, s)
    xs = sc.x.copy()
    xs[gm] *= scale
    sc = MuScalings(
        d=sc.d, g=sc.g * scale, D_left=sc.D_left, D_right=sc.D_right, G_hat=sc.G_hat * scale, x=xs
    )
    return MuBounds(
        upper=_certified_upper(Mc, sc),
        lower=float(lb),
        delta=delta,
        scalings=sc,
        q=Q,
        hess=H,
    )


@dataclass(frozen=True)
class MuSweep:
    """μ bounds over frequency.

    Attributes
    ----------
    omega : ndarray (N,)
        Frequencies (rad/s).
    upper, lower : ndarray (N,)
        μ bounds per frequency (dimensionless).
    scalings : list of MuScalings
        D-G scalings per frequency (for D-K iteration's per-block fits).
    bounds : list of MuBounds
        Full result per frequency (including the destabilising Δ).
    """

    omega: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    scalings: list[MuScalings]
    bounds: list[MuBounds] = field(repr=False)

    @property
    def peak_upper(self) -> float:
        """Largest upper bound over the grid (dimensionless)."""
        return float(np.max(self.upper))

    @property
    def peak_lower(self) -> float:
        """Largest lower bound over the grid (dimensionless)."""
        return float(np.max(self.lower))

    @property
    def omega_peak(self) -> float:
        """Frequency of the largest upper bound (rad/s)."""
        return float(self.omega[int(np.argmax(self.upper))])


def freqresp(sys: Any, omega: np.ndarray) -> np.ndarray:
    """Frequency response C (jωI − A)⁻¹ B + D of a continuous StateSpace, shape (N, p, m).

    One batched LU solve over all frequencies (numpy), after reducing A to Hessenberg form
    once (scipy), which keeps the solves well conditioned and cheap.

    Examples
    --------
    >>> import control
    >>> G = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    >>> bool(abs(freqresp(G, np.array([1.0]))[0, 0, 0] - 1 / (1j + 1)) < 1e-12)
    True
    """
    import control
    import scipy.linalg

    from . import systems as _systems

    if not isinstance(sys, control.StateSpace) or _systems.is_discrete(sys):
        return _systems.freqresp(_systems.as_system(sys, "sys"), omega)  # e^{jω dt}, FRD, tf
    A = np.asarray(sys.A, float)
    B = np.asarray(sys.B, float)
    C = np.asarray(sys.C, float)
    D = np.asarray(sys.D, float)
    om = np.asarray(omega, float)
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D.astype(complex), (om.size, *D.shape)).copy()
    H, Z = scipy.linalg.hessenberg(A, calc_q=True)
    Bh = Z.T @ B
    Ch = C @ Z
    S = 1j * om[:, None, None] * np.eye(n)[None] - H[None]
    X = np.linalg.solve(S, np.broadcast_to(Bh.astype(complex), (om.size, *Bh.shape)))
    return Ch[None] @ X + D[None]


# --------------------------------------------------------------------------------------
# Batched sweep (scalar-D structures): all frequencies advance together
# --------------------------------------------------------------------------------------
# Why batched: on 5..10-sized matrices one numpy/LAPACK call costs ~10 µs of overhead and
# ~1 µs of arithmetic, so a per-frequency loop is overhead-bound. Stacking the N frequencies
# into (N, n, n) arrays pays the overhead once per iteration. Hand-written (no library
# offers a batched mixed-μ bound); the maths is that of _UpperProblem and the
# Packard-Doyle power iteration.

_LT_CLIP = 30.0  # |log t_i − log t_last| ≤ 30: D ratios up to e^60, far beyond useful
_SWEEP_KAPPAS = (30.0, 3e3, 3e5, 3e7)
_SWEEP_MAXITER = (20, 20, 20, 60)
_SWEEP_LS = 8
_LS_MULTI = 3  # trial steps per row and line-search round after the first


class _Batch:
    """Index helpers of a scalar-D structure for stacked evaluation."""

    def __init__(self, s: BlockStructure):
        self.s = s
        self.n = s.n
        self.k = s.nblocks
        self.eb = s.entry_block
        self.E = np.zeros((s.n, s.nblocks))
        self.E[np.arange(s.n), s.entry_block] = 1.0
        self.re = s.real_entries
        self.nreal = len(s.real_entries)
        self.nx = s.nblocks + self.nreal
        self.Gsel = np.zeros((self.nreal, s.n))  # ĝ (per real entry) -> padded diagonal
        self.Gsel[np.arange(self.nreal), s.real_entries] = 1.0
        isfull = np.array([k == "full" for k in s.kind])
        self.isreal_b = np.array([k == "real" for k in s.kind])
        self.full_e = isfull[self.eb]
        self.real_e = self.isreal_b[self.eb]
        self.full_blocks = [i for i in range(self.k) if isfull[i]]
        self.Qb_mask = np.zeros((s.n, s.n), bool)  # block-diagonal support
        for i in range(self.k):
            sl = s.slc(i)
            self.Qb_mask[sl, sl] = True
        # real entry -> its block's log t (1x1 real blocks in a scalar-D structure)
        self.Rsel = np.zeros((self.nreal, s.nblocks))
        self.Rsel[np.arange(self.nreal), s.entry_block[s.real_entries]] = 1.0

    def t_of(self, X: np.ndarray) -> np.ndarray:
        nb = self.k
        lt = np.clip(X[:, :nb] - X[:, nb - 1 : nb], -_LT_CLIP, _LT_CLIP)
        return np.exp(lt)[:, self.eb]


def _ct(A: np.ndarray) -> np.ndarray:
    return A.conj().swapaxes(-1, -2)


def _f_batch(
    bt: _Batch, Mp: np.ndarray, X: np.ndarray, tau: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked _UpperProblem.f for scalar-D structures: (f_τ, ∇f_τ, λ₁) per row of X
    (``tau`` None: the unsmoothed λ₁, without gradient)."""
    m = X.shape[0]
    nb = bt.k
    t = bt.t_of(X)
    Mt = (t[:, :, None] / t[:, None, :]) * Mp
    MtH = _ct(Mt)
    B = MtH @ Mt
    if bt.nreal:
        # j(Ĝ M̃ − M̃ᴴ Ĝ) with Ĝ real diagonal, nonzero on the real entries only
        gfull = X[:, nb:] @ bt.Gsel  # (m, n)
        GM = gfull[:, :, None] * Mt
        B += 1j * (GM - _ct(GM))
    if tau is None:
        try:
            lam1 = np.linalg.eigvalsh(B)[:, -1]
        except np.linalg.LinAlgError:
            lam1 = np.full(m, math.inf)
        return lam1, np.zeros((m, 0)), lam1
    try:
        lam, V = np.linalg.eigh(B)
    except np.linalg.LinAlgError:  # only with overflowing data; no certificate here
        return np.full(m, math.inf), np.zeros((m, bt.nx)), np.full(m, math.inf)
    lam1 = lam[:, -1].copy()
    e = np.exp(tau[:, None] * (lam - lam1[:, None]))
    S = e.sum(axis=1)
    fval = lam1 + np.log(S) / tau
    pi = e / S[:, None]
    # only eigenvectors with a non-negligible softmax weight enter the gradient (λ ascending:
    # the last columns); one common count for the stack
    r = int(np.max(np.count_nonzero(pi > 1e-14, axis=1)))
    if r < pi.shape[1]:
        pi, V = pi[:, -r:], V[:, :, -r:]
    W = Mt @ V
    grad = np.empty((m, bt.nx))
    # dλ/d log t_e = 2 Re(w̄_e z_e − v̄_e (M̃ᴴ z)_e) with z = w − j Ĝ v (the terms |w_e|² −
    # Re(p̄_e v_e) of M̃ᴴM̃ and the j(ĜM̃ − M̃ᴴĜ) terms in one product)
    if bt.nreal:
        Z = W - 1j * (gfull[:, :, None] * V)
        grad[:, nb:] = -2.0 * np.einsum("mej,mj->me", (V[:, bt.re].conj() * W[:, bt.re]).imag, pi)
    else:
        Z = W
    R = (W.conj() * Z).real - (V.conj() * (MtH @ Z)).real
    grad[:, :nb] = (2.0 * np.einsum("mej,mj->me", R, pi)) @ bt.E
    bad = ~np.isfinite(fval)
    if bad.any():
        fval[bad] = math.inf
        lam1[bad] = math.inf
        grad[bad] = 0.0
    return fval, grad, lam1


# Bounded (Young-Newlin-Doyle) coordinates of the G scaling, batched sweep. With Ĝ = β γ
# on a real entry and D there scaled by (1 + γ²)^(-1/2) (the YND form
# σ̄((I + G²)^(-1/4) (D M D⁻¹/β − jG) (I + G²)^(-1/4)) ≤ 1 written as the FTD condition),
# the optimum often lies at γ → ∞: the real parameter decouples (its D → 0, G/D → ∞),
# and in the raw coordinates (log t, ĝ) the bound approaches its limit only like 1/ĝ, so
# BFGS crawls (|ĝ| in the hundreds after dozens of iterations, still ~0.1 % loose). Here
# γ = tan((π/2) sin θ) and log t_e = log t'_e + ½ log cos((π/2) sin θ): the limits γ = ±∞
# are the finite points θ = ±π/2, where f is smooth and stationary (the bound's distance
# to its limit, O(1/γ), is O((θ ∓ π/2)²)), so BFGS converges there superlinearly.
# cos((π/2) sin θ) is clamped at _YND_CMIN (γ ≤ 1e7 β; the limit is within ~1e-7 relative).
_YND_CMIN = 1e-7


def _z_to_x(bt: _Batch, Z: np.ndarray, gs: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """x = [log t, ĝ] from the bounded coordinates z = [log t', θ] (rows), and the pieces
    of the chain rule. ``gs``: per-row scale β of ĝ = β γ."""
    nb = bt.k
    th = Z[:, nb:]
    phi = (0.5 * math.pi) * np.sin(th)
    c = np.cos(phi)
    sn = np.sin(phi)
    clamp = c < _YND_CMIN
    c = np.maximum(c, _YND_CMIN)
    gam = sn / c
    X = Z.copy()
    X[:, nb:] = gs[:, None] * gam
    X[:, :nb] += (0.5 * np.log(c)) @ bt.Rsel
    return X, (th, c, gam, clamp)


def _x_to_z(bt: _Batch, X: np.ndarray, gs: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_z_to_x` (finite ĝ)."""
    nb = bt.k
    gam = X[:, nb:] / gs[:, None]
    th = np.arcsin(np.clip(np.arctan(gam) / (0.5 * math.pi), -1.0, 1.0))
    c = np.maximum(1.0 / np.sqrt(1.0 + gam * gam), _YND_CMIN)
    Z = X.copy()
    Z[:, nb:] = th
    Z[:, :nb] -= (0.5 * np.log(c)) @ bt.Rsel
    return Z


def _f_batch_z(
    bt: _Batch, Mp: np.ndarray, Z: np.ndarray, tau: np.ndarray | None, gs: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_f_batch in the bounded coordinates z (``gs`` None or no real entries: z = x)."""
    if gs is None or bt.nreal == 0:
        return _f_batch(bt, Mp, Z, tau)
    X, (th, c, gam, clamp) = _z_to_x(bt, Z, gs)
    fval, gx, lam1 = _f_batch(bt, Mp, X, tau)
    if tau is None:
        return fval, gx, lam1
    nb = bt.k
    gz = gx.copy()
    # dĝ/dθ = β (π/2) cos θ / c², d log t_e/dθ = −(γ/2) (π/2) cos θ (c = cos φ)
    dphi = (0.5 * math.pi) * np.cos(th)
    gl = gx[:, :nb] @ bt.Rsel.T
    gz[:, nb:] = np.where(clamp, 0.0, dphi * (gs[:, None] * gx[:, nb:] / (c * c) - 0.5 * gam * gl))
    return fval, gz, lam1


def _bfgs_batch(
    bt: _Batch,
    Mp: np.ndarray,
    X0: np.ndarray,
    tau: np.ndarray,
    H: np.ndarray,
    target: np.ndarray,
    *,
    maxiter: int,
    rtol: float,
    fresh: np.ndarray,
    max_ls: int = 25,
    gs: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """_bfgs on every row at once; rows drop out as they finish. Returns (H, best λ₁, its x,
    evaluations per row). ``gs`` given: X is in the bounded coordinates of _f_batch_z."""
    m, nx = X0.shape
    X = X0.copy()
    fx, gx, l1 = _f_batch_z(bt, Mp, X, tau, gs)
    best_l, best_x = l1.copy(), X.copy()
    nev = np.ones(m, int)
    act = np.isfinite(fx) & (best_l > target)
    stall = np.zeros(m, int)
    eye = np.eye(nx)
    # Rows whose H was just reset after a failed line search. H is carried over from the
    # previous (100× less smooth) stage, so its step can be far too long for the short
    # line search; dropping such a row as "converged" left bounds 10-50 % loose. Instead
    # retry once with steepest descent of length min(1, 1/‖g‖); drop only if that fails.
    reset = fresh.copy()
    for _it in range(maxiter):
        idx = np.flatnonzero(act)
        if idx.size == 0:
            break
        g = gx[idx]
        gn = np.linalg.norm(g, axis=1)
        stop = gn <= 1e-13 * np.maximum(1.0, np.abs(fx[idx]))
        d = -np.einsum("mij,mj->mi", H[idx], g)
        slope = np.einsum("mi,mi->m", g, d)
        badd = slope >= 0
        if badd.any():
            H[idx[badd]] = eye
            d[badd] = -g[badd]
            slope[badd] = -(gn[badd] ** 2)
        tt = np.where(reset[idx], np.minimum(1.0, 1.0 / np.maximum(gn, 1e-300)), 1.0)
        lo = np.zeros(idx.size)
        hi = np.full(idx.size, math.inf)
        ok = np.zeros(idx.size, bool)
        done = stop.copy()
        xt = X[idx].copy()
        ft = fx[idx].copy()
        gt = g.copy()
        Mi = Mp[idx]
        taui = tau[idx]
        fxi = fx[idx]
        for _ls in range(max_ls):
            j = np.flatnonzero(~done)
            if j.size == 0:
                break
            if _ls == 0:
                tk = tt[j, None]
            else:
                # from the second round on, _LS_MULTI trial steps per row in one stacked
                # call: the points the sequential bisection (or doubling, while no upper
                # end is known) would try next if each trial were too long (most rows
                # that get here are backtracking). A row costs ~7 µs, a call ~100-200 µs:
                # on the benchmark's mixed sweep 358 stacked evaluations instead of 495,
                # every bound equal or lower (by up to 5e-4 relative).
                kk = 2.0 ** -np.arange(1, _LS_MULTI + 1)
                fin = np.isfinite(hi[j])
                hij = np.where(fin, hi[j], 0.0)
                tk = np.where(
                    fin[:, None],
                    lo[j, None] + (hij - lo[j])[:, None] * kk[None, :],
                    np.minimum(lo[j, None] / kk[None, :], 1e3),
                )
            nk = tk.shape[1]
            xk = X[idx[j]][:, None, :] + tk[:, :, None] * d[j][:, None, :]
            fk, gk, lk = _f_batch_z(
                bt,
                np.repeat(Mi[j], nk, axis=0),
                xk.reshape(-1, nx),
                np.repeat(taui[j], nk),
                None if gs is None else np.repeat(gs[idx[j]], nk),
            )
            fk, gk, lk = fk.reshape(-1, nk), gk.reshape(-1, nk, nx), lk.reshape(-1, nk)
            nev[idx[j]] += nk
            kb = np.argmin(lk, axis=1)
            r_ = np.arange(j.size)
            imp = lk[r_, kb] < best_l[idx[j]]
            if imp.any():
                best_l[idx[j[imp]]] = lk[r_, kb][imp]
                best_x[idx[j[imp]]] = xk[r_, kb][imp]
            arm = ~np.isfinite(fk) | (fk > fxi[j, None] + 1e-4 * tk * slope[j, None])
            # the curvature (Wolfe) condition only from the second trial on: a first trial
            # with sufficient decrease is taken as it is (the BFGS update is skipped when
            # it would not stay positive definite), which saves the expansion steps that
            # cost ~5 % of a sweep
            cur = ~arm & (np.einsum("mki,mi->mk", gk, d[j]) < 0.9 * slope[j, None]) & (_ls > 0)
            okk = ~arm & ~cur
            anyok = okk.any(axis=1)
            # accepted: the longest step meeting both conditions; otherwise the bracket
            # shrinks to (longest too-short step, shortest too-long step beyond it) and
            # the row carries its lowest smoothed value (used if the search runs out)
            ka = np.argmax(np.where(okk, tk, -np.inf), axis=1)
            fsafe = np.where(np.isfinite(fk), fk, np.inf)
            kf = np.where(anyok, ka, np.argmin(fsafe, axis=1))
            xt[j], ft[j], gt[j] = xk[r_, kf], fk[r_, kf], gk[r_, kf]
            lo_n = np.maximum(lo[j], np.max(np.where(cur, tk, 0.0), axis=1))
            hi_n = np.minimum(
                hi[j], np.min(np.where(arm & (tk > lo_n[:, None]), tk, np.inf), axis=1)
            )
            lo[j], hi[j] = lo_n, hi_n
            ok[j] |= anyok
            done[j] |= anyok
        reached = best_l[idx] <= target[idx]
        fail = stop | (~ok & ~(np.isfinite(ft) & (ft < fxi)))
        retry = fail & ~stop & ~reached & ~reset[idx]
        H[idx[retry]] = eye
        reset[idx] = retry
        fail &= ~retry
        upd = ~fail & ~reached & ~retry
        sk = xt - X[idx]
        yk = gt - g
        sy = np.einsum("mi,mi->m", sk, yk)
        dec = fxi - ft
        u = idx[upd]
        X[u], fx[u], gx[u] = xt[upd], ft[upd], gt[upd]
        good = (
            upd & (sy > 0) & (sy > 1e-14 * np.linalg.norm(sk, axis=1) * np.linalg.norm(yk, axis=1))
        )
        if good.any():
            gi = idx[good]
            s_, y_ = sk[good], yk[good]
            rho = 1.0 / sy[good]
            Hg = H[gi]
            Hy = np.einsum("mij,mj->mi", Hg, y_)
            yHy = np.einsum("mi,mi->m", y_, Hy)
            H[gi] = (
                Hg
                - rho[:, None, None]
                * (s_[:, :, None] * Hy[:, None, :] + Hy[:, :, None] * s_[:, None, :])
                + (rho * rho * yHy + rho)[:, None, None] * (s_[:, :, None] * s_[:, None, :])
            )
        small = dec <= rtol * np.maximum(np.abs(ft), 1e-300)
        stall[idx] = np.where(small, stall[idx] + 1, 0)
        act[idx[fail | reached | (upd & (stall[idx] >= 2))]] = False
    return H, best_l, best_x, nev


def _osborne_batch(bt: _Batch, Mp: np.ndarray) -> np.ndarray:
    """Osborne balancing of the block-norm matrices, all frequencies (log d, last = 0)."""
    s = bt.s
    A = np.abs(Mp) ** 2
    Nb = np.sqrt(np.add.reduceat(np.add.reduceat(A, s.start, axis=1), s.start, axis=2))
    k = bt.k
    off2 = (Nb * (1 - np.eye(k))) ** 2
    logd = np.zeros((Mp.shape[0], k))
    for _ in range(20):
        ex = off2 * np.exp(2 * (logd[:, :, None] - logd[:, None, :]))
        r = np.sqrt(ex.sum(2))
        c = np.sqrt(ex.sum(1))
        ok = (r > 0) & (c > 0)
        step = np.where(ok, 0.5 * (np.log(np.where(ok, c, 1)) - np.log(np.where(ok, r, 1))), 0)
        logd += step
        if np.max(np.abs(step)) < 1e-3:
            break
    return logd - logd[:, -1:]


def _upper_batch(
    bt: _Batch,
    Mp: np.ndarray,
    X0: np.ndarray,
    lower: np.ndarray,
    rtol: float,
    kappas: Sequence[float],
    maxiter: int | Sequence[int],
    H: np.ndarray | None = None,
    max_ls: int = 25,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Smoothing continuation + batched BFGS from X0. Returns (λ₁ best, x best, H,
    settled), settled: the row reached its target or its last stage stopped improving
    (_STAGE_EXIT)."""
    m = Mp.shape[0]
    nb = bt.k
    # μ(cM) = |c| μ(M): optimise on M / ‖M‖_F per row (Ĝ scales like M, log T not), so the
    # optimiser's absolute thresholds (gradient norm, first step length) mean the same at
    # every frequency. Unnormalised, rows in the roll-off (‖M‖ ~ 1e-5, λ₁ ~ 1e-10) took
    # steps of ~1e-10, stalled at once and relied on the later guards (once 5× loose).
    # Only with real blocks: complex structures keep their earlier path exactly, since
    # D-K is sensitive to which (equally good) D scalings a sweep returns (the benchmark
    # design's μ moved 1.0417 -> 1.0520 with normalised complex sweeps).
    nrm = np.ones(m)
    if bt.nreal:
        nrm = np.sqrt(np.einsum("mij,mij->m", Mp.conj(), Mp).real)
        nrm = np.where(np.isfinite(nrm) & (nrm > 0), nrm, 1.0)
    Mp = Mp / nrm[:, None, None]
    X0 = X0.copy()
    X0[:, nb:] /= nrm[:, None]
    lower = lower / nrm
    no_real = bt.nreal == 0
    target = np.where(lower > 0, (lower * (1.0 + rtol)) ** 2, -math.inf if no_real else 0.0)
    _, _, best_l = _f_batch(bt, Mp, X0, None)
    gs = None
    best_x = X0.copy()
    if bt.nreal:
        # ĝ = β γ in the bounded coordinates: β the row's current bound (or a fallback)
        gs = np.sqrt(np.where(np.isfinite(best_l), np.maximum(best_l, 0.0), 0.0))
        gs = np.maximum(gs, 1e-3)
        best_x = _x_to_z(bt, X0, gs)
        # the round trip is exact except where X0's ĝ lies beyond the clamp (|ĝ| > β/
        # _YND_CMIN for this row's β): start from the value of the point actually
        # represented, and return X0 itself wherever nothing better is found
        l_x0 = best_l
        best_l = _f_batch_z(bt, Mp, best_x, None, gs)[2]
    fresh = np.ones(m, bool) if H is None else np.zeros(m, bool)
    if H is None:
        H = np.broadcast_to(np.eye(bt.nx), (m, bt.nx, bt.nx)).copy()
    iters = [maxiter] * len(kappas) if isinstance(maxiter, int) else list(maxiter)
    live = np.ones(m, bool)
    for k, (kappa, maxit) in enumerate(zip(kappas, iters, strict=True)):
        idx = np.flatnonzero(live & (best_l > target) & np.isfinite(best_l))
        if idx.size == 0:
            break
        tau = kappa / np.maximum(np.abs(best_l[idx]), 1e-300)
        prev = best_l[idx].copy()
        Hn, bl, bx, _ = _bfgs_batch(
            bt,
            Mp[idx],
            best_x[idx],
            tau,
            H[idx],
            target[idx],
            maxiter=maxit,
            rtol=max(rtol * 1e-2, 1e-12, _stage_frac(bt.s) / kappa),
            fresh=fresh[idx],
            max_ls=max_ls,
            gs=None if gs is None else gs[idx],
        )
        fresh[idx] = False
        H[idx] = Hn
        better = bl < best_l[idx]
        best_l[idx[better]] = bl[better]
        best_x[idx[better]] = bx[better]
        if k >= 1:  # as _upper: a stage that no longer moves the bound ends the row
            live[idx[prev - best_l[idx] <= _STAGE_EXIT * rtol * np.abs(prev)]] = False
    if gs is not None:
        best_x = _z_to_x(bt, best_x, gs)[0]
        keep = ~(best_l < l_x0)
        best_x[keep], best_l[keep] = X0[keep], l_x0[keep]
    settled = ~live | (best_l <= target)
    best_x[:, nb:] *= nrm[:, None]
    return best_l * nrm**2, best_x, H, settled


def _power_batch(
    bt: _Batch,
    Mp: np.ndarray,
    b: np.ndarray,
    w: np.ndarray,
    iters: int,
    freeze: bool = False,
    snaps: Sequence[int] = (),
    snap_out: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Packard–Doyle power iteration on every frequency at once (real blocks as complex).

    Returns (a, w, β): at convergence M b = β a and Q(a, w) a = b, so M Q a = β a.
    ``freeze``: each row keeps the vectors of the step where it converged (exactly what a
    single-start iteration returns for that start alone) instead of iterating on until
    every row has converged. ``snaps``: iteration counts after which (a, w) is appended to
    ``snap_out`` (early iterates: starts for the real-block refinement, see :func:`_lower`)."""
    E, eb, full = bt.E, bt.eb, bt.full_e
    MH = _ct(Mp)

    def unit(v: np.ndarray) -> np.ndarray:
        nv = np.linalg.norm(v, axis=1, keepdims=True)
        return v / np.where(nv > 0, nv, 1.0)

    def phase(c: np.ndarray) -> np.ndarray:
        ac = np.abs(c)
        return np.where(ac > 0, c / np.where(ac > 0, ac, 1.0), 1.0)

    def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)

    b, w = unit(b), unit(w)
    beta_old = np.zeros(Mp.shape[0])
    if freeze:
        done = np.zeros(Mp.shape[0], bool)
        a_out, w_out, beta_out = np.zeros_like(b), np.zeros_like(w), np.zeros(Mp.shape[0])
    a = b
    beta = beta_old
    for it in range(iters):
        a = np.einsum("mij,mj->mi", Mp, b)
        beta = np.linalg.norm(a, axis=1)
        a = a / np.where(beta > 0, beta, 1.0)[:, None]
        na = np.sqrt((np.abs(a) ** 2) @ E)
        nw = np.sqrt((np.abs(w) ** 2) @ E)
        c = (w.conj() * a) @ E
        z = np.where(full, a * ratio(nw, na)[:, eb], phase(c)[:, eb] * w)
        w = unit(np.einsum("mij,mj->mi", MH, z))
        nw = np.sqrt((np.abs(w) ** 2) @ E)
        c = (w.conj() * a) @ E
        b = unit(np.where(full, w * ratio(na, nw)[:, eb], phase(c).conj()[:, eb] * a))
        if snap_out is not None and it + 1 in snaps:
            snap_out.append((a.copy(), w.copy()))
        cv = np.abs(beta - beta_old) <= 1e-10 * beta
        if freeze:
            new = cv & ~done
            a_out[new], w_out[new], beta_out[new] = a[new], w[new], beta[new]
            done |= cv
            if np.all(done):
                return a_out, w_out, beta_out
        if np.all(cv):
            break
        beta_old = beta
    if freeze:
        a_out[~done], w_out[~done], beta_out[~done] = a[~done], w[~done], beta[~done]
        return a_out, w_out, beta_out
    return a, w, beta


def _q_batch(bt: _Batch, a: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Structured Q per frequency from the power-iteration vectors (as _q_from_vectors)."""
    s = bt.s
    m, n = a.shape
    E, eb = bt.E, bt.eb
    c = (w.conj() * a) @ E
    ac = np.abs(c)
    q = np.where(ac > 0, c.conj() / np.where(ac > 0, ac, 1.0), 1.0)
    Q = np.zeros((m, n, n), complex)
    d = np.arange(n)
    Q[:, d, d] = np.where(bt.full_e, 0.0, q[:, eb])
    for i in bt.full_blocks:
        sl = s.slc(i)
        ai, wi = a[:, sl], w[:, sl]
        na = np.linalg.norm(ai, axis=1)
        nw = np.linalg.norm(wi, axis=1)
        okb = (na > 0) & (nw > 0)
        blkq = (wi / np.where(nw > 0, nw, 1)[:, None])[:, :, None] * (
            ai.conj() / np.where(na > 0, na, 1)[:, None]
        )[:, None, :]
        blkq[~okb] = np.eye(int(s.size[i]))
        Q[:, sl, sl] = blkq
    return Q


def _verify_batch(
    bt: _Batch,
    M: np.ndarray,
    delta: np.ndarray,
    tol: float = 1e-9,
    smax: np.ndarray | None = None,
) -> np.ndarray:
    """1/σ̄(Δ) where I − MΔ is singular to ``tol`` (as _verify), else 0; Δ structured by
    construction (block-diagonal, scalar blocks multiples of I, real blocks real).
    ``smax``: σ̄(Δ) when the caller has it (else an SVD per row)."""
    if smax is None:
        smax = np.linalg.svd(delta, compute_uv=False)[:, 0]
    MD = M @ delta
    nMD = np.linalg.svd(MD, compute_uv=False)[:, 0]
    smin = np.linalg.svd(np.eye(MD.shape[1]) - MD, compute_uv=False)[:, -1]
    ok = (smax > 0) & np.isfinite(smax) & (smin <= tol * (1.0 + nMD))
    return np.where(ok, 1.0 / np.where(ok, smax, 1.0), 0.0)


def _unit_rows(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows of v scaled to unit 2-norm without overflow; rows with no finite nonzero
    entry are replaced by the (unit) rows of ``fallback``."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        nv = np.linalg.norm(v, axis=1)
        ok = np.isfinite(nv) & (nv > 0)
        out = v / np.where(ok, nv, 1.0)[:, None]
        if not ok.all():  # overflowed norms: rescale by the largest entry first
            bad = np.flatnonzero(~ok)
            vb = v[bad]
            mx = np.abs(vb).max(axis=1)
            okb = np.isfinite(mx) & (mx > 0)
            vb = vb / np.where(okb, mx, 1.0)[:, None]
            nb = np.linalg.norm(vb, axis=1)
            okb &= np.isfinite(nb) & (nb > 0)
            out[bad] = np.where(okb[:, None], vb / np.where(okb, nb, 1.0)[:, None], fallback[bad])
    return out


def _rqi_real(
    bt: _Batch,
    Mp: np.ndarray,
    Qb: np.ndarray,
    f: np.ndarray,
    lam: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    *,
    real: bool,
    iters: int = 10,
    prune: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive an eigenvalue of M Q(f) (Q = Qb · f per block) to the real axis, all rows.

    Each step: one two-sided Rayleigh-quotient step (shifted solves) to track the
    eigenvalue λ and its right/left vectors x, y, then (if ``real``) a minimum-norm Newton
    step on Im λ over the real parameters (kept in [−1, 1]) and the block phases, with
    dλ = yᴴ M dQ x / (yᴴ x). Returns (f, λ, converged mask).

    ``prune`` (all rows candidates for one matrix): after each step, rows whose |λ| is
    below ``prune`` times the largest converged |λ| stop (they would certify a lower
    bound below the one already found, unless the remaining Newton steps raised |λ| by
    more than that factor)."""
    m, n = x.shape
    eb, E = bt.eb, bt.E
    I = np.eye(n)
    conv = np.zeros(m, bool)
    lam = lam.astype(complex).copy()
    f = f.copy()
    act = np.ones(m, bool)
    for _ in range(iters):
        idx = np.flatnonzero(act)
        if idx.size == 0:
            break
        Q = Qb[idx] * f[idx][:, eb][:, :, None]
        A = Mp[idx] @ Q
        li = lam[idx]
        sh = A - (li * (1 + 1e-14) + 1e-300)[:, None, None] * I
        try:
            xi = np.linalg.solve(sh, x[idx][:, :, None])[:, :, 0]
            yi = np.linalg.solve(_ct(sh), y[idx][:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            xi = np.einsum("mij,mj->mi", A, x[idx])
            yi = np.einsum("mij,mj->mi", _ct(A), y[idx])
        # a shift exactly at an eigenvalue gives huge (even inf) solutions whose direction
        # is the eigenvector: normalise by the largest entry first, keep the old vector
        # where nothing finite came out
        xi = _unit_rows(xi, x[idx])
        yi = _unit_rows(yi, y[idx])
        Ax = np.einsum("mij,mj->mi", A, xi)
        yx = np.einsum("mi,mi->m", yi.conj(), xi)
        li = np.einsum("mi,mi->m", yi.conj(), Ax) / np.where(yx != 0, yx, 1.0)
        res = np.linalg.norm(Ax - li[:, None] * xi, axis=1)
        good = np.isfinite(li) & (np.abs(yx) > 1e-12)
        isreal = np.abs(li.imag) <= 1e-13 * np.abs(li)
        ok = good & (res <= 1e-12 * np.maximum(np.abs(li), 1e-300)) & (isreal | (not real))
        x[idx], y[idx], lam[idx] = xi, yi, li
        conv[idx[ok]] = True
        act[idx[ok | ~good]] = False
        if not real:
            continue
        # Newton step on Im λ for rows still active and with a converged eigen-pair
        st = good & ~ok & (res <= 1e-6 * np.abs(li))
        if not st.any():
            continue
        j = idx[st]
        r = np.einsum("mi,mij->mj", yi[st].conj(), Mp[j]) / yx[st][:, None]
        Qx = np.einsum("mij,mj->mi", Q[st], xi[st])
        gr = np.where(bt.isreal_b, (r * xi[st]) @ E, 1j * ((r * Qx) @ E))
        gim = gr.imag
        nn = np.einsum("mi,mi->m", gim, gim)
        okn = nn > (1e-14 * np.abs(li[st])) ** 2
        dp = np.where(okn[:, None], -li[st].imag[:, None] * gim / np.where(okn, nn, 1)[:, None], 0)
        fold = f[j]
        fr = np.clip(fold.real + dp, -1.0, 1.0)
        f[j] = np.where(bt.isreal_b, fr + 0j, fold * np.exp(1j * dp))
        step = np.where(bt.isreal_b, fr - fold.real, dp)
        lam[j] = li[st] + np.einsum("mk,mk->m", gr, step)  # predicted λ: next shift
        act[j[~okn]] = False
        if prune > 0 and conv.any():
            act &= np.abs(lam) >= prune * float(np.max(np.abs(lam[conv])))
    return f, lam, conv


def _lower_batch(
    bt: _Batch, M: np.ndarray, Mp: np.ndarray, iters: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Verified lower bounds for all frequencies: power iteration, then eigenvalue
    refinement (real eigenvalue for real blocks), then propagation of the neighbours'
    destabilising Q. Returns (lower, Δ stack, Q stack, state for reuse)."""
    s = bt.s
    m, n = Mp.shape[0], bt.n
    has_real = bt.nreal > 0
    U, _, Vh = np.linalg.svd(Mp)
    rng = np.random.default_rng(seed)
    starts = [(Vh[:, 0].conj(), U[:, :, 0])]
    if has_real:  # one random start per frequency (mixed problems have poor local maxima)
        starts.append(
            tuple(rng.standard_normal((m, n)) + 1j * rng.standard_normal((m, n)) for _ in range(2))
        )
    lb = np.zeros(m)
    Qbest = np.zeros((m, n, n), complex)
    Dbest = np.zeros((m, int(s.rows.sum()), int(s.cols.sum())), complex)
    st_x = np.zeros((m, n), complex)
    st_y = np.zeros((m, n), complex)
    st_l = np.zeros(m, complex)
    st_Qb = np.zeros((m, n, n), complex)
    st_f = np.ones((m, bt.k), complex)
    d0 = np.arange(n)

    def consider(
        Qb: np.ndarray,
        f: np.ndarray,
        lam0: np.ndarray,
        x0: np.ndarray,
        y0: np.ndarray,
        rows: np.ndarray,
    ) -> None:
        f2, lam, conv = _rqi_real(bt, Mp[rows], Qb, f, lam0, x0.copy(), y0.copy(), real=has_real)
        lamr = np.where(conv, lam.real if has_real else lam, 0)
        okr = conv & (np.abs(lamr) > lb[rows])
        if not okr.any():
            return
        r = rows[okr]
        Q = Qb[okr] * f2[okr][:, bt.eb][:, :, None]
        Qd = Q / lamr[okr][:, None, None]
        if has_real:  # real blocks exactly real: Qb = I there and f, λ real
            Qd[:, d0[bt.real_e], d0[bt.real_e]] = Qd[:, d0[bt.real_e], d0[bt.real_e]].real
        delta = Qd[:, s.row_idx][:, :, s.col_idx]
        # several candidates per frequency: keep each frequency's best verified one. The
        # bound a candidate would certify, 1/σ̄(Δ), needs no SVD of Δ (block diagonal:
        # σ̄ is its largest block norm), so only each frequency's best is checked
        # (σ_min(I − MΔ)), then the next best where that check fails: the choice of
        # checking them all, with a fraction of the SVDs (~20 % of the lower bound's time)
        sq = np.max(np.abs(Qd[:, d0[~bt.full_e], d0[~bt.full_e]]), axis=1, initial=0.0)
        for i in bt.full_blocks:
            sl = s.slc(i)
            sq = np.maximum(sq, np.linalg.norm(Qd[:, sl, sl], 2, axis=(1, 2)))
        est = np.where(sq > 0, 1.0 / np.where(sq > 0, sq, 1.0), 0.0)
        order = np.lexsort((-est, r))
        left = est[order] > lb[r[order]]
        v = np.zeros(r.size)
        while left.any():
            cand = order[left]
            _, first = np.unique(r[cand], return_index=True)
            pick = cand[first]
            v[pick] = _verify_batch(bt, M[r[pick]], delta[pick], smax=sq[pick])
            done_r = r[pick[v[pick] > 0]]
            left &= ~np.isin(r[order], done_r) & ~np.isin(order, pick)
        sel = np.flatnonzero(v > 0)
        sel = sel[v[sel] > lb[r[sel]]]
        rb = r[sel]
        lb[rb] = v[sel]
        Qbest[rb] = Q[sel]
        Dbest[rb] = delta[sel]
        st_x[rb], st_y[rb], st_l[rb] = x0[okr][sel], y0[okr][sel], lamr[okr][sel]
        st_Qb[rb], st_f[rb] = Qb[okr][sel], f2[okr][sel]

    rows = np.arange(m)
    # all starts in one stack, then every candidate of every start refined in one stack
    ns = len(starts)
    a, w, beta = _power_batch(
        bt,
        np.concatenate([Mp] * ns),
        np.concatenate([b0 for b0, _ in starts]),
        np.concatenate([w0 for _, w0 in starts]),
        iters,
    )
    Q = _q_batch(bt, a, w)
    y0 = np.einsum("mji,mj->mi", Q.conj(), w)  # z = Qᴴ w: left vector of M Q at β
    rows_s = np.tile(rows, ns)
    if not has_real:
        consider(Q, np.ones((m * ns, bt.k), complex), beta.astype(complex), a, y0, rows_s)
    else:
        qd = Q[:, s.start, s.start]  # block values (real blocks: complex-iteration q)
        Qb = Q.copy()
        Qb[:, d0[bt.real_e], d0[bt.real_e]] = 1.0
        # a start whose iteration converged to the same Q (and β) as an earlier start at
        # that frequency is the same candidate: refined once (on the benchmark's sweep
        # the random start lands on the singular-vector start's fixed point at 50-100 %
        # of the frequencies; its refinement is ~half the lower bound's time)
        keep = np.ones(m * ns, bool)
        for k in range(1, ns):
            cur = slice(k * m, (k + 1) * m)
            for j in range(k):
                prv = slice(j * m, (j + 1) * m)
                same = np.abs(Q[cur] - Q[prv]).max(axis=(1, 2)) <= 1e-9
                same &= np.abs(beta[cur] - beta[prv]) <= 1e-9 * beta[prv]
                keep[cur] &= ~same
        Qb, qd, a, y0, beta, rows_s = (
            Qb[keep],
            qd[keep],
            a[keep],
            y0[keep],
            beta[keep],
            rows_s[keep],
        )
        fs = [
            np.where(bt.isreal_b, fr, 1.0).astype(complex)
            for fr in (np.sign(qd.real) + (qd.real == 0), qd.real)
        ]
        consider(
            np.concatenate([Qb, Qb]),
            np.concatenate(fs),
            np.tile(beta.astype(complex), 2),
            np.concatenate([a, a]),
            np.concatenate([y0, y0]),
            np.tile(rows_s, 2),
        )
    # neighbours' certificates as starts (the lower bound is continuous in ω almost
    # everywhere, so a Δ found at one frequency is a good start at the next)
    for _ in range(2):
        rr, ss = [], []
        for sh in (1, -1):
            nb_ = np.clip(rows - sh, 0, m - 1)
            want = (lb[nb_] > lb * (1 + 1e-6)) & (nb_ != rows)
            rr.append(rows[want])
            ss.append(nb_[want])
        r, src = np.concatenate(rr), np.concatenate(ss)
        if r.size == 0:
            break
        consider(st_Qb[src], st_f[src], st_l[src], st_x[src], st_y[src], r)
    return lb, Qbest, Dbest, (st_Qb, st_f, st_l, st_x, st_y)


def _adopt_neighbours(
    bt: _Batch, Mp: np.ndarray, best_l: np.ndarray, best_x: np.ndarray, rounds: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each point takes its neighbours' scalings where they certify a lower λ₁ there
    (``rounds`` sweeps, so a good region spreads). Returns (λ₁, x, which points changed)."""
    m = Mp.shape[0]
    rows = np.arange(m)
    best_l, best_x = best_l.copy(), best_x.copy()
    changed = np.zeros(m, bool)
    for _ in range(rounds):
        cand_l, cand_x = best_l.copy(), best_x.copy()
        for sh in (1, -1):
            src = np.clip(rows - sh, 0, m - 1)
            _, _, lw = _f_batch(bt, Mp, best_x[src], None)
            b = lw < cand_l - 1e-5 * np.abs(cand_l)
            cand_l[b], cand_x[b] = lw[b], best_x[src][b]
        b = cand_l < best_l
        if not b.any():
            break
        best_l[b], best_x[b] = cand_l[b], cand_x[b]
        changed |= b
    return best_l, best_x, changed


# A real parameter that decouples has its optimum at G → ∞, D → 0 (θ = ±π/2 in the
# bounded coordinates), where the bound is flat to O(1/γ): the optimiser stops at some
# γ ~ 1e3..1e7 and D ratios up to ~e^9 whose last digits buy nothing, yet D-K and D-G-K
# fit them and pose LMIs on D M D⁻¹ (badly conditioned with such D: min_norm_dg's
# certificates failed by 0.5 %). So afterwards each such entry (|γ| > _PULL_GAMMA) is
# pulled back along its YND path (cos φ multiplied by one of _PULL_STEPS, capped at
# |γ| = _PULL_GAMMA), the largest pull whose certified λ₁ stays within _PULL_TOL
# (relative; 5e-5 on μ) of the optimum. On the benchmark's sweep this brings the worst
# D ratio from e^8.8 to e^5.3 and |ĝ| from ~5e6 to ≤ 5e3 (before the bounded coordinates:
# e^4.2 and ~250), the bound staying ≤ 4e-5 above the LMI's at all 200 frequencies.
_PULL_GAMMA = 10.0
_PULL_TOL = 1e-4
_PULL_STEPS = (1e4, 1e3, 1e2, 1e1, 3.0)


def _pull_back(
    bt: _Batch, Mp: np.ndarray, best_l: np.ndarray, best_x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Moderate the D-G scalings of decoupled real parameters (see _PULL_GAMMA)."""
    nb = bt.k
    best_l, best_x = best_l.copy(), best_x.copy()
    cmax = 1.0 / math.sqrt(1.0 + _PULL_GAMMA**2)
    for e in range(bt.nreal):  # one real entry at a time (entry e is in block blk_e)
        blk_e = int(np.argmax(bt.Rsel[e]))
        beta = np.sqrt(np.maximum(best_l, 0.0))
        ok = np.isfinite(best_l) & (beta > 0)
        gam = best_x[:, nb + e] / np.where(ok, beta, 1.0)
        rows = np.flatnonzero(ok & (np.abs(gam) > _PULL_GAMMA))
        if rows.size == 0:
            continue
        c = 1.0 / np.sqrt(1.0 + gam[rows] ** 2)
        for rho in _PULL_STEPS:  # the largest pull that keeps the bound wins
            if rows.size == 0:
                break
            cn = np.minimum(rho * c, cmax)
            X = best_x[rows].copy()
            X[:, nb + e] = np.sign(gam[rows]) * beta[rows] * np.sqrt(1.0 / cn**2 - 1.0)
            X[:, blk_e] += 0.5 * np.log(cn / c)
            lam = _f_batch(bt, Mp[rows], X, None)[2]
            acc = lam <= best_l[rows] * (1.0 + _PULL_TOL)
            best_l[rows[acc]], best_x[rows[acc]] = lam[acc], X[acc]
            rows, c = rows[~acc], c[~acc]
    return best_l, best_x


def _sweep_batch(Ms: np.ndarray, s: BlockStructure, rtol: float, iters: int) -> list[MuBounds]:
    """Bounds at all frequencies with stacked arrays (scalar-D structures)."""
    bt = _Batch(s)
    m = Ms.shape[0]
    Mp = np.zeros((m, s.n, s.n), complex)
    Mp[:, s.col_idx[:, None], s.row_idx[None, :]] = Ms
    lb, Qbest, Dbest, _ = _lower_batch(bt, Ms, Mp, iters, seed=0)
    nb = bt.k
    X0 = np.zeros((m, bt.nx))
    X0[:, :nb] = _osborne_batch(bt, Mp)
    X0 = X0 + 1e-2 * np.random.default_rng(12345).standard_normal(bt.nx)
    best_l, best_x, H, settled = _upper_batch(
        bt, Mp, X0, lb, rtol, _SWEEP_KAPPAS, _SWEEP_MAXITER, max_ls=_SWEEP_LS
    )
    # Guard against a start that landed in a poor region or a row that stopped early:
    # (1) every point takes the best of its own and its neighbours' scalings (the bound is
    # continuous in ω almost everywhere, so a good region propagates along the grid);
    # (2) points whose bound a neighbour's scalings improved, or whose continuation had
    # not settled (its last stage still improving), get one more batched pass with the
    # per-point optimiser's warm schedule (more iterations, a full line search, a fresh
    # H). Points that pass still improves by more than _POLISH_GAP were not converged:
    # _polish re-solves them alone. (With real blocks: until the rows were normalised and
    # G bounded, see _upper_batch, every point more than _POLISH_GAP above its lower
    # bound took pass (2), in the mid band nearly all, since the mixed lower bound is weak
    # there: ~40 % of the sweep's time. With both, skipping it for settled points changed
    # no bound by more than 3e-5 relative on 24 random 12-state sweeps of four scalar-D
    # structures with real blocks.)
    best_l, best_x, adopted = _adopt_neighbours(bt, Mp, best_l, best_x, rounds=2)
    if bt.nreal:
        again = adopted | ~settled
    else:  # complex structures: the earlier guard, unchanged (see _upper_batch on D-K)
        again = (best_l > (lb * (1.0 + _POLISH_GAP)) ** 2) | (lb <= 0) | adopted
    sus = np.flatnonzero(again & np.isfinite(best_l))
    moved = np.zeros(m, bool)
    if sus.size:
        bl, bx, Hn, _ = _upper_batch(
            bt, Mp[sus], best_x[sus], lb[sus], rtol, _KAPPAS_WARM, 100, None, max_ls=25
        )
        moved[sus] = bl < best_l[sus] * (1.0 - _POLISH_GAP) ** 2
        better = bl < best_l[sus]
        best_l[sus[better]] = bl[better]
        best_x[sus[better]] = bx[better]
        H[sus[better]] = Hn[better]
        best_l, best_x, _ = _adopt_neighbours(bt, Mp, best_l, best_x, rounds=1)
    best_l, best_x = _pull_back(bt, Mp, best_l, best_x)
    # store the clipped parameters actually certified
    lt = np.clip(best_x[:, :nb] - best_x[:, nb - 1 : nb], -_LT_CLIP, _LT_CLIP)
    best_x = np.concatenate([lt, best_x[:, nb:]], axis=1)
    t = np.exp(lt)[:, bt.eb]
    realb = np.flatnonzero(bt.isreal_b)
    g_all = np.zeros((m, nb))
    g_all[:, realb] = best_x[:, nb:]
    G_all = np.zeros((m, s.n, s.n), complex)
    if bt.nreal:
        G_all[:, bt.re, bt.re] = best_x[:, nb:]
    cdx, rdx = s.col_idx, s.row_idx
    eye_c = np.eye(cdx.size, dtype=complex)
    eye_r = np.eye(rdx.size, dtype=complex)
    D_left = t[:, cdx, None] * eye_c  # stacked diagonal matrices
    D_right = t[:, rdx, None] * eye_r
    G_hat = G_all[:, rdx][:, :, cdx]
    # the value the returned scalings certify on Ms (as _certified_upper, stacked; not
    # max'ed with lb)
    ups = _certified_upper_batch(Ms, D_left, D_right, G_hat)
    out: list[MuBounds] = []
    for i in range(m):
        sc = MuScalings(
            d=np.exp(lt[i]),
            g=g_all[i],
            D_left=D_left[i],
            D_right=D_right[i],
            G_hat=G_hat[i],
            x=best_x[i],
        )
        out.append(
            MuBounds(
                upper=float(ups[i]),
                lower=float(lb[i]),
                delta=Dbest[i] if lb[i] > 0 else None,
                scalings=sc,
                q=Qbest[i] if lb[i] > 0 else None,
                # (H is in the batch's bounded, normalised coordinates, not those of
                # mussv's per-point problem: no warm-start Hessian for it)
                hess=None,
            )
        )
    return _polish(Ms, s, out, rtol, moved)


_POLISH_GAP = 1e-3  # relative upper/lower gap above which a sweep point is re-solved alone
_POLISH_MAXITER = 100  # BFGS iterations per continuation stage of the re-solve


def _polish(
    Ms: np.ndarray, s: BlockStructure, out: list[MuBounds], rtol: float, moved: np.ndarray
) -> list[MuBounds]:
    """Guard of the batched sweep, stage 2: re-solve point by point where it may be loose.

    A point is re-solved when the stage-1 batched pass (in :func:`_sweep_batch`) still
    improved it by more than ``_POLISH_GAP`` (``moved``: not converged), its certified
    upper bound exceeds its lower bound by more than ``_POLISH_GAP`` (relative; always when
    the lower bound is 0), and no neighbour's scalings, applied to it, certify a bound
    within that gap of the lower one. It is then solved by the per-point upper-bound
    optimiser of :func:`_mussv` (same σ̄(M) normalisation and continuation), warm-started
    from the best of its own and its neighbours' scalings. The smallest certified bound
    is kept, so the guard can only tighten.
    """
    m = len(out)
    for i in range(m):
        b = out[i]
        lb, ub = b.lower, b.upper
        if not moved[i] or (lb > 0 and ub <= lb * (1.0 + _POLISH_GAP)):
            continue
        best_nb, best_sc = ub, b.scalings
        for j in (i - 1, i + 1):
            if 0 <= j < m:
                uj = _certified_upper(Ms[i], out[j].scalings)
                if uj < best_nb:
                    best_nb, best_sc = uj, out[j].scalings
        if lb > 0 and best_nb <= lb * (1.0 + _POLISH_GAP):
            # a neighbour certifies a tight bound here: adopt it, no re-solve needed
            out[i] = MuBounds(
                upper=best_nb, lower=lb, delta=b.delta, scalings=best_sc, q=b.q, hess=None
            )
            continue
        sc, hess = _upper_warm(Ms[i], s, best_sc.x, lb, rtol)
        up = _certified_upper(Ms[i], sc)
        if up < best_nb:
            out[i] = MuBounds(upper=up, lower=lb, delta=b.delta, scalings=sc, q=b.q, hess=hess)
        elif best_nb < ub:
            out[i] = MuBounds(
                upper=best_nb, lower=lb, delta=b.delta, scalings=best_sc, q=b.q, hess=None
            )
    return out


def _upper_warm(
    Mc: np.ndarray, s: BlockStructure, x0: np.ndarray, lower: float, rtol: float
) -> tuple[MuScalings, np.ndarray | None]:
    """The upper-bound half of :func:`_mussv` (same normalisation by σ̄(M)), warm-started
    from the caller-unit parameters x0; the lower bound is taken as given."""
    scale = float(np.linalg.norm(Mc, 2))
    if not (scale > 0 and math.isfinite(scale)):
        scale = 1.0
    prob = _UpperProblem(_pad(Mc / scale, s), s)
    gm = _g_mask(prob)
    x = np.asarray(x0, float).copy()
    x[gm] /= scale
    _, x, prob, H = _upper(prob.M, s, x, lower / scale, _POLISH_MAXITER, rtol, None)
    sc = _scalings(prob, x, s)
    xs = sc.x.copy()
    xs[gm] *= scale
    sc = MuScalings(
        d=sc.d, g=sc.g * scale, D_left=sc.D_left, D_right=sc.D_right, G_hat=sc.G_hat * scale, x=xs
    )
    return sc, H


def mu_sweep(
    sys: Any,
    blk: Any,
    omega: Any,
    *,
    parallel: bool | int = False,
    progress: bool = False,
    restarts: int = 1,
    rtol: float = 1e-6,
) -> MuSweep:
    """μ bounds of a continuous system's frequency response over a grid.

    Structures whose D scalings are scalars (1×1 real/complex scalars and full blocks, e.g.
    the paper's) are solved for all frequencies at once on stacked arrays: a cold Osborne
    start everywhere, then a guard that re-optimises any point whose bound improves with a
    neighbour's scalings or whose optimisation had not settled (a batched pass with the
    per-point schedule, then point by point where that pass still moved the bound by more
    than 0.1 %); the lower bound propagates neighbours' destabilising Δ. With real blocks,
    each frequency is normalised to ‖M‖_F = 1 and their G scalings are optimised in
    bounded (Young-Newlin-Doyle) coordinates, in which a real parameter that decouples
    (G → ∞) is a finite, smooth optimum; such scalings are then pulled back to moderate
    values wherever that costs at most 5e-5 (relative) of the bound. (Complex structures
    guard instead every point more than 0.1 % above its lower bound.) Other structures
    are swept point by point, each warm-started from the previous one.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time system M(s), outputs Σc_i, inputs Σr_i.
    blk : array_like of int, shape (k, 2)
        Block structure (``mussv`` convention).
    omega : array_like (N,)
        Frequencies (rad/s), finite and >= 0.
    parallel : bool or int
        Only for structures with repeated scalar blocks (the per-frequency path; scalar-D
        structures are always solved batched over all frequencies at once). Split the grid
        into contiguous chunks evaluated in threads (True: one per CPU, or
        the given number). Off by default; numpy's LAPACK releases the GIL, but on tiny
        matrices the gain is modest.
    progress : bool
        Show a tqdm progress bar.
    restarts : int
        Random power-iteration restarts per frequency (besides the warm start).
    rtol : float
        Relative tolerance of the upper-bound iteration (see :func:`mussv`).

    Returns
    -------
    MuSweep

    Examples
    --------
    >>> import control
    >>> G = control.ss([[-1.0]], [[1.0]], [[2.0]], [[0.0]])   # 2/(s+1)
    >>> sw = mu_sweep(G, [[1, 1]], np.logspace(-2, 2, 20))
    >>> bool(abs(sw.peak_upper - 2.0) < 1e-3 and sw.omega_peak < 0.02)
    True
    """
    s = parse_blk(blk)
    om = np.asarray(omega, float).ravel()
    if om.size == 0 or not np.all(np.isfinite(om)) or np.any(om < 0):
        raise ValueError(
            f"omega has {om.size} entries, some non-finite or negative; expected finite rad/s >= 0"
        )
    # StateSpace, tf, (A, B, C, D), FRD, continuous or discrete; warn if unstable (systems.py)
    from . import systems as _systems

    sys = _systems.as_system(sys, "sys")
    _systems.warn_if_unstable(sys, "mu_sweep")
    want = (int(s.cols.sum()), int(s.rows.sum()))
    if (sys.noutputs, sys.ninputs) != want:
        raise ValueError(
            f"sys has {sys.noutputs} outputs and {sys.ninputs} inputs but blk = {s.blk.tolist()} "
            f"needs {want[0]} outputs and {want[1]} inputs"
        )
    Ms = freqresp(sys, om)
    if not np.all(np.isfinite(Ms)):
        bad = om[~np.all(np.isfinite(Ms), axis=(1, 2))]
        raise ValueError(
            f"the frequency response is not finite at omega = {bad[:5].tolist()} rad/s; "
            "expected finite values (poles on the jω axis?)"
        )

    if s.scalar_d:  # batched over frequencies; `parallel` only serves the per-ω path
        res = _sweep_batch(Ms, s, rtol, iters=50)
        if progress:
            from tqdm import tqdm

            with tqdm(total=om.size, desc="mu sweep", unit="ω") as bar0:
                bar0.update(om.size)
        return MuSweep(
            omega=om,
            upper=np.array([b.upper for b in res]),
            lower=np.array([b.lower for b in res]),
            scalings=[b.scalings for b in res],
            bounds=res,
        )

    def run(idx: np.ndarray, bar: Any) -> list[MuBounds]:
        out: list[MuBounds] = []
        prev: MuBounds | None = None
        for i in idx:
            b = _mussv(
                Ms[i],
                s,
                restarts=restarts,
                init=prev,
                maxiter=100,
                rtol=rtol,
                seed=int(i),
                iters=50,
            )
            if prev is not None and not (b.lower > 0 and b.upper <= b.lower * (1 + _POLISH_GAP)):
                # a warm start can trap the optimiser in the previous frequency's region
                # (seen 5-20 % above a cold mussv on repeated-scalar structures): where the
                # bounds do not meet, solve cold too and keep the better of each bound
                c = _mussv(
                    Ms[i], s, restarts=0, init=None, maxiter=100, rtol=rtol, seed=int(i), iters=50
                )
                up = c if c.upper < b.upper else b
                lo = c if c.lower > b.lower else b
                b = MuBounds(
                    upper=up.upper,
                    lower=lo.lower,
                    delta=lo.delta,
                    scalings=up.scalings,
                    q=lo.q,
                    hess=up.hess,
                )
            out.append(b)
            prev = b
            if bar is not None:
                bar.update(1)
        return out

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=om.size, desc="mu sweep", unit="ω")
    try:
        nwork = 0
        if parallel:
            nwork = (os.cpu_count() or 1) if parallel is True else int(parallel)
        if nwork > 1:
            chunks = np.array_split(np.arange(om.size), nwork)
            with ThreadPoolExecutor(nwork) as ex:
                parts = list(ex.map(lambda c: run(c, bar), chunks))
            res = [b for p in parts for b in p]
        else:
            res = run(np.arange(om.size), bar)
    finally:
        if bar is not None:
            bar.close()
    return MuSweep(
        omega=om,
        upper=np.array([b.upper for b in res]),
        lower=np.array([b.lower for b in res]),
        scalings=[b.scalings for b in res],
        bounds=res,
    )


def _as_list(x: Sequence[Any]) -> list[Any]:  # pragma: no cover - tiny helper
    return list(x)
