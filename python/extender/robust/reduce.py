"""Balanced model reduction: square-root balanced truncation and Hankel singular values.

What it is for: reducing μ-synthesis controllers (order 50-60 after D-K iteration) to a
size that runs at 1 kHz, and balancing the realisations of stiff weights (W_f has
coefficients up to 3.6e8, Ef four repeated poles; see docs/interconnection.md).

Maths. For a stable G = (A, B, C, D) the controllability and observability Gramians
solve A Wc + Wc Aᵀ + B Bᵀ = 0 and Aᵀ Wo + Wo A + Cᵀ C = 0; the Hankel singular values are
σ_i = sqrt(λ_i(Wc Wo)). The square-root method factors Wc = Lc Lcᵀ, Wo = Lo Loᵀ, takes the
SVD Loᵀ Lc = U Σ Vᵀ and truncates with T = Lc V₁ Σ₁^(-1/2), T⁻¹ = Σ₁^(-1/2) U₁ᵀ Loᵀ. The
error bound is ‖G − G_r‖∞ ≤ 2 Σ_{i>r} σ_i.

An unstable (or marginally stable: integrators) part has no finite Gramians. It is
separated first (G = G_s + G_u by an ordered Schur form and a Sylvester equation), kept
unchanged, and only G_s is reduced. SLICOT AB09MD (truncation) and AB09ND (singular
perturbation, which matches the DC gain) do exactly this; they are called through slycot
rather than re-implemented.

When not to use it: for frequency-weighted reduction (controller reduction with the
plant as weight) use SLICOT AB09ID; plain balanced truncation ignores the loop.
"""

from __future__ import annotations

import warnings
from typing import Any, cast

import control
import numpy as np
import slycot
from slycot.exceptions import SlycotResultWarning

__all__ = ["balred", "balreal", "hsvd"]


def _as_statespace(sys: Any, name: str = "sys") -> control.StateSpace:
    """Return ``sys`` as a continuous-time StateSpace with finite matrices, or raise."""
    from .systems import as_system  # StateSpace, tf, (A, B, C, D); errors name `name`

    try:
        sys = cast(control.StateSpace, as_system(sys, name, allow_frd=False))
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    if not sys.isctime():
        raise ValueError(f"{name}: expected a continuous-time system, got dt={sys.dt!r}")
    for label, mat in (("A", sys.A), ("B", sys.B), ("C", sys.C), ("D", sys.D)):
        if not np.all(np.isfinite(mat)):
            raise ValueError(f"{name}.{label} contains non-finite entries (NaN or inf)")
    return sys


def _n_unstable(a: np.ndarray, alpha: float) -> int:
    """Number of eigenvalues of ``a`` with real part >= alpha (the part that is kept)."""
    if a.shape[0] == 0:
        return 0
    return int(np.sum(np.linalg.eigvals(a).real >= alpha))


def hsvd(sys: control.StateSpace | control.TransferFunction, *, alpha: float = 0.0) -> np.ndarray:
    """Hankel singular values of the stable part of a continuous-time system.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time system; may have unstable poles or integrators.
    alpha : float, optional
        Stability boundary (rad/s): eigenvalues with real part < ``alpha`` form the stable
        part. Default 0 (integrators count as unstable and are excluded).

    Returns
    -------
    numpy.ndarray
        The Hankel singular values of the alpha-stable part, in decreasing order
        (dimensionless gain of the Hankel operator, in the system's I/O units). Its length
        is the number of stable poles.

    Examples
    --------
    python-control's test case (values from MATLAB):

    >>> import control
    >>> sys = control.ss([[1., -2.], [3., -4.]], [[5.], [7.]], [[6., 8.]], [[9.]])
    >>> hsvd(sys).round(4).tolist()
    [24.4269, 0.5731]
    """
    sys = _as_statespace(sys)
    if not np.isfinite(alpha) or alpha > 0:
        raise ValueError(f"alpha = {alpha!r}: expected a finite stability boundary <= 0 (rad/s)")
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    nu = _n_unstable(sys.A, alpha)
    if n == 0 or nu == n or m == 0 or p == 0:
        return np.zeros(n - nu) if (m == 0 or p == 0) else np.zeros(0)
    _, _, _, _, ns, hsv = slycot.ab09md(
        "C", "B", "S", n, m, p, sys.A.copy(), sys.B.copy(), sys.C.copy(), alpha=alpha, tol=0.0
    )
    return np.asarray(hsv[:ns], dtype=float)


