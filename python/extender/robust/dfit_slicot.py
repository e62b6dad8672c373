"""D-scale magnitude fits by SLICOT's SB10YD (through slycot): complex poles and zeros.

What it is for: :func:`extender.robust.dfit.fit_dscale` fits ln|D| by real corners only,
so a D-scale that follows a lightly damped mode of the plant is fitted by its envelope.
D-K (:func:`extender.robust.dk.musyn`, ``slicot_fits``, default on) therefore offers
SB10YD's fit as one more candidate of every D-step, kept only when its certified bound
is the lowest. SB10YD is the D-fit routine of MATLAB's μ-Tools (``fitmag``) and of dkpy
(``DScaleFitSlicot``): not hand-written here; this module only checks and realises its
result.

**Why** (dkpy's Mackenroth aircraft, ``example_mackenroth2004_p430``: a 2×2 full complex
block and a 7×8 performance block, 100 frequencies 2π·[0.01, 100] rad/s, 3 iterations,
order-4 fits; ``benches/bench_hinfstruct.py`` part 2). musyn reached μ 0.9851 where dkpy
reaches 0.9776 (both re-measured by ``mu_sweep``). Per iteration, D-K from D = I with the
same γ search: γ of the K-steps 1.4752 / 1.0639 / 0.9980 / 0.9871 here, 1.4750 / 1.0362
/ 0.9850 / 0.9776 in dkpy; the first K-steps agree, μ with the exact D is within 0.1 %
of γ in both, and the fits' loss (μ with the fitted D over μ with the exact D, on the grid) was
0.1-1.2 % here against 0.03-0.1 % in dkpy. Not the cause: the 7×8 block's scaling (a full
block's D is a scalar, the performance block's 1, in both tools: dkpy's LMI D's for the
2×2 block have equal diagonal entries to the bit), the best-iterate rule (dkpy keeps the
last, μ fell monotonically in both), the grid (the same). The cause: the uncertainty
block's D follows the actuators' ω_n = 40 rad/s, ζ = 0.7 mode, and :mod:`.dfit`'s real
corners fit that as an envelope. With the same K, SB10YD's order-4 fits (a pole pair at
−31 ± 22j) certified 1.0651 / 0.9881 where the real-corner fits certified 1.0741 /
0.9979; substituting SB10YD's fits in the same chain gave γ 1.4752 / 1.0366 / 0.9851 /
0.9783, dkpy's own path. SB10YD alone is not better everywhere (on that chain's iteration
2 its bound was 1.0310 against 1.0097), so both are candidates of every D-step under the
certified-bound rule, the real-corner rounds skipped when SB10YD's fits already certify
the loop within 1 % (``dk_dstep.SLICOT_SKIP_RTOL``; 0.3 % when the figures below were measured,
and the same on p325, Mackenroth and the paper's design at 1 %). Measured (same code,
``slicot_fits`` True / False): Mackenroth μ
0.9782 / 0.9851 (dkpy 0.9776; the rest is the K-steps' γ tolerance: ``gamma_tol`` 1e-4
gave 0.97756, but cost p325 1.25× its CPU time, measured in one process, for 0.05 % of
μ, so 1e-3 stays, and musyn's final polish, ``final_gamma_tol``, solves only the
returned iterate's K-step tightly: 0.977593 against dkpy's 0.977601, :mod:`.dk`); S&P
p325 (default starts) 0.9618 / 0.9695, from D = I alone 1.0374 / 1.0283; the
distillation table (§8.12.4, 6 iterations) 1.3070, 1.0037, 0.9608 after 2 D-fits against
1.3070, 1.0161, 0.9685; the paper's design (2 iterations) μ of the full / reduced
controller 1.0446 / 1.0548 at 63 / 12 states against 1.0416 / 1.0604 at 51 / 12 (the
design's score, the worse of the two, 1.0548 against 1.0604).

**Skipping the rounds** (``dk_dstep.SLICOT_SKIP_RTOL`` = 1 %, issue 26's speed target). Every
fit's certified bound is at least the μ-step's grid peak (the exact D minimise
σ̄(D M D⁻¹) per frequency, up to the μ-step's accuracy), so when SB10YD's fits certify the
loop within a fraction τ of the peak, the real-corner rounds could lower the next K-step's
bound by at most τ, and they are skipped. Measured at the rounds' own 0.3 % (before):
where the rounds ran after a candidate within 1 % (p325 with 6 iterations, as the
distillation table, and Mackenroth, 3 iterations, order 4), SB10YD's fits won in 5 of 6
D-steps and the sixth was a tie within the merit band (1.21822 against 1.21846), so there
the rounds only cost time: with τ = 1 % musyn on p325 took 1.84x less CPU (measured in
one process, alternating), with the same controller to the bit on p325, Mackenroth and
the paper's design (2 and 4 iterations: μ full / reduced 1.0446 / 1.0548 at 63 / 12
states either way). τ = 2 % lost: the paper's design's first D-step had SB10YD's bound
1.39 % above the peak where the rounds reached 0.02 %, and skipping them took μ full /
reduced (2 iterations) from 1.0446 / 1.0548 to 1.0733 / 1.0813. An order-search stop
rule (stop when the next order does not lower the error) would not help either: on
p325's D-steps order 2 fits worse than order 1 and order 3 halves order 1's error
(max errors 1.17 / 1.26 / 0.49 / 0.39 at orders 1-4).
"""

