"""The D-step of D-K iteration: fitting each uncertainty block's per-frequency D
magnitudes by stable, minimum-phase rational D(s), choosing among candidate fits by the
certified H∞ bound of the scaled loop, and D-G-K's G-scaled sweep.

Split out of :mod:`.dk` (the μ-step, fit, K-step and bookkeeping read as named steps):
:func:`_fit_block_scalings` is the fit that :func:`extender.robust.dk.musyn`'s D-step
calls, :func:`_gscaled` the mixed (D-G) μ-step's sweep. The rules and the measurements
behind them are in :mod:`.dk`'s docstring (determinism) and :mod:`.dfit_slicot`'s
("Skipping the rounds").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import control
import numpy as np

from .dfit import DScaleFit, fit_dscale, fit_dscales
from .dfit_slicot import fit_dscale_sb10yd
from .mu import MuSweep, freqresp, mu_sweep, parse_blk
from .systems import lft
from .ties import meets


def _block_sizes(blk: Any) -> list[tuple[int, int]]:
    """(rows of Δ_i, cols of Δ_i) per block: (inputs w_i, outputs z_i) of the plant."""
    s = parse_blk(blk)
    sizes = []
    for r, c in np.asarray(s.blk, dtype=int):
        n = abs(int(r))
        sizes.append((n, n) if c == 0 else (int(r), int(c)))
    return sizes


#: D-fit corners are kept within this many decades of the μ grid: beyond it the data
#: say nothing, and poles far outside inflate ‖A‖ of the scaled plant for the K-step.
FIT_MARGIN_DECADES = 0.5
#: μ at the grid's lowest frequency this close to the peak switches the K-step's low-edge
#: weight on (see ``band_weight`` in :func:`musyn`).
LOW_EDGE_BINDING = 0.99
#: Reweighting rounds of the D-fits (see :func:`_fit_block_scalings`).
FIT_REWEIGHT_ROUNDS = 3
#: An SB10YD candidate whose certified bound is within this fraction of the μ-step's
#: peak is kept without the real-corner rounds (:func:`_fit_block_scalings`): every
#: fit's bound is at least the peak, so the rounds could lower it by at most this much.
#: Why 1 % (not 0.3 % or 2 %): :mod:`.dfit_slicot`'s docstring, "Skipping the rounds".
SLICOT_SKIP_RTOL = 0.01


def _scaled_norms(
    M: np.ndarray, sizes: list[tuple[int, int]], resp: Sequence[np.ndarray | None]
) -> np.ndarray:
    """σ̄(D_l(jω) M(jω) D_r(jω)⁻¹) per frequency; ``resp[i]`` is D_i(jω) (None: 1)."""
    om_n = M.shape[0]
    left, right = [], []
    for (r, c), di in zip(sizes, resp, strict=True):
        dj = np.ones(om_n, complex) if di is None else di
        left += [dj] * c
        right += [dj] * r
    Dl = np.stack(left, axis=1)
    Dr = np.stack(right, axis=1)
    Ms = Dl[:, :, None] * M / Dr[:, None, :]
    return np.linalg.norm(Ms, ord=2, axis=(1, 2))


def _fit_blocks(
    omega: np.ndarray, d: np.ndarray, weights: np.ndarray, dscale_order: int, fit_tol: float,
    method: str, init: list[DScaleFit | None],
) -> list[DScaleFit]:  # fmt: skip
    """One round of fits of every block's D magnitude ``d[:, i] / d[:, -1]``: from
    ``init`` (the last round's fits, if any) at their orders, and a full order search
    for every refit that misses ``fit_tol``; ``"batch"`` fits the blocks together."""
    data = [d[:, i] / d[:, -1] for i in range(d.shape[1] - 1)]
    init = init[: len(data)]
    kw: dict[str, Any] = {
        "max_order": dscale_order,
        "tol": fit_tol,
        "margin_decades": FIT_MARGIN_DECADES,
    }
    if method == "batch":
        fits = fit_dscales(omega, data, weights=[weights] * len(data), init=init or None, **kw)
        redo = [i for i, f in enumerate(fits) if init and not f.converged]
        again = fit_dscales(omega, [data[i] for i in redo], weights=[weights] * len(redo), **kw)
        for i, f in zip(redo, again, strict=True):
            fits[i] = f
        return fits
    out = []
    kw.update(weights=weights, method=method)
    for i, di in enumerate(data):
        fit = fit_dscale(omega, di, init=init[i], **kw) if init else None
        if fit is None or not fit.converged:
            fit = fit_dscale(omega, di, **kw)
        out.append(fit)
    return out


def _fit_block_scalings(
    sweep: MuSweep,
    blk: Any,
    dscale_order: int,
    fit_tol: float,
    M: np.ndarray | None = None,
    certify: Callable[[list[DScaleFit | None]], float] | None = None,
    scale: np.ndarray | None = None,
    method: str = "batch",
    slicot: bool = False,
) -> tuple[list[DScaleFit | None], list[int], list[float], float, float, float]:
    """Fit each block's D magnitude over frequency; the last (performance) block is 1.

    Returns the fits, their orders and errors, the certified bound ``certify(fits)``
    (inf without ``certify``), the grid peak of σ̄(D_fit M D_fit⁻¹) of the kept fits
    (nan without ``M``) and the grid peak of the exact μ upper bound it is compared to
    (both on ``scale``·M).

    First pass: uniform weights. The next K-step's γ is the peak over *all* ω of the
    scaled closed loop, and the new K moves the μ peak; weighting the fit towards the
    current peak ((μ/μ_peak)⁴ + 0.02) left 0.75-decade errors at 5e3 rad/s and gave
    μ = 1.409 after one extender iteration, against 1.103 uniform (60-point grid).

    Reweighting (when the closed loop's frequency response ``M`` is given): what the next
    K-step needs is that the *fitted* scalings certify the current loop, i.e.
    σ̄(D_fit M D_fit⁻¹) <= μ_peak on the grid (then γ_next <= μ_peak up to the grid). Where
    the fitted scaled norm exceeds 0.8 μ_peak the weights grow by 1 + 20 (ratio − 0.8),
    and the fits are redone, up to :data:`FIT_REWEIGHT_ROUNDS` times or until the ratio is
    <= 1.003. On the extender this took μ from a 1.061 plateau (the uniform fit
    overshot to 1.085 σ̄ at 5.5 rad/s, so γ_next = 1.082) to 1.044 (200-point grid).

    ``certify(fits)``, when given, returns the continuous-frequency H∞ norm of the
    current loop scaled by ``fits`` (an upper bound on the next γ, off-grid included);
    of all rounds' fits the one with the lowest such bound is kept. Without it, one
    extender run's reweighted fits had a grid ratio of 1.00 but the next γ was 1.87.

    ``scale`` (|w(jω)| of the K-step's band weight, default 1) multiplies ``M`` and the
    μ upper bound: the K-step sees w M, whose μ scalings are M's (w is a scalar).

    ``slicot`` (musyn's ``slicot_fits``): one more candidate, every block fitted at order
    ``dscale_order`` by SLICOT SB10YD (:func:`_slicot_round`), made first. When its
    fits certify the loop within :data:`SLICOT_SKIP_RTOL` (1 %) of the μ peak they are
    kept and the rounds skipped (no round can lower the bound by more); otherwise the
    candidate joins the rounds' fits after them (a tie goes to the real-corner fits) and
    :func:`_least_bound` ranks them all.
    """
    sizes = _block_sizes(blk)
    omega = np.asarray(sweep.omega, float)
    d = np.array([sc.d for sc in sweep.scalings], dtype=float)  # (N, k), last column 1
    weights = np.ones_like(omega)
    sc = np.ones_like(omega) if scale is None else np.asarray(scale, float)
    peak = float(np.max(sc * np.asarray(sweep.upper, float)))
    if M is not None:
        M = sc[:, None, None] * M
    rounds = FIT_REWEIGHT_ROUNDS if M is not None and peak > 0 else 0
    # per round: its fits, their grid peak of σ̄(D_fit M D_fit⁻¹) and (once computed) the
    # certified bound
    tried: list[tuple[list[DScaleFit | None], float]] = []
    bounds: dict[int, float] = {}
    prev_round: list[DScaleFit | None] = []
    extra = _slicot_round(omega, d, dscale_order, fit_tol, M, sizes) if slicot else None
    if extra is not None and certify is not None and extra[1] <= peak * (1 + SLICOT_SKIP_RTOL):
        # SB10YD's fits certify the loop within SLICOT_SKIP_RTOL of μ on the grid: if
        # they do off the grid too, no round can lower the bound by more than that, so
        # they are skipped; this saved the real-corner rounds that followed SB10YD-shaped
        # D's (all 4 rounds ran on p325's D-steps)
        b = certify(extra[0])
        if b <= peak * (1 + SLICOT_SKIP_RTOL):
            tried, bounds, rounds = [extra], {0: b}, -1
    for r in range(rounds + 1):
        # re-weighted rounds first refine the last round's fit at its order (one local
        # least-squares solve instead of a fresh order search: D-fits were 85-90 % of
        # the design's time, three quarters of it in these rounds); only a refit that
        # misses the tolerance gets the full search (refining alone, never searching,
        # cost the one-measurement design 1.040 -> 1.055-1.062 over 3 grids)
        fits: list[DScaleFit | None] = list(
            _fit_blocks(omega, d, weights, dscale_order, fit_tol, method, prev_round)
        )
        prev_round = fits
        fits = [*fits, None]
        grid_peak = math.nan
        if M is not None:
            resp = [None if f is None else freqresp(f.D, omega)[:, 0, 0] for f in fits]
            ratio = _scaled_norms(M, sizes, resp) / peak
            grid_peak = float(ratio.max()) * peak
        tried.append((fits, grid_peak))
        if r == rounds or M is None:
            break
        if ratio.max() <= 1.003:
            if certify is None:
                break
            bounds[r] = certify(fits)
            if bounds[r] <= peak * 1.003:
                break
        weights = weights * (1.0 + 20.0 * np.maximum(0.0, ratio - 0.8))
    if extra is not None and certify is not None and rounds >= 0:
        tried.append(extra)  # after the rounds: a tie goes to the real-corner fits
    k = _least_bound(tried, bounds, certify)
    fits, grid_peak = tried[k]
    best_bound = bounds.get(k, math.inf)
    orders = [0 if f is None else int(f.order) for f in fits]
    errors = [0.0 if f is None else float(f.max_error) for f in fits]
    return fits, orders, errors, best_bound, grid_peak, peak


def _slicot_round(
    omega: np.ndarray, d: np.ndarray, dscale_order: int, fit_tol: float,
    M: np.ndarray | None, sizes: list[tuple[int, int]],
) -> tuple[list[DScaleFit | None], float] | None:  # fmt: skip
    """Every uncertainty block's D magnitude fitted at ``dscale_order`` by SLICOT SB10YD
    (:func:`.dfit_slicot.fit_dscale_sb10yd`: complex poles and zeros allowed), the
    performance block's D = 1 appended, with the fits' grid peak of σ̄(D_fit M D_fit⁻¹);
    None when a block's fit fails its checks or has a root more than
    :data:`FIT_MARGIN_DECADES` outside the grid (or ``dscale_order`` is 0, or no ``M``).

    Why a second fitter: :mod:`.dfit` fits real corners only. On dkpy's Mackenroth
    aircraft the uncertainty block's D follows the actuators' ω_n = 40 rad/s, ζ = 0.7
    mode, and every real-corner fit left the next K-step 2-3 % above SB10YD's (D-K from
    D = I, order 4: γ 1.4752 / 1.0639 / 0.9980 / 0.9871 with the real-corner fits,
    1.4752 / 1.0366 / 0.9851 / 0.9783 with SB10YD's, as dkpy's 1.4750 / 1.0362 / 0.9850
    / 0.9776). SB10YD alone is no replacement: on that chain's iteration 2 its bound was
    1.0310 against the real-corner fit's 1.0097, so both compete on their certified
    bound."""
    if dscale_order < 1 or M is None:
        return None
    out: list[DScaleFit | None] = []
    # the real-corner fits' rule (FIT_MARGIN_DECADES): no root far outside the grid,
    # where the data say nothing and a fast pole inflates the scaled plant's ‖A‖
    lo = float(omega.min()) * 10.0**-FIT_MARGIN_DECADES
    hi = float(omega.max()) * 10.0**FIT_MARGIN_DECADES
    for i in range(d.shape[1] - 1):
        fit = fit_dscale_sb10yd(omega, d[:, i] / d[:, -1], dscale_order, tol=fit_tol)
        if fit is None:
            return None
        roots = np.abs(np.r_[fit.zeros, fit.poles])
        if np.any(roots < lo) or np.any(roots > hi):
            return None
        out.append(fit)
    resp = [freqresp(f.D, omega)[:, 0, 0] for f in out if f is not None]
    return [*out, None], float(_scaled_norms(M, sizes, [*resp, None]).max())


def _least_bound(
    tried: list[tuple[list[DScaleFit | None], float]], bounds: dict[int, float],
    certify: Callable[[list[DScaleFit | None]], float] | None,
) -> int:  # fmt: skip
    """The round whose fits go to the next K-step: of the rounds whose certified bound is
    within :data:`~extender.robust.ties.MERIT_RTOL` of the lowest (tied), the one of the
    lowest total fit order, then the earliest (:func:`_tied_round`). Certifying as few as
    needed (``bounds`` caches them): a round's grid peak is a lower bound on its bound
    (the grid is part of all ω), so rounds are certified in order of grid peak until every
    remaining grid peak is above the tie band of the lowest bound so far. On the paper's
    design this certified 6 of 15 rounds, each an H∞ norm of a ~110-state loop (~0.1 s)."""
    if certify is None:
        return len(tried) - 1
    order = sorted(range(len(tried)), key=lambda i: (_nan_last(tried[i][1]), i))
    for pos, i in enumerate(order):
        if i not in bounds:
            bounds[i] = certify(tried[i][0])
        low = min(bounds[j] for j in order[: pos + 1])
        nxt = order[pos + 1] if pos + 1 < len(order) else None
        if nxt is None or not meets(_nan_last(tried[nxt][1]), low):
            break
    return _tied_round(tried, bounds)


def _tied_round(tried: list[tuple[list[DScaleFit | None], float]], bounds: dict[int, float]) -> int:
    """The tie rule of :func:`_least_bound` on the certified rounds ``bounds``: the lowest
    total fit order, then the earliest, of those within the band of the lowest bound. The
    rounds' bounds on the paper's design differ by 1e-5-1e-4 relative between BLAS
    kernels, and which of two close rounds won decided the next fit orders (the first D
    fits of native and Prescott kernels: orders 3, 3, 5, 5, 5 against 3, 5, 5, 5, 5)."""
    idx = sorted(bounds)
    low = min(bounds[i] for i in idx)
    tied = [i for i in idx if meets(bounds[i], low)]
    return min(tied, key=lambda i: (sum(0 if f is None else int(f.order) for f in tried[i][0]), i))


def _nan_last(x: float) -> float:
    return math.inf if math.isnan(x) else x


#: D-G-K level: G-scales are computed at β = (1 + this) × the μ upper peak, so every
#: frequency has slack for the minimum-norm G (at β = peak the binding points have none;
#: on the extender 1 % beat 0.2, 2 and 4 %: module docstring).
G_LEVEL_MARGIN = 0.01
#: Highest number of zero/pole pairs of each real block's phase fit m_i(s).
G_PHASE_PAIRS = 1


def _scaled_sweep(sweep: MuSweep, w: np.ndarray) -> MuSweep:
    """The sweep of w·M for a scalar |w| per frequency (D scalings unchanged)."""
    return MuSweep(
        omega=sweep.omega,
        upper=np.asarray(sweep.upper) * w,
        lower=np.asarray(sweep.lower) * w,
        scalings=sweep.scalings,
        bounds=sweep.bounds,
    )


def _gscaled(
    P: control.StateSpace,
    blk: np.ndarray,
    nmeas: int,
    ncon: int,
    K: control.StateSpace,
    sweep: MuSweep,
    M: np.ndarray,
    omega: np.ndarray,
) -> tuple[control.StateSpace, MuSweep, np.ndarray]:
    """D-G-K's G-step: the G-scaled plant, and the complex sweep of its loop with K.

    Minimum-norm G per frequency at β = (1 + G_LEVEL_MARGIN) × peak (``min_norm_dg``),
    each real block's phase atan(ĝ_i/β) fitted by a stable minimum-phase m_i(s)
    (weighted towards the frequencies near the peak), the plant transformed by
    ``psi_plant``; the D-step then fits the complex D scales of that plant's loop. Below
    β = 1 the transformation is redone at β = 1 if it added unstable modes (see below).
    """
    from .dgfit import fit_phase, min_norm_dg, psi_plant, real_channels

    def transformed(beta: float) -> control.StateSpace:
        _, g, _ = min_norm_dg(M, sweep, blk, beta)
        wts = (np.asarray(sweep.upper, float) / beta) ** 4 + 0.05
        ms = [
            fit_phase(omega, np.arctan(g[:, bi] / beta), weights=wts, max_pairs=G_PHASE_PAIRS)
            for bi, _, _ in real_channels(blk)
        ]
        return psi_plant(P, blk, nmeas, ms, beta)

    def n_unstable(A: np.ndarray) -> int:
        # strictly in the right half plane: P's own integrators (s = 0) do not count
        ev = np.linalg.eigvals(A) if A.size else np.zeros(0)
        return int(np.sum(ev.real > 1e-9 * np.maximum(1.0, np.abs(ev))))

    beta = float(sweep.peak_upper) * (1.0 + G_LEVEL_MARGIN)
    Pg = transformed(beta)
    if beta < 1.0 and n_unstable(np.asarray(Pg.A)) > n_unstable(np.asarray(P.A)):
        # The transformation closes each real channel through r_i/β, |r_i(jω)| < 1: a
        # real parameter at δ_i = ∓r_i/β, outside [−1, 1] once β < 1. If that made the
        # plant less stable (the extender with a real environment stiffness: a negative
        # spring, a mode at s = +3.2e-4 rad/s that no measurement sees, so no K-step
        # could be solved), take β = 1, where every such loop is inside the set.
        Pg = transformed(1.0)
    CLg = lft(Pg, K, nmeas, ncon)
    blk_c = np.column_stack([np.abs(blk[:, 0]), blk[:, 1]])
    return Pg, mu_sweep(CLg, blk_c, omega, polish=False), freqresp(CLg, omega)


def _constant_fit(c: float) -> DScaleFit:
    """D = c (order 0): a start's scaling of every uncertainty block for the first K-step."""
    return DScaleFit(
        D=control.ss([], [], [], [[c]]),
        Dinv=control.ss([], [], [], [[1.0 / c]]),
        tf=control.tf([c], [1.0]),
        order=0,
        zeros=np.zeros(0),
        poles=np.zeros(0),
        gain=c,
        max_error=0.0,
        converged=True,
    )