def balred(
    sys: control.StateSpace | control.TransferFunction,
    order: int | None = None,
    *,
    tol: float | None = None,
    method: str = "truncate",
    alpha: float = 0.0,
) -> control.StateSpace:
    """Balanced reduction of a continuous-time system, keeping any unstable part.

    Square-root balanced truncation (``method="truncate"``, SLICOT AB09MD) or singular
    perturbation approximation (``method="matchdc"``, SLICOT AB09ND, which preserves the
    DC gain of the stable part) of the alpha-stable part; the unstable part (poles with
    real part >= ``alpha``, integrators included) is separated and kept exactly.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time system of order n.
    order : int, optional
        Order of the result, counting the kept unstable poles: n_unstable <= order <= n.
        If the stable part has fewer than ``order - n_unstable`` states in a minimal
        realisation, the result has that smaller order.
    tol : float, optional
        Instead of ``order``: keep the Hankel singular values of the stable part that are
        greater than ``tol`` (SLICOT AB09MD's automatic order selection), so the error
        bound 2 Σ (discarded σ_i) is at most 2 (n_s − r) tol, and in practice
        far below. Give exactly one of ``order`` and ``tol``.
    method : {"truncate", "matchdc"}
        Truncation (exact at infinite frequency, D kept) or singular perturbation
        (exact at DC).
    alpha : float, optional
        Stability boundary (rad/s), <= 0. Default 0.

    Returns
    -------
    control.StateSpace
        The reduced system, with the input and output names of ``sys``. For the stable
        part, ‖G − G_r‖∞ <= 2 Σ of the discarded Hankel singular values.

    Raises
    ------
    ValueError
        If ``order`` is not an integer in [n_unstable, n], ``method`` is unknown, or the
        system has non-finite entries.

    Examples
    --------
    python-control's test case: num = [1 11 45 32], den = [1 15 60 200 60] to order 2.

    >>> import control, numpy as np
    >>> sys = control.ss(control.tf([1, 11, 45, 32], [1, 15, 60, 200, 60]))
    >>> red = balred(sys, 2)
    >>> red.nstates
    2
    >>> bool(np.all(np.linalg.eigvals(red.A).real < 0))
    True

    By tolerance: keep the Hankel singular values above 0.01.

    >>> hsvd(sys).round(4).tolist()
    [0.2094, 0.0991, 0.0474, 0.0054]
    >>> balred(sys, tol=0.01).nstates
    3
    """
    sys = _as_statespace(sys)
    if (order is None) == (tol is None):
        raise ValueError(f"balred: order = {order!r}, tol = {tol!r}; give exactly one of them")
    if tol is not None:
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol > 0:
            raise ValueError(f"balred: tol = {tol!r}; expected a finite number > 0")
        if not np.isfinite(tol):
            raise ValueError(f"balred: tol = {tol!r}; expected a finite number > 0")
        order = _n_unstable(sys.A, alpha) + int(np.sum(hsvd(sys, alpha=alpha) > tol))
    if method not in ("truncate", "matchdc"):
        raise ValueError(f"method = {method!r}: expected 'truncate' or 'matchdc'")
    if not np.isfinite(alpha) or alpha > 0:
        raise ValueError(f"alpha = {alpha!r}: expected a finite stability boundary <= 0 (rad/s)")
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
        raise ValueError(f"order = {order!r}: expected an integer")
    order = int(order)
    nu = _n_unstable(sys.A, alpha)
    if order < nu or order > n:
        raise ValueError(
            f"order = {order}: expected {nu} <= order <= {n} (the system has {n} states, "
            f"{nu} of them unstable or on the imaginary axis, which balred keeps)"
        )
    names = {"inputs": sys.input_labels, "outputs": sys.output_labels}
    if n == 0 or m == 0 or p == 0:
        return control.ss(sys.A, sys.B, sys.C, sys.D, **names)
    if method == "truncate":
        nr, ar, br, cr, _, _ = slycot.ab09md(
            "C", "B", "S", n, m, p, sys.A.copy(), sys.B.copy(), sys.C.copy(),
            alpha=alpha, nr=order, tol=0.0,
        )  # fmt: skip
        dr = sys.D.copy()
    else:
        nr, ar, br, cr, dr, _, _ = slycot.ab09nd(
            "C", "B", "S", n, m, p, sys.A.copy(), sys.B.copy(), sys.C.copy(), sys.D.copy(),
            alpha=alpha, nr=order, tol1=0.0, tol2=0.0,
        )  # fmt: skip
    return control.ss(ar[:nr, :nr], br[:nr, :], cr[:, :nr], dr, **names)


def balreal(sys: control.StateSpace | control.TransferFunction) -> control.StateSpace:
    """Balanced minimal realisation of a stable continuous-time system.

    Square-root balancing (SLICOT AB09AD at full order): the Gramians of the result are
    equal and diagonal (the Hankel singular values), and states below the numerical
    minimality tolerance n·eps·σ₁ are removed. Used to realise stiff weights such as
    W_f (coefficients up to 3.6e8) and Ef (four repeated poles) well conditioned.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Stable continuous-time system.

    Returns
    -------
    control.StateSpace
        Balanced realisation with the input and output names of ``sys``.

    Raises
    ------
    ValueError
        If ``sys`` is not strictly stable.

    Examples
    --------
    >>> import control, numpy as np
    >>> ef = balreal(control.tf([1], [1 / 50, 1]) ** 4)
    >>> ef.nstates
    4
    >>> round(float(abs(ef(0))), 12)
    1.0
    """
    sys = _as_statespace(sys)
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    names = {"inputs": sys.input_labels, "outputs": sys.output_labels}
    if n == 0 or m == 0 or p == 0:
        return control.ss(sys.A, sys.B, sys.C, sys.D, **names)
    if _n_unstable(sys.A, 0.0) > 0:
        raise ValueError(
            f"balreal: the system has poles {np.linalg.eigvals(sys.A)!r}; expected all in the "
            "open left half plane (use balred, which separates the unstable part)"
        )
    with warnings.catch_warnings():
        # AB09AD warns when nr = n exceeds the minimal order and returns the minimal
        # balanced realisation instead: that is what balreal is for (D-scale fits can
        # carry a near pole-zero cancellation), so the warning says nothing new.
        warnings.simplefilter("ignore", SlycotResultWarning)
        nr, ar, br, cr, _ = slycot.ab09ad(
            "C", "B", "S", n, m, p, sys.A.copy(), sys.B.copy(), sys.C.copy(), nr=n, tol=0.0
        )
    return control.ss(ar[:nr, :nr], br[:nr, :], cr[:, :nr], sys.D, **names)
