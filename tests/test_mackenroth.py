"""Issue 26 criterion 5: on dkpy's Mackenroth aircraft example, musyn's μ <= dkpy's.

The reference is measured here, not copied: dkpy's own D-K (``DkIterFixedOrder``: SLICOT
H∞, LMI μ bisection, SLICOT SB10YD D fits, 3 iterations, order-4 fits, as in
``benches/bench_hinfstruct.py`` part 2) on the same plant and grid, and both controllers'
μ re-measured by the same ``mu_sweep``, so neither tool's own μ report is trusted.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

from extender.robust import mu_sweep, musyn
from extender.robust.systems import lft

#: dkpy's example 6 as the bench runs it: 100 frequencies 2π·[0.01, 100] rad/s
OMEGA = 2 * np.pi * np.logspace(-2, 2, 100)
BLK = np.array([[2, 2], [7, 8]])


def _mu(P: control.StateSpace, K: control.StateSpace, ny: int, nu: int) -> float:
    CL = lft(P, K, ny, nu)
    assert np.all(np.linalg.eigvals(CL.A).real < 0), "closed loop unstable"
    return float(mu_sweep(CL, BLK, OMEGA).peak_upper)


@pytest.mark.slow
def test_mackenroth_mu_at_most_dkpys():
    """musyn at its defaults (3 iterations, order-4 fits, as dkpy's example) against dkpy
    measured in the same run (20 min wall on the loaded 2-core machine, almost all of it
    dkpy's LMI μ bisection on one core; musyn ~1 min).
    Measured on this tree: musyn 0.977593 (0.978249 without the final polish,
    ``final_gamma_tol=None``; 0.9851 before the SB10YD D-fit candidate), dkpy 0.977601.

    Tolerance: none, musyn's μ <= dkpy's. Both numbers come from the same ``mu_sweep`` on
    the same grid (the same computation on two loops, so no tool's own μ report is
    compared), and the final polish solves the returned iterate's K-step to 1e-6 in γ,
    where gamma_tol 1e-3 left μ 0.07 % above dkpy's. The margin is small (8e-6 relative:
    both controllers are at the same D-K fixed point within their γ tolerances); a
    failure here on another BLAS means the polish's γ no longer reaches it."""
    dkpy = pytest.importorskip("dkpy", reason="dkpy (the reference D-K) is not installed")
    warnings.simplefilter("ignore", FutureWarning)
    eg = dkpy.example_mackenroth2004_p430()
    P = control.ss(eg["P"].A, eg["P"].B, eg["P"].C, eg["P"].D)
    ny, nu = eg["n_y"], eg["n_u"]
    r = musyn(P, BLK, ny, nu, iterations=3, dscale_order=4, omega=OMEGA, progress=False)
    mu_ours = _mu(P, r.K, ny, nu)
    dk_iter = dkpy.DkIterFixedOrder(
        controller_synthesis=dkpy.HinfSynSlicot(),
        # n_jobs=1: one core (the frequencies are independent; the numbers are the same)
        structured_singular_value=dkpy.SsvLmiBisection(n_jobs=1),
        d_scale_fit=dkpy.DScaleFitSlicot(),
        n_iterations=3,
        fit_order=4,
    )
    K = dk_iter.synthesize(eg["P"], ny, nu, OMEGA, BLK)[0]
    mu_dkpy = _mu(P, control.ss(K.A, K.B, K.C, K.D), ny, nu)
    assert mu_ours <= mu_dkpy, (mu_ours, mu_dkpy)