from __future__ import annotations

import math

import control
import numpy as np
import slycot

from .dfit import DScaleFit, _cascade, _check
from .reduce import balreal

__all__ = ["fit_dscale_sb10yd", "realise_roots"]

#: A root whose imaginary part is below this fraction of its modulus is taken as real.
REAL_ROOT_RTOL = 1e-9


def realise_roots(gain: float, zeros: np.ndarray, poles: np.ndarray) -> control.StateSpace:
    """gain · ∏ (s − z_i) / ∏ (s − p_i) as a balanced state space (dimensionless).

    Real roots: :func:`extender.robust.dfit.fit_dscale`'s own realisation (first-order
    sections, to the bit); complex ones: the transfer function's python-control
    ``tf2ss`` form, balanced. The same roots always give the same matrices (a
    checkpoint's fits are checked against this rebuild).

    Parameters
    ----------
    gain : float
        High-frequency gain D(∞) (> 0).
    zeros, poles : numpy.ndarray
        Equally many zeros and poles, rad/s (real, or complex in conjugate pairs).

    Returns
    -------
    control.StateSpace

    Examples
    --------
    >>> import numpy as np
    >>> D = realise_roots(2.0, np.array([-1.0, -1.0]), np.array([-3 + 4j, -3 - 4j]))
    >>> D.nstates, round(abs(complex(D(0))), 6)   # 2 · 1 / 25
    (2, 0.08)
    """
    z = np.asarray(zeros)
    p = np.asarray(poles)
    if p.size == 0:
        return control.ss([], [], [], [[gain]])
    if not (np.iscomplexobj(z) or np.iscomplexobj(p)):
        return _cascade(gain, np.sort(-z.astype(float)), np.sort(-p.astype(float)))
    num = gain * np.real(np.poly(z))
    den = np.real(np.poly(p))
    return balreal(control.tf2ss(control.tf(num, den)))


def _roots(x: np.ndarray) -> np.ndarray | None:
    """Roots with negligible imaginary parts made real, pairs made exactly conjugate and
    sorted (a stable order); a real array when all are real; None if the complex ones
    do not come in pairs."""
    x = np.asarray(x, complex)
    real = np.abs(x.imag) <= REAL_ROOT_RTOL * np.maximum(np.abs(x), 1.0)
    upper = x[~real & (x.imag > 0)]
    if real.sum() + 2 * upper.size != x.size:
        return None
    reals = np.sort(x[real].real)
    if upper.size == 0:
        return reals
    upper = np.sort_complex(upper)
    pairs = np.column_stack([upper, np.conj(upper)]).ravel()
    return np.concatenate([reals.astype(complex), pairs])


