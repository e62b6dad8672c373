"""Figs. 13-17 of the paper from a design run (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ...plots import mu  # noqa: E402

__all__ = ["design_figures"]


def _bode_mag(ax: Any, sys: Any, omega: np.ndarray, label: str, **kw: Any) -> None:
    """|G(jω)| of a SISO system in dB against ω (rad/s) on ``ax``."""
    import control

    # magnitude and phase, not ``.complex``: python-control 0.10.1 has no such attribute
    resp = control.frequency_response(sys, omega)
    ax.semilogx(omega, 20 * np.log10(np.asarray(resp.magnitude).ravel()), label=label, **kw)


def design_figures(result: Any, out: str | Path) -> dict[str, Path]:
    """Draw Figs. 13-17 of a design run as PNG files in ``out``.

    Files: ``fig13_wf.png`` (|W_f(jω)|, Eq. 10), ``fig14_wpf.png`` (|W_pf(jω)|, Eq. 12),
    ``fig15_mu_iterations.png`` (μ upper/lower bounds of every D-K iteration),
    ``fig16_bode_reduced.png`` (gain and phase of the reduced controller, V/N and deg)
    and ``fig17_mu_reduced.png`` (μ of the reduced controller's closed loop). Frequencies
    are in rad/s, gains in dB.

    Parameters
    ----------
    result : extender.design.DesignResult
        From :func:`extender.design.design`.
    out : str or Path
        Output directory (created).

    Returns
    -------
    dict of str to Path
        Figure name (``"fig13"`` ...) to the file written.

    Examples
    --------
    >>> from extender.paper.design import design  # doctest: +SKIP
    >>> files = design_figures(design(iterations=0), "/tmp/figs")  # doctest: +SKIP
    >>> sorted(files)  # doctest: +SKIP
    ['fig13', 'fig14', 'fig15', 'fig16', 'fig17']
    """
    import control

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    syn = result.synthesis
    om_w = np.logspace(-2, 7, 400)
    weights = result.problem.weights()
    files: dict[str, Path] = {}

    def save(key: str, name: str, fig: Any) -> None:
        path = out / name
        fig.savefig(path, dpi=150, bbox_inches="tight")
        plt.close(fig)
        files[key] = path

    for key, name, wname, title in (
        ("fig13", "fig13_wf.png", "Wf", "actuator uncertainty weight W_f (Eq. 10)"),
        ("fig14", "fig14_wpf.png", "Wpf", "performance weight W_pf (Eq. 12)"),
    ):
        fig, ax = plt.subplots(figsize=(6.0, 3.6))
        _bode_mag(ax, weights[wname], om_w, f"|{wname}(jω)|", color="C0")
        ax.set_xlabel("frequency ω (rad/s)")
        ax.set_ylabel("gain (dB)")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        save(key, name, fig)

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    om = np.asarray(syn.omega, float)
    for i, (up, lo) in enumerate(zip(syn.upper, syn.lower, strict=True)):
        lab = "H∞ (iteration 0)" if i == 0 else f"iteration {i}"
        ax.semilogx(om, np.asarray(up), "-", color=f"C{i % 10}", label=f"{lab}: upper")
        ax.semilogx(om, np.asarray(lo), "--", color=f"C{i % 10}", lw=0.8)
    ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("frequency ω (rad/s)")
    ax.set_ylabel("μ (solid: upper, dashed: lower)")
    ax.set_title("μ bounds per D-K iteration")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    save("fig15", "fig15_mu_iterations.png", fig)

    K = result.K_reduced
    resp = control.frequency_response(K, om)  # magnitude · e^{j phase}: any 0.10.x
    H = (np.asarray(resp.magnitude) * np.exp(1j * np.asarray(resp.phase))).reshape(
        K.noutputs, K.ninputs, om.size
    )
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.5, 5.0), sharex=True)
    for j in range(K.ninputs):
        h = H[0, j]
        ax1.semilogx(om, 20 * np.log10(np.abs(h)), label=f"y{j + 1} → u")
        ax2.semilogx(om, np.degrees(np.unwrap(np.angle(h))))
    ax1.set_ylabel("gain (dB re 1 V/N)")
    ax1.set_title(f"reduced controller (order {K.nstates})")
    ax1.grid(True, which="both", alpha=0.3)
    if K.ninputs > 1:
        ax1.legend(loc="best")
    ax2.set_ylabel("phase (deg)")
    ax2.set_xlabel("frequency ω (rad/s)")
    ax2.grid(True, which="both", alpha=0.3)
    save("fig16", "fig16_bode_reduced.png", fig)

    ax = mu(result.mu_reduced)
    ax.set_title(
        f"μ, reduced controller (order {K.nstates}): peak {result.mu_reduced.peak_upper:.4g}"
    )
    save("fig17", "fig17_mu_reduced.png", ax.figure)
    return files
