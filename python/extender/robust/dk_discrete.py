"""Discrete-time μ-synthesis: D-K on a sampled plant through the bilinear (Tustin) map.

The map s = (2/T)(z − 1)/(z + 1) sends the unit circle onto the jω axis one to one,
z = e^{jωT} onto s = jω_c with ω_c = (2/T) tan(ωT/2), and the inside of the disk onto
the left half-plane. So a discrete plant P_d has a continuous twin P_c with
P_c(jω_c) = P_d(e^{jωT}) at every frequency, any controller K_c has the discrete twin
K_d = Tustin(K_c) with the same property, and the closed loops agree frequency by
frequency: the same μ at ω (discrete) and ω_c (continuous), the same H∞ norm, stability
inside the unit disk iff in the left half-plane. D-K on P_c over the warped grid
ω_c is therefore D-K on P_d over ω, with D-scales fitted on the unit circle's image;
the result is mapped back (K_d, the closed loop with P_d, the grid ω).

This is how early discrete H∞ codes worked (MATLAB's ``dhinf`` of the μ-Tools era);
SLICOT's discrete SB10DD is not used because hinfsyn's γ search, verification and
D-scale fits are continuous-time, and the bilinear twin keeps all of them unchanged.
The continuous twin is computed here (python-control and scipy have no d2c); Tustin
itself is :func:`scipy.signal.cont2discrete` (``"bilinear"``).

Examples
--------
>>> import control
>>> Gd = control.c2d(control.ss(control.tf([1.0], [1.0, 1.0])), 0.1, method="tustin")
>>> Gc = to_continuous(Gd)
>>> round(float(Gc.poles()[0].real), 12)                 # the pole at −1 comes back
-1.0
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from typing import Any

import control
import numpy as np
import scipy.signal

from .systems import lft

__all__ = [
    "discrete_omega",
    "musyn_discrete",
    "to_continuous",
    "to_discrete",
    "unwarp",
    "warp",
]


def to_continuous(sys: control.StateSpace) -> control.StateSpace:
    """The continuous twin of a discrete system under Tustin: H_c(s) = H_d(z) at
    z = (1 + sT/2)/(1 − sT/2) (the inverse of :func:`to_discrete`), labels kept.

    With α = 2/T and F = (I + A)⁻¹: A_c = α F (A − I), B_c = √(2α) F B,
    C_c = √(2α) C F, D_c = D − C F B (the √ split balances B and C).

    Raises
    ------
    ValueError
        A has an eigenvalue at z = −1 (a pole at infinite frequency of the twin).

    Examples
    --------
    >>> import control
    >>> Hd = control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.01)
    >>> Hc = to_continuous(Hd)
    >>> w = 0.3                                       # rad/s; its warped twin ω_c:
    >>> err = complex(Hc(1j * warp([w], 0.01)[0])) - complex(Hd(np.exp(1j * w * 0.01)))
    >>> abs(err) < 1e-12
    True
    """
    T = float(sys.dt)
    A, B, C, D = (np.asarray(getattr(sys, m), dtype=float) for m in "ABCD")
    n = A.shape[0]
    if n and np.min(np.abs(np.linalg.eigvals(A) + 1.0)) < 1e-10:
        raise ValueError(
            f"musyn: P (dt={T:g} s) has a pole at z = -1; expected none (it has no "
            "continuous twin under Tustin)"
        )
    alpha = 2.0 / T
    if n:
        F = np.linalg.inv(np.eye(n) + A)
        Ac, Bc = alpha * F @ (A - np.eye(n)), math.sqrt(2 * alpha) * F @ B
        Cc, Dc = math.sqrt(2 * alpha) * C @ F, D - C @ F @ B
    else:
        Ac, Bc, Cc, Dc = A, B, C, D
    return control.ss(
        Ac, Bc, Cc, Dc, inputs=sys.input_labels, outputs=sys.output_labels, name=sys.name
    )


def to_discrete(sys: control.StateSpace, T: float) -> control.StateSpace:
    """Tustin at period ``T`` (s), labels kept (:func:`scipy.signal.cont2discrete`).

    Examples
    --------
    >>> import control
    >>> K = to_discrete(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), 0.1)
    >>> K.dt, round(float(K.poles()[0].real), 12)            # (1 − 0.05) / (1 + 0.05)
    (0.1, 0.904761904762)
    """
    abcd = tuple(np.asarray(getattr(sys, m), dtype=float) for m in "ABCD")
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete(abcd, T, method="bilinear")
    return control.ss(Ad, Bd, Cd, Dd, T, inputs=sys.input_labels, outputs=sys.output_labels)


def warp(omega: Any, T: float) -> np.ndarray:
    """ω (rad/s, discrete, below π/T) to the twin's ω_c = (2/T) tan(ωT/2).

    Examples
    --------
    >>> round(float(warp([1.0], 1e-3)[0]), 9)                 # ≈ ω well below π/T
    1.000000083
    """
    return (2.0 / T) * np.tan(np.asarray(omega, dtype=float) * T / 2.0)


def unwarp(omega_c: Any, T: float) -> np.ndarray:
    """The inverse of :func:`warp`: ω = (2/T) arctan(ω_c T/2).

    Examples
    --------
    >>> round(float(unwarp(warp([3000.0], 1e-3), 1e-3)[0]), 9)
    3000.0
    """
    return (2.0 / T) * np.arctan(np.asarray(omega_c, dtype=float) * T / 2.0)


def discrete_omega(T: float, n: int = 200, lo: float = 1e-2) -> np.ndarray:
    """musyn's default grid for a sampled plant: ``n`` log-spaced points from ``lo`` to
    0.98 π/T rad/s (the continuous default's top, 1e5 rad/s, is beyond Nyquist).

    Examples
    --------
    >>> w = discrete_omega(1e-3, 5)
    >>> float(w[0]), round(float(w[-1]), 3)
    (0.01, 3078.761)
    """
    return np.logspace(math.log10(lo), math.log10(0.98 * math.pi / T), n)


def musyn_discrete(
    run: Callable[..., Any],
    P: control.StateSpace,
    blk: Any,
    nmeas: int,
    ncon: int,
    opts: Any,
    *,
    progress: bool,
    checkpoint: str | os.PathLike[str] | None,
    accept: Callable[[control.StateSpace], bool] | None,
    score: Callable[[control.StateSpace], float] | None,
) -> Any:
    """``run`` (musyn) on the continuous twin of P over the warped grid, mapped back."""
    T = float(P.dt)
    nyquist = math.pi / T
    omega = np.asarray(opts.omega if opts.omega is not None else discrete_omega(T), float)
    if np.any(omega <= 0) or np.any(omega >= nyquist):
        raise ValueError(
            f"musyn: omega spans [{omega.min():.6g}, {omega.max():.6g}] rad/s; for P with "
            f"dt={T:g} s expected frequencies in (0, π/dt = {nyquist:.6g}) rad/s"
        )
    opts_c = dataclasses.replace(opts, omega=tuple(float(w) for w in warp(omega, T)))
    # the user's accept and score see the discrete controller they will get
    acc = (lambda K: accept(to_discrete(K, T))) if accept is not None else None
    sco = (lambda K: score(to_discrete(K, T))) if score is not None else None
    res = run(to_continuous(P), blk, nmeas, ncon, options=opts_c, progress=progress,
              checkpoint=checkpoint, accept=acc, score=sco)  # fmt: skip
    K = to_discrete(res.K, T)
    history = [
        dataclasses.replace(h, omega_peak=float(unwarp(h.omega_peak, T))) for h in res.history
    ]
    unpolished = res.unpolished and dataclasses.replace(
        res.unpolished, omega_peak=float(unwarp(res.unpolished.omega_peak, T))
    )
    sweep = res.sweep and dataclasses.replace(res.sweep, omega=omega.copy())
    CL = lft(P, K, nmeas, ncon)  # systems.lft keeps P's timebase: the loop sampled at T
    return dataclasses.replace(
        res, K=K, CL=CL, omega=omega, sweep=sweep, history=history, unpolished=unpolished
    )
