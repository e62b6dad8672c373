"""Figures of the paper's Sec. 3, reproduced on the simulator: Fig. 9 (the
identification input) and Fig. 11 (estimated vs true force on a spring).

matplotlib with the Agg backend; each function writes one PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .. import ident  # noqa: E402

__all__ = ["plot_fig9", "plot_fig11"]


def plot_fig9(path: str | Path, *, T: float = ident.DEFAULT_CHIRP["T"], dt: float = 1e-3) -> Path:
    """Fig. 9: the chirp with DC offset used for identification (0-100 rad/s).

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    T : float
        Chirp duration, s.
    dt : float
        Sample period, s.

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile, os
    >>> p = plot_fig9(os.path.join(tempfile.mkdtemp(), "fig9.png"), T=5.0)
    >>> p.stat().st_size > 0
    True
    """
    c = ident.DEFAULT_CHIRP
    t, u = ident.chirp(T, dt, c["w0"], c["w1"], c["amplitude"], c["offset"])
    fig, ax = plt.subplots(figsize=(7, 3.2), constrained_layout=True)
    ax.plot(t, u, lw=0.4)
    ax.axhline(c["offset"], color="k", lw=0.8, ls="--", label=f"DC offset {c['offset']} V")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("input u (V)")
    ax.set_title(f"Fig. 9: identification input, linear chirp {c['w0']:g}-{c['w1']:g} rad/s")
    ax.legend(loc="upper right")
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_fig11(path: str | Path, *, T: float = 10.0, identified: bool = True) -> Path:
    """Fig. 11: estimated external force against the spring's true force.

    The link identified from the simulated chirp (``identified=True``) or the
    paper's Table 1 values estimates the force of a spring it stretches; the true
    force is drawn raw and through the same filter E_f (whose delay the paper
    notes as "a phase delay is observed").

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    T : float
        Experiment duration, s.
    identified : bool
        Use parameters identified by :func:`extender.paper.ident.reproduce_table1`.

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile, os
    >>> p = plot_fig11(os.path.join(tempfile.mkdtemp(), "fig11.png"), T=3.0, identified=False)
    >>> p.suffix
    '.png'
    """
    params = ident.reproduce_table1().identified if identified else None
    r = ident.spring_experiment(params, T=T)
    fig, ax = plt.subplots(figsize=(7, 3.2), constrained_layout=True)
    ax.plot(r["t"], r["f_ex"], color="0.6", lw=1.0, label="spring force (true)")
    ax.plot(r["t"], r["f_ex_filtered"], "k--", lw=1.0, label="true force through $E_f$")
    ax.plot(r["t"], r["f_hat"], "C3", lw=1.2, label="estimated $\\hat F_{ex}$ (Eq. 5, 8)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N m)")
    err = r["f_hat"] - r["f_ex_filtered"]
    ok = np.isfinite(err) & (r["t"] > 1.0)
    ax.set_title(
        f"Fig. 11: force estimation on a spring (error vs filtered truth: "
        f"RMS {np.sqrt(np.mean(err[ok] ** 2)):.2f} N m)"
    )
    ax.legend(loc="upper right", fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
