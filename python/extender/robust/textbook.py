"""Textbook μ-synthesis problems used as benchmarks of :func:`extender.robust.musyn`.

Skogestad & Postlethwaite, *Multivariable Feedback Control* (1st ed. 1996, §8.12.4;
2nd ed. 2005, p. 325): DK-iteration on the distillation column with input gain
uncertainty, the field's standard benchmark (MATLAB's μ toolbox script in the book,
``dkpy``'s ``example_skogestad2006_p325``).
"""

from __future__ import annotations

import control
import numpy as np

__all__ = ["distillation_dk"]


def distillation_dk() -> tuple[control.StateSpace, np.ndarray, int, int, np.ndarray]:
    """S&P's distillation DK problem: ``(P, blk, nmeas, ncon, omega)``.

    - G(s) = 1/(75 s + 1) · [[87.8, −86.4], [108.2, −109.6]] (LV configuration);
    - input gain uncertainty w_I(s) = (s + 0.2)/(0.5 s + 1) on both inputs
      (two 1×1 complex blocks);
    - performance weight w_P(s) = (s/2 + 0.05)/(s + 1e-4) on both outputs (one 2×2
      full block);
    - inputs [w_Δ (2), w (2), u (2)], outputs [z_Δ = w_I u, z_P = w_P (G (u + w_Δ) + w),
      v = −G (u + w_Δ) − w] (the book's ``sysic`` interconnection);
    - blk [[1, 1], [1, 1], [2, 2]]; 61 frequencies log-spaced on [1e-3, 1e3] rad/s.

    Every quantity is dimensionless (scaled plant); frequencies in rad/s (time in min in
    the book, which does not change μ).

    Examples
    --------
    >>> P, blk, ny, nu, w = distillation_dk()
    >>> P.noutputs, P.ninputs, P.nstates, ny, nu, w.size
    (6, 6, 6, 2, 2, 61)
    """
    g0 = np.array([[87.8, -86.4], [108.2, -109.6]])
    # G = g0/(75 s + 1): two first-order states (one per input channel); w_I =
    # (s + 0.2)/(0.5 s + 1) = 2 (s + 0.2)/(s + 2) and w_P in direct-term form
    G = control.ss(-np.eye(2) / 75.0, np.eye(2) / 75.0, g0, np.zeros((2, 2)))
    wi = control.ss([[-2.0]], [[1.0]], [[0.4 - 4.0]], [[2.0]])  # 2 (s + 0.2)/(s + 2)
    wp = control.ss([[-1e-4]], [[1.0]], [[0.05 - 0.5e-4]], [[0.5]])  # (s/2 + 0.05)/(s + 1e-4)
    Wi = control.append(wi, wi)
    Wp = control.append(wp, wp)
    # signals: x = [x_G (2), x_Wi (2), x_Wp (2)]; inputs [wd (2), w (2), u (2)]
    A = np.zeros((6, 6))
    B = np.zeros((6, 6))
    C = np.zeros((6, 6))
    D = np.zeros((6, 6))
    AG, BG, CG = np.asarray(G.A), np.asarray(G.B), np.asarray(G.C)
    Ai, Bi, Ci, Di = (np.asarray(m) for m in (Wi.A, Wi.B, Wi.C, Wi.D))
    Ap, Bp, Cp, Dp = (np.asarray(m) for m in (Wp.A, Wp.B, Wp.C, Wp.D))
    gi, ii, pi_ = slice(0, 2), slice(2, 4), slice(4, 6)
    wd, w, u = slice(0, 2), slice(2, 4), slice(4, 6)
    # G driven by u + wd
    A[gi, gi] = AG
    B[gi, wd] = BG
    B[gi, u] = BG
    # Wi driven by u; z_Δ = Wi u
    A[ii, ii] = Ai
    B[ii, u] = Bi
    C[0:2, ii] = Ci
    D[0:2, u] = Di
    # Wp driven by y + w, y = CG x_G; z_P = Wp (y + w)
    A[pi_, pi_] = Ap
    A[pi_, gi] = Bp @ CG
    B[pi_, w] = Bp
    C[2:4, pi_] = Cp
    C[2:4, gi] = Dp @ CG
    D[2:4, w] = Dp
    # v = −y − w
    C[4:6, gi] = -CG
    D[4:6, w] = -np.eye(2)
    P = control.ss(A, B, C, D)
    blk = np.array([[1, 1], [1, 1], [2, 2]])
    return P, blk, 2, 2, np.logspace(-3, 3, 61)
