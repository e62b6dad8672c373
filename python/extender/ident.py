"""Identification of the link (paper Sec. 3.3.1, Eqs. 2-4).

The pipeline: a chirp with a DC offset (Fig. 9) drives the link; the voltage u
and the encoder angle q are recorded at 1 kHz; the filtered regressors of Eq. 4
(E u* = A* X, A* = [q̈*, q̇*, (sin q)*, sω(q̇)*]) are built in Rust
(:func:`extender._core.link_regressors`) and X = [J, D, Mg, C] is estimated by
Potter's square-root RLS (:class:`extender.PotterRls`); as in the paper, the
final value of the recursion is the estimate.

Samples during and just after rest (the link held by static friction) do not
obey Eq. 3 and are left out: see ``crates/extender-core/src/estimator.rs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from . import _core

__all__ = ["LinkParameters", "chirp", "identify"]

FloatArray = npt.NDArray[np.float64]


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} is {value!r}; expected a finite number > 0")
    return float(value)


def chirp(
    T: float,
    dt: float = 1e-3,
    w0: float = 0.0,
    w1: float = 100.0,
    amplitude: float = 0.4,
    offset: float = 0.1,
) -> tuple[FloatArray, FloatArray]:
    """Linear chirp with a DC offset, the identification input of the paper's Fig. 9.

    u(t) = offset + amplitude sin(w0 t + (w1 - w0) t^2 / (2 T)): the instantaneous
    frequency sweeps linearly from w0 to w1, so the spectrum is (nearly) uniform
    between them ("0 (rad/s) and 100 (rad/s)" in the paper).

    Parameters
    ----------
    T : float
        Duration, s.
    dt : float
        Sample period, s.
    w0, w1 : float
        Start and end frequency, rad/s.
    amplitude : float
        Amplitude of the sine, V.
    offset : float
        DC offset, V (holds the link away from the bottom, so gravity is excited).

    Returns
    -------
    t : ndarray
        Sample times, s.
    u : ndarray
        Motor voltage, V.

    Examples
    --------
    >>> t, u = chirp(1.0, 1e-3, 0.0, 100.0, 0.4, 0.1)
    >>> len(u), float(u[0])
    (1000, 0.1)
    """
    T, dt = _positive("T", T), _positive("dt", dt)
    for name, v in (("w0", w0), ("w1", w1), ("amplitude", amplitude), ("offset", offset)):
        if not math.isfinite(v):
            raise ValueError(f"{name} is {v!r}; expected a finite number")
    t = np.arange(int(round(T / dt))) * dt
    phase = w0 * t + (w1 - w0) * t**2 / (2.0 * T)
    return np.asarray(t, dtype=np.float64), np.asarray(
        offset + amplitude * np.sin(phase), dtype=np.float64
    )


@dataclass(frozen=True)
class LinkParameters:
    """Identified link parameters X = [J, D, Mg, C] of Eq. 2.

    Attributes
    ----------
    J : float
        Inertia, N m s^2/rad.
    D : float
        Viscous friction, N m s/rad.
    Mg : float
        Gravity torque amplitude, N m.
    C : float
        Coulomb friction, N m.
    E : float
        Voltage-to-torque gain used (given, not identified), N m/V.
    fs_max : float
        Static-friction bound F_s^max, N m: as given, or estimated as the largest
        |E u - Mg sin q| seen while the link is held (a lower bound of the true value).
    covariance : ndarray
        (4, 4) covariance of [J, D, Mg, C]: Potter's P times the residual variance.
    residual_rms : float
        RMS of E u* - A* X over the samples used, N m.
    samples_used : int
        Number of samples that entered the RLS.
    """

    J: float
    D: float
    Mg: float
    C: float
    E: float
    fs_max: float
    covariance: FloatArray = field(repr=False)
    residual_rms: float = 0.0
    samples_used: int = 0

    @property
    def x(self) -> FloatArray:
        """X = [J, D, Mg, C]."""
        return np.array([self.J, self.D, self.Mg, self.C])

    @property
    def std(self) -> FloatArray:
        """Standard deviations of [J, D, Mg, C] from the covariance."""
        return np.sqrt(np.diag(self.covariance))

    def estimator(self, **kwargs: float | int | str) -> _core.ForceEstimator:
        """A :class:`extender.ForceEstimator` with these parameters.

        Examples
        --------
        >>> p = LinkParameters(4.48, 23.2, 35.01, 14.54, 118.0, 17.0, np.eye(4))
        >>> p.estimator(dt=1e-3).dt
        0.001
        """
        kw: dict = {"fs_max": self.fs_max, **kwargs}
        return _core.ForceEstimator(self.J, self.D, self.Mg, self.C, self.E, **kw)


def _record(u: npt.ArrayLike, q: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    u = np.ascontiguousarray(u, dtype=float)
    q = np.ascontiguousarray(q, dtype=float)
    if u.ndim != 1 or q.ndim != 1:
        raise ValueError(f"u.shape, q.shape are {u.shape}, {q.shape}; expected (N,) and (N,)")
    if u.shape != q.shape:
        raise ValueError(f"q has length {len(q)}; expected {len(u)} (the length of u)")
    for name, a in (("u", u), ("q", q)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] is {a[bad[0]]}; expected finite samples")
    return u, q


def identify(
    u: npt.ArrayLike,
    q: npt.ArrayLike,
    dt: float,
    *,
    E: float,
    delta: float = 0.005,
    cutoff: float = 50.0,
    fs_max: float | None = None,
    lookahead: int = 2,
    min_rest: int = 10,
    rest_tolerance: float = 1e-3,
    forgetting: float = 1.0,
    p0: float = 1e6,
) -> LinkParameters:
    """Identify J, D, Mg, C of Eq. 2 from a record of voltage and encoder angle.

    Builds E u* and A* of Eq. 4 in Rust (one fourth-order filter E_f = 1/(s/cutoff + 1)^4
    for every column, exactly discretised), drops samples affected by rest, and runs
    Potter's square-root RLS; the final value is the estimate (paper Sec. 3.3.1).

    Parameters
    ----------
    u : array_like
        Motor voltage per sample, V (held over each sample period).
    q : array_like
        Link angle per sample, rad (from the encoder; zero = hanging down).
    dt : float
        Sample period, s.
    E : float
        Voltage-to-torque gain K_t N / R, N m/V (known from the motor data).
    delta : float
        Insensitive band of sω (Eq. 6), rad/s.
    cutoff : float
        Cut-off of E_f, rad/s.
    fs_max : float, optional
        Static-friction bound, N m; estimated from the rest samples if None.
    lookahead : int
        Half-width of the centred velocity difference used by sω, samples.
    min_rest : int
        Runs of sω = 0 at least this long count as rest, samples.
    rest_tolerance : float
        Samples whose filtered rest indicator exceeds this are excluded.
    forgetting, p0 : float
        RLS forgetting factor (0, 1] and initial covariance scale.

    Returns
    -------
    LinkParameters

    Examples
    --------
    >>> import extender
    >>> t, u = chirp(30.0, amplitude=0.22, offset=0.08)
    >>> sim = extender.simulate_link(u, 1e-3, 2.5, 12.0, 20.0, 6.0, 80.0, fs_max=7.5, q0=0.33)
    >>> p = identify(u, sim["q"], 1e-3, E=80.0)
    >>> abs(p.J / 2.5 - 1) < 0.02 and abs(p.C / 6.0 - 1) < 0.05
    True
    """
    u, q = _record(u, q)
    dt, E = _positive("dt", dt), _positive("E", E)
    reg = _core.link_regressors(
        u,
        q,
        dt,
        E,
        cutoff=cutoff,
        delta=delta,
        lookahead=lookahead,
        min_rest=min_rest,
        rest_tolerance=rest_tolerance,
    )
    use = reg["usable"]
    n_used = int(use.sum())
    if n_used < 4:
        raise ValueError(
            f"usable samples is {n_used}; expected at least 4 (the link must move: "
            "check the excitation, delta and the record length)"
        )
    A, y = reg["A"][use], reg["eu"][use]
    rls = _core.PotterRls(4, forgetting=forgetting, p0=p0)
    theta = rls.fit(A, y)
    resid = y - A @ theta
    sigma2 = float(np.mean(resid**2))
    J, D, Mg, C = (float(v) for v in theta)
    if fs_max is None:
        # Held by static friction: the encoder has not moved for min_rest samples
        # either side (a link still moving would need |q̈| < 2 res / t² there, so
        # J q̈ is negligible and E u - Mg sin q is the static friction, Eq. 2).
        still = reg["rest"] & (reg["v"] == 0.0)
        w = max(int(min_rest), 1)
        held = np.zeros(len(u), dtype=bool)
        if len(u) > 2 * w:
            cs = np.r_[0, np.cumsum(still)]
            held[w : len(u) - w] = cs[2 * w + 1 :] - cs[: len(u) - 2 * w] == 2 * w + 1
        fs = np.abs(E * u[held] - Mg * np.sin(q[held]))
        fs_max = float(fs.max()) if fs.size else 0.0
    return LinkParameters(
        J=J,
        D=D,
        Mg=Mg,
        C=C,
        E=E,
        fs_max=float(fs_max),
        covariance=rls.covariance * sigma2,
        residual_rms=math.sqrt(sigma2),
        samples_used=n_used,
    )


#: Moved to :mod:`extender.paper.ident` (the paper's Table 1 and spring experiment).
_MOVED = {"PAPER_TABLE1", "DEFAULT_CHIRP", "Table1", "reproduce_table1", "spring_experiment"}


def __getattr__(name: str) -> object:
    """The paper's names, at their old path for one release (with a DeprecationWarning)."""
    if name in _MOVED:
        from ._moved import moved_attribute

        return moved_attribute(__name__, name, "extender.paper.ident")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
