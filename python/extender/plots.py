"""Plots of the toolbox's results (matplotlib, Agg backend; one function per kind).

Each function draws on ``ax`` (or a new figure), saves a PNG when ``path`` is given and
returns the Axes, so figures can be composed or tested without a display.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["mu"]


def _finish(ax: Any, path: str | Path | None) -> Any:
    if path is not None:
        ax.figure.savefig(Path(path), dpi=150, bbox_inches="tight")
    return ax


def mu(sweep: Any, ax: Any = None, path: str | Path | None = None) -> Any:
    """Upper and lower μ bounds against frequency (log-x), like the paper's Fig. 15.

    Parameters
    ----------
    sweep : extender.robust.MuSweep
        Result of :func:`extender.robust.mu_sweep` (``.omega`` in rad/s).
    ax : matplotlib Axes, optional
        Where to draw; a new figure is made when omitted.
    path : str or Path, optional
        Save the figure there as PNG.

    Returns
    -------
    matplotlib Axes

    Examples
    --------
    >>> import control, numpy as np
    >>> from extender.robust import mu_sweep
    >>> sw = mu_sweep(control.ss([[-1.0]], [[1.0]], [[2.0]], [[0.0]]), [[1, 1]],
    ...               np.logspace(-2, 2, 10))
    >>> ax = mu(sw)
    >>> ax.get_xscale()
    'log'
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(6.0, 3.6))
    om = np.asarray(sweep.omega, float)
    ax.semilogx(om, np.asarray(sweep.upper), "-", color="C0", label="μ upper bound")
    ax.semilogx(om, np.asarray(sweep.lower), "--", color="C1", label="μ lower bound")
    ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("frequency ω (rad/s)")
    ax.set_ylabel("μ")
    ax.set_title(
        f"structured singular value (peak {sweep.peak_upper:.4g} at {sweep.omega_peak:.3g} rad/s)"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best")
    return _finish(ax, path)
