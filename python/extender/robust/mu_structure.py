"""Block structures (MATLAB ``mussv``'s ``blk``) and the result types of the μ bounds.

Part of :mod:`extender.robust.mu` (its public face re-exports the public names): the
parsed structure with the index maps of the zero-padded square problem and of the
stacked (batched) problem, input checks, and the small LAPACK helpers that the upper
and lower bounds share.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg.lapack

_EPS = np.finfo(float).eps

#: Largest padded size Σ max(r_i, c_i) that :func:`parse_blk` accepts. The index maps
#: it builds are O(n) but every bound then works on n × n complex matrices: 100 000 is
#: already 160 GB per matrix, so anything above is a typo (``[[1e12, 0]]`` once asked
#: for 7.28 TiB of index arrays) and is refused before any allocation.
MAX_BLK_SIZE = 100_000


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


def _ct(A: np.ndarray) -> np.ndarray:
    return A.conj().swapaxes(-1, -2)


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


def parse_blk(blk: Any, shape: tuple[int, ...] | None = None) -> BlockStructure:
    """Validate ``blk`` and build the index maps; ``ValueError`` names what is wrong.

    ``shape``, when given, is the shape of the M that ``blk`` must fit (Σ columns of
    the blocks × Σ rows): checked on the block sizes before any index array is built, so
    a ``blk`` whose sizes are huge is refused at once, naming ``blk`` and M's shape. A
    padded size above :data:`MAX_BLK_SIZE` is refused in any case.

    Examples
    --------
    >>> s = parse_blk([[-1, 0], [2, 0], [1, 2]])
    >>> s.kind, int(s.rows.sum()), int(s.cols.sum())
    (('real', 'complex', 'full'), 4, 5)
    >>> parse_blk([[1e12, 0]], shape=(2, 2))
    Traceback (most recent call last):
    ...
    ValueError: blk = [[1000000000000.0, 0.0]] has a block size above 100000 but M has shape (2, 2); expected block sizes that add up to M's dimensions, each at most 100000 (an n x n problem of that size does not fit in memory)
    >>> parse_blk([[3, 0]], shape=(2, 2))
    Traceback (most recent call last):
    ...
    ValueError: blk = [[3, 0]] needs M of shape (3, 3) but M has shape (2, 2); expected block sizes that add up to M's dimensions
    """  # noqa: E501
    a = np.asarray(blk)
    if a.ndim == 1 and a.size == 2:
        a = a.reshape(1, 2)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
        raise ValueError(
            f"blk has shape {a.shape}; expected an integer array of shape (k, 2), k >= 1"
        )
    if not np.all(np.isfinite(a.astype(float))) or not np.all(np.asarray(a, float) == np.round(a)):
        raise ValueError(f"blk = {a.tolist()} has non-integer entries; expected integers")
    if np.any(np.abs(a.astype(float)) > MAX_BLK_SIZE):
        # before the cast to int64 (which would wrap 1e30 around to a negative size)
        # and before any index array is allocated
        fits = f" but M has shape {tuple(shape)}" if shape is not None else ""
        raise ValueError(
            f"blk = {a.tolist()} has a block size above {MAX_BLK_SIZE}{fits}; expected "
            f"block sizes that add up to M's dimensions, each at most {MAX_BLK_SIZE} (an "
            "n x n problem of that size does not fit in memory)"
        )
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
    # sizes checked on Python ints, before the O(n) index arrays are allocated
    want = (sum(int(c) for c in cols), sum(int(r) for r in rows))
    if shape is not None and tuple(int(v) for v in shape) != want:
        raise ValueError(
            f"blk = {a.tolist()} needs M of shape {want} but M has shape {tuple(shape)}; "
            "expected block sizes that add up to M's dimensions"
        )
    n_padded = sum(max(int(r), int(c)) for r, c in zip(rows, cols, strict=True))
    if n_padded > MAX_BLK_SIZE:
        raise ValueError(
            f"blk = {a.tolist()} has padded size {n_padded}; expected at most "
            f"{MAX_BLK_SIZE} (an n x n problem of that size does not fit in memory)"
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


# Why batched: on 5..10-sized matrices one numpy/LAPACK call costs ~10 µs of overhead and
# ~1 µs of arithmetic, so a per-frequency loop is overhead-bound. Stacking the N frequencies
# into (N, n, n) arrays pays the overhead once per iteration. Hand-written (no library
# offers a batched mixed-μ bound); the maths is that of _UpperProblem and the
# Packard-Doyle power iteration.

_LT_CLIP = 30.0  # |log t_i − log t_last| ≤ 30: D ratios up to e^60, far beyond useful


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
