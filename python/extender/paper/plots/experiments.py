"""Figures of the paper's Sec. 4.4 reproduced on the simulator (Figs. 19-22) and the
robustness sweep beyond the paper. matplotlib (Agg); each function writes one PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import NullLocator  # noqa: E402

from ..experiments import ExperimentResult, RobustnessResult  # noqa: E402

__all__ = [
    "plot_human_vs_estimated",
    "plot_estimated_vs_true",
    "plot_intention_sweep",
    "plot_robustness",
]


def _save(f: plt.Figure, path: str | Path) -> Path:
    f.tight_layout()
    path = Path(path)
    f.savefig(path, dpi=120)
    plt.close(f)
    return path


def plot_human_vs_estimated(
    res: ExperimentResult, path: str | Path, *, alpha: float = 0.1, fig: int = 19
) -> Path:
    """Figs. 19/21: the human force f_h and α·f̂_e, both in N.

    The paper plots the estimated force magnified to the human's scale; with α = 0.1
    the controller's goal is f_h = α f̂_e, so the two curves should overlay.
    """
    r = res.sim
    f, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(r.t, r.f_h_filt, "-", lw=1.2, label="human force $f_h$ (sensor, filtered)")
    ax.plot(r.t, alpha * r.f_e_hat, ":", lw=1.6, label=rf"$\alpha\,\hat f_e$ ($\alpha$={alpha})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(f"Fig. {fig}: human / estimated force ({res.name}), error {100 * res.error:.1f} %")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return _save(f, path)


def plot_estimated_vs_true(res: ExperimentResult, path: str | Path, *, fig: int = 20) -> Path:
    """Figs. 20/22: estimated environment force f̂_e against the true f_e (N)."""
    r = res.sim
    f, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(r.t, r.f_e, "--", lw=1.2, label="true $f_e$ (simulated sensor on the spring)")
    ax.plot(r.t, r.f_e_hat, "-", lw=1.0, label=r"estimated $\hat f_e$ (Eqs. 5-8)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(
        f"Fig. {fig}: estimated / measured force ({res.name}), "
        f"RMS error {100 * res.estimation_rms:.1f} % of peak"
    )
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return _save(f, path)


def plot_robustness(rob: RobustnessResult, path: str | Path) -> Path:
    """Error against environment stiffness (N/m) over corners and Monte Carlo samples."""
    f, ax = plt.subplots(figsize=(7, 3.2))
    for kind, marker in (("corner", "s"), ("random", "o")):
        pts = [s for s in rob.samples if s["kind"] == kind and s["k_env"] > 0]
        if not pts:
            continue
        k = np.array([s["k_env"] for s in pts])
        e = np.array([100 * s["error"] for s in pts])
        bad = np.array([not (s["linear_stable"] and s["sim_stable"]) for s in pts])
        ax.plot(k[~bad], e[~bad], marker, ms=4, ls="none", label=f"{kind} (stable)")
        if bad.any():
            ax.plot(
                k[bad],
                np.minimum(e[bad], 100),
                "x",
                color="red",
                ls="none",
                label=f"{kind} (unstable)",
            )
    ax.axhline(10.0, color="k", lw=0.8, ls="--", label="10 % claim")
    ax.set_xlabel("environment stiffness (N/m)")
    ax.set_ylabel(r"$\max|f_h-\alpha\hat f_e| / \max|f_h|$ (%)")
    ax.set_title("Robustness: human ±20/30/30 %, environment 0-25 kN/m")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(f, path)


def plot_intention_sweep(
    sweeps: dict[str, dict[str, Any]], path: str | Path, *, chosen: float | None = None
) -> Path:
    """Force error (%) against the intention's frequency (rad/s), per design and experiment.

    ``sweeps`` maps a design's label to ``{"omega": [...], "spring": [...], "wire": [...]}``
    (errors as fractions); ``chosen`` marks the frequency of the claims table.
    """
    f, ax = plt.subplots(figsize=(7, 4.6))
    ticks: set[float] = set()
    for i, (label, sw) in enumerate(sweeps.items()):
        ticks.update(float(w) for w in sw["omega"])
        om = np.asarray(sw["omega"], float)
        for name, ls in (("spring", "-"), ("wire", "--")):
            ax.plot(om, 100 * np.asarray(sw[name], float), ls, marker="o", ms=3,
                    color=f"C{i}", label=f"{label}: {name}")  # fmt: skip
    ax.axhline(10.0, color="k", lw=0.8, ls=":", label="10 % claim")
    if chosen is not None:
        ax.axvline(chosen, color="0.5", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(sorted(ticks), [f"{w:g}" for w in sorted(ticks)])
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xlabel("frequency of the human's intention (rad/s)")
    ax.set_ylabel(r"$\max|f_h-\alpha\hat f_e| / \max|f_h|$ (%)")
    ax.set_title("Force error against intention frequency (20 N, α = 0.1, 1 kHz)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6.5, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.16))
    f.tight_layout()
    return _save(f, path)
