"""The paper's identification experiments: Table 1 from a simulated chirp (Sec. 3.3.1,
Fig. 9) and the spring experiment of the force estimator (Sec. 3.3.2, Figs. 10-11).

The identification itself (the chirp, the regressors of Eq. 4 and Potter's RLS) is the
toolbox's :mod:`extender.ident`; this module runs it on the paper's link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import simulate_link
from ..ident import FloatArray, LinkParameters, chirp, identify

__all__ = [
    "DEFAULT_CHIRP",
    "PAPER_TABLE1",
    "Table1",
    "reproduce_table1",
    "spring_experiment",
]

#: Table 1 of the paper (J in N m s^2/rad, D in N m s/rad, Mg and C in N m) and E (N m/V).
PAPER_TABLE1: dict[str, float] = {"J": 4.48, "D": 23.2, "C": 14.54, "Mg": 35.01, "E": 118.0}

#: Chirp used to reproduce Table 1 (Fig. 9): V, V, s, rad/s.
DEFAULT_CHIRP = {"amplitude": 0.4, "offset": 0.1, "T": 60.0, "w0": 0.0, "w1": 100.0}


def _simulate(u: FloatArray, dt: float, link: dict[str, float], **options: Any) -> dict[str, Any]:
    """The simulated link (Eq. 2 with stick-slip) with the parameters ``link`` (Table 1's
    keys J, D, Mg, C, E) driven by the voltage ``u`` (V) at period ``dt`` (s)."""
    return simulate_link(u, dt, link["J"], link["D"], link["Mg"], link["C"], link["E"], **options)


@dataclass(frozen=True)
class Table1:
    """Table 1 reproduced: the paper's values beside ours.

    Attributes
    ----------
    identified : LinkParameters
        Our identification.
    truth : dict
        Parameters the simulation used (the paper's Table 1 by default).
    paper : dict
        The paper's Table 1.
    """

    identified: LinkParameters
    truth: dict[str, float]
    paper: dict[str, float] = field(default_factory=lambda: dict(PAPER_TABLE1))

    @property
    def relative_errors(self) -> dict[str, float]:
        """(ours - truth) / truth for J, D, Mg, C."""
        ours = self.identified
        return {k: getattr(ours, k) / self.truth[k] - 1.0 for k in ("J", "D", "Mg", "C")}

    def to_markdown(self) -> str:
        """The table as Markdown (units in the header)."""
        units = {"J": "N m s²/rad", "D": "N m s/rad", "Mg": "N m", "C": "N m"}
        rows = [
            "| parameter | paper (Table 1) | identified | ± 1σ (noise only) | error |",
            "|---|---|---|---|---|",
        ]
        std = dict(zip(("J", "D", "Mg", "C"), self.identified.std, strict=True))
        for k in ("J", "D", "Mg", "C"):
            rows.append(
                f"| {k} ({units[k]}) | {self.paper[k]:.2f} | {getattr(self.identified, k):.3f} "
                f"| {std[k]:.1e} | {100 * self.relative_errors[k]:+.2f} % |"
            )
        return "\n".join(rows)

    def __str__(self) -> str:
        return self.to_markdown()


def reproduce_table1(
    *,
    T: float = DEFAULT_CHIRP["T"],
    dt: float = 1e-3,
    amplitude: float = DEFAULT_CHIRP["amplitude"],
    offset: float = DEFAULT_CHIRP["offset"],
    w1: float = DEFAULT_CHIRP["w1"],
    fs_max: float | None = None,
    counts_per_rev: int = 400_000,
    params: dict[str, float] | None = None,
    delta: float = 0.005,
) -> Table1:
    """Simulate the chirp experiment with Table 1's values and identify them again.

    The link of Eq. 2 (with Karnopp stiction at ``fs_max``, default 1.2 C) is
    driven by :func:`chirp` at 1 kHz and read through a 400 000 count/rev encoder
    (2000 lines x 4 x 50:1 harmonic drive); :func:`identify` then recovers X.

    Parameters
    ----------
    T : float
        Record length, s.
    dt : float
        Sample period, s.
    amplitude, offset : float
        Chirp amplitude and DC offset, V.
    w1 : float
        Final chirp frequency, rad/s.
    fs_max : float, optional
        Static-friction limit of the simulated link, N m (default 1.2 C).
    counts_per_rev : int
        Encoder counts per link revolution.
    params : dict, optional
        J, D, Mg, C, E to simulate instead of the paper's Table 1.
    delta : float
        Insensitive band of sω, rad/s.

    Returns
    -------
    Table1

    Examples
    --------
    >>> tab = reproduce_table1(T=20.0)
    >>> abs(tab.relative_errors["Mg"]) < 0.02
    True
    """
    truth = dict(PAPER_TABLE1 if params is None else params)
    fs = 1.2 * truth["C"] if fs_max is None else fs_max
    _, u = chirp(T, dt, 0.0, w1, amplitude, offset)
    # Start at rest at the static equilibrium of the offset voltage.
    q0 = math.asin(max(-1.0, min(1.0, truth["E"] * offset / truth["Mg"])))
    sim = _simulate(u, dt, truth, fs_max=fs, counts_per_rev=counts_per_rev, q0=q0)
    ident = identify(u, sim["q"], dt, E=truth["E"], delta=delta)
    return Table1(identified=ident, truth=truth)


def spring_experiment(
    params: LinkParameters | None = None,
    *,
    T: float = 10.0,
    dt: float = 1e-3,
    k: float = 200.0,
    q_rest: float = 0.3,
    amplitude: float = 0.25,
    omega: float = 2.0,
    fs_max: float | None = None,
    counts_per_rev: int = 400_000,
) -> dict[str, FloatArray]:
    """The spring experiment of Sec. 3.3.2 (Fig. 10-11), on the simulated link.

    A spring F_ex = k (q - q_rest) loads the link while it follows a sinusoidal
    velocity command (angle q_d = q_rest + amplitude (1 - cos(omega t))). The
    voltage is the model's inverse dynamics along q_d (perfect velocity control of
    the nominal link), so the link is stretched against the spring.

    Parameters
    ----------
    params : LinkParameters, optional
        Estimator parameters (default: the paper's Table 1 exactly).
    T, dt : float
        Duration and sample period, s.
    k : float
        Spring stiffness, N m/rad.
    q_rest : float
        Spring rest angle, rad.
    amplitude : float
        Half the stroke of the angle command, rad.
    omega : float
        Frequency of the velocity command, rad/s.
    fs_max : float, optional
        Static friction of the simulated link, N m (default 1.2 C).
    counts_per_rev : int
        Encoder counts per link revolution.

    Returns
    -------
    dict
        t (s), u (V), q (rad, encoder), f_ex (true force, N m),
        f_hat (estimate, N m, aligned with t), f_ex_filtered (true force through E_f, N m).

    Examples
    --------
    >>> r = spring_experiment(T=2.0)
    >>> sorted(r)[:3]
    ['f_ex', 'f_ex_filtered', 'f_hat']
    """
    import scipy.signal

    P = PAPER_TABLE1
    fs = 1.2 * P["C"] if fs_max is None else fs_max
    if params is None:
        params = LinkParameters(P["J"], P["D"], P["Mg"], P["C"], P["E"], fs, np.eye(4))
    t = np.arange(int(round(T / dt))) * dt
    qd = q_rest + amplitude * (1.0 - np.cos(omega * t))
    vd = amplitude * omega * np.sin(omega * t)
    ad = amplitude * omega**2 * np.cos(omega * t)
    drive = P["J"] * ad + P["D"] * vd + P["Mg"] * np.sin(qd) + P["C"] * np.sign(vd)
    u = (drive + k * (qd - q_rest)) / P["E"]
    sim = _simulate(
        u, dt, P, fs_max=fs, counts_per_rev=counts_per_rev, q0=q_rest, spring=(k, q_rest)
    )
    est = params.estimator(dt=dt)
    fhat = est.run(u, sim["q"])
    lag = est.lookahead
    aligned = np.full_like(fhat, np.nan)
    aligned[: len(fhat) - lag] = fhat[lag:]
    # The reference: the true force through the same E_f (scipy, linear
    # interpolation between samples), starting from the same steady state.
    wc = 50.0
    ef = scipy.signal.ZerosPolesGain([], [-wc] * 4, wc**4)
    f0 = sim["f_ex"][0]
    _, ref, _ = scipy.signal.lsim(ef, sim["f_ex"] - f0, t)
    return {
        "t": t,
        "u": u,
        "q": sim["q"],
        "f_ex": sim["f_ex"],
        "f_hat": aligned,
        "f_ex_filtered": ref + f0,
    }
