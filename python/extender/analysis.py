"""A controller against a plant: is the closed loop stable, continuous and sampled?

What it is for: the checks every design ends with, for any generalized plant P (its last
``nmeas`` outputs measured, its last ``ncon`` inputs controlled) and controller u = K y:
the closed loop's poles (:func:`closed_loop_stable`, :func:`closed_loop_max_real_pole`)
and the spectral radius of the sampled-data loop the 1 kHz runtime realises
(:func:`sampled_loop_spectral_radius`). μ of the same loop is :func:`extender.robust.mu_sweep`
on :func:`extender.robust.systems.lft`.
"""

from __future__ import annotations

import math

import control
import numpy as np

from .blas import single_threaded
from .export import discretize
from .robust.systems import lft

__all__ = ["closed_loop_max_real_pole", "closed_loop_stable", "sampled_loop_spectral_radius"]


def closed_loop_stable(P: control.StateSpace, K: control.StateSpace, nmeas: int, ncon: int) -> bool:
    """True when every pole of the closed loop of P with u = K y has negative real part.

    Examples
    --------
    >>> import control
    >>> P = control.ss([[1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 0.0]])
    >>> closed_loop_stable(P, control.ss([], [], [], [[-2.0]]), 1, 1)  # pole at 1 - 2 = -1
    True
    """
    return closed_loop_max_real_pole(P, K, nmeas, ncon) < 0


@single_threaded
def closed_loop_max_real_pole(
    P: control.StateSpace, K: control.StateSpace, nmeas: int, ncon: int
) -> float:
    """Largest real part (rad/s) of the poles of P closed with u = K y (−inf: no states).

    Examples
    --------
    ẋ = x + u, y = x with u = −3 y: one pole at 1 − 3 = −2 rad/s.

    >>> import control
    >>> P = control.ss([[1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 0.0]])
    >>> closed_loop_max_real_pole(P, control.ss([], [], [], [[-3.0]]), 1, 1)
    -2.0
    """
    CL = lft(P, K, nmeas, ncon)
    if not CL.nstates:
        return -math.inf
    return float(np.max(np.linalg.eigvals(np.asarray(CL.A, float)).real))


@single_threaded
def sampled_loop_spectral_radius(
    P: control.StateSpace, K: control.StateSpace, nmeas: int, ncon: int, dt: float = 1e-3
) -> float:
    """Spectral radius of the sampled-data loop the runtime realises (< 1: stable).

    The plant is discretised exactly for a held input (ZOH, what the motor amplifier
    sees), the controller with Tustin (what :func:`~extender.export.export_controller`
    writes by default), and the two closed at period ``dt`` (s). Continuous
    stability does not imply this: controller dynamics beyond the Nyquist frequency
    π/dt (3142 rad/s at 1 kHz) are folded by the discretisation.

    Examples
    --------
    >>> import control
    >>> P = control.ss([[1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 0.0]])
    >>> bool(sampled_loop_spectral_radius(P, control.ss([], [], [], [[-2.0]]), 1, 1) < 1)
    True
    """
    Pd = control.sample_system(P, dt, method="zoh")
    Ad, Bd, Cd, Dd = discretize(K, dt, "tustin")
    Kd = control.ss(Ad, Bd, Cd, Dd, dt)
    CL = lft(Pd, Kd, nmeas, ncon)  # the LFT algebra is the same in discrete time
    if not CL.nstates:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(CL.A, float)))))