def fit_dscale_sb10yd(
    omega: np.ndarray, mag: np.ndarray, order: int, *, tol: float = 0.05
) -> DScaleFit | None:
    """Fit a stable, minimum-phase D(s) of ``order`` to magnitudes by SLICOT SB10YD.

    SB10YD (slycot, ``flag=1``) fits the data as a frequency response with zero phase
    and reflects the fit's poles and zeros into the left half plane; its poles and zeros
    may be complex (the real-corner fit of :func:`~extender.robust.dfit.fit_dscale`'s
    cannot be). The result is checked, not trusted: every pole and zero strictly stable,
    the gain finite and nonzero (its sign is dropped: a D-scale acts through |D| only).

    Parameters
    ----------
    omega : array_like
        Frequencies, rad/s (finite, > 0, increasing).
    mag : array_like
        |D| at ``omega`` (finite, > 0; dimensionless).
    order : int
        Number of poles (and zeros) to fit (>= 1).
    tol : float
        Relative tolerance that ``converged`` reports against (0.05 = 5 %).

    Returns
    -------
    DScaleFit or None
        The fit (``max_error``: the largest relative magnitude error on the grid), or
        None when SB10YD fails or returns an unstable, non-minimum-phase or singular fit.

    Examples
    --------
    >>> import numpy as np
    >>> w = np.logspace(-1, 2, 60)
    >>> d = np.abs((1j * w + 1) * (1j * w + 2) / ((1j * w) ** 2 + 8 * 1j * w + 100))
    >>> fit = fit_dscale_sb10yd(w, d, 2)
    >>> fit.order, bool(fit.max_error < 0.05), bool(np.iscomplexobj(fit.poles))
    (2, True, True)
    """
    w, d, _ = _check(omega, mag, None)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order is {order!r}; expected an integer >= 1 (poles of D)")
    if np.any(np.diff(w) <= 0):
        raise ValueError("omega: expected increasing frequencies (rad/s)")
    try:
        n, A, B, C, Dm = slycot.sb10yd(
            discfl=0, flag=1, lendat=w.size, rfrdat=d, ifrdat=np.zeros_like(d), omega=w,
            n=int(order), tol=0.0,
        )  # fmt: skip
    except (slycot.exceptions.SlycotError, ValueError, ArithmeticError):
        return None
    g = float(np.asarray(Dm).ravel()[0]) if np.size(Dm) else math.nan
    if n < 1 or not (math.isfinite(g) and g != 0.0) or not np.all(np.isfinite(A)):
        return None
    A, B, C = np.asarray(A)[:n, :n], np.asarray(B)[:n, :1], np.asarray(C)[:1, :n]
    poles = _roots(np.linalg.eigvals(A))
    zeros = _roots(np.linalg.eigvals(A - B @ C / g))
    if poles is None or zeros is None or poles.size != zeros.size:
        return None
    if np.any(np.real(poles) >= 0) or np.any(np.real(zeros) >= 0):
        return None
    gain = abs(g)
    D = realise_roots(gain, zeros, poles)
    Dinv = realise_roots(1.0 / gain, poles, zeros)
    resp = np.abs(np.asarray(D(1j * w), complex)).ravel()
    if not np.all(np.isfinite(resp)) or np.any(resp <= 0):
        return None
    err = math.expm1(float(np.max(np.abs(np.log(resp / d)))))
    return DScaleFit(
        D=D,
        Dinv=Dinv,
        tf=control.tf(gain * np.real(np.poly(zeros)), np.real(np.poly(poles))),
        order=int(poles.size),
        zeros=zeros,
        poles=poles,
        gain=gain,
        max_error=err,
        converged=err <= tol,
    )
