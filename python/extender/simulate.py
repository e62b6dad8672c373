"""Closed-loop simulation at full speed, through the Rust runtime.

:func:`simulate` runs exactly the per-sample pipeline of the ``extender-rt`` binary
(read -> estimate -> control -> safety -> write) against the Rust extender
simulator (link of Eq. 2, human arm of Eq. 1, environment, force sensor, encoder),
without the real-time clock. Use it for tests, figures and robustness sweeps.

With ``plant=G`` it runs the controller against the user's own discrete LTI plant
instead (a plant file, ``docs/plant-format.md``): the loop of ``extender-rt run
--plant lti:G.json``, wired by channel name, with the same safety layer
(:class:`LtiSimResult`).

Conventions (SI at the grip, lever arm 1): positions m (= rad), forces N,
voltages V. ``f_e > 0`` resists positive motion; ``f_h > 0`` pushes forward.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _core
from .compat import check_extender_controller
from .fileio import refuse_unknown

__all__ = [
    "FAULT_CODES",
    "LtiSimResult",
    "SimResult",
    "demo_controller",
    "env_spec",
    "human_spec",
    "simulate",
]

#: Per-sample fault codes in :attr:`SimResult.faults` (0 = none).
FAULT_CODES: dict[str, int] = dict(_core.fault_codes())

#: The identified link of the paper's Table 1: (J, D, Mg, C, E, F_s^max).
TABLE1_LINK = (4.48, 23.2, 35.01, 14.54, 118.0, 1.2 * 14.54)

Array = npt.NDArray[np.float64]

#: Largest per-sample record a run may allocate, bytes (2 GiB): samples × logged
#: channels × 8. ``duration=1e7`` asked the runtime for 74.5 GiB and died in a
#: MemoryError (or the OOM killer) after the allocation started; refused up front.
MAX_LOG_BYTES = 2 * 1024**3

#: Float64 columns of the extender loop's record (t, q, f_h_meas, f_h_filt, f_ex_hat,
#: f_e_hat, y, u_cmd, u, q_true, qd_true, f_h, f_e, u_n, u_motor, and the fault and
#: fresh flags counted as one column each, rounding up).
_EXTENDER_COLUMNS = 17


@dataclass(frozen=True)
class SimResult:
    """One closed-loop run, one entry per 1 ms sample.

    Attributes
    ----------
    t : ndarray
        Time, s.
    f_h : ndarray
        True human force on the grip, N.
    f_e : ndarray
        True environment force, N.
    f_e_hat : ndarray
        Environment-force estimate F̂_ex + Ef f_h used by the controller, N.
    u : ndarray
        Voltage written after the safety layer, V.
    q : ndarray
        True grip position, m.
    faults : ndarray
        Latched-fault code per sample (0 = none; see :data:`FAULT_CODES`).
    q_meas, f_h_meas, f_h_filt, f_ex_hat, y, u_cmd, u_n, qd : ndarray
        Encoder angle (rad), raw sensor force (N), Fs-filtered force (N),
        external-force estimate (N), controller input (N), controller command (V),
        intentional force (N), true velocity (m/s).
    fresh : ndarray of bool
        Whether a new sensor frame arrived in that sample.
    events : dict
        Safety counters over the run (saturated, slew_limited, stale, ...).
    latched : str or None
        Name of the first latched fault, and ``latched_at`` its sample index.
    """

    t: Array
    f_h: Array
    f_e: Array
    f_e_hat: Array
    u: Array
    q: Array
    faults: npt.NDArray[np.uint8]
    q_meas: Array
    f_h_meas: Array
    f_h_filt: Array
    f_ex_hat: Array
    y: Array
    u_cmd: Array
    u_n: Array
    qd: Array
    fresh: npt.NDArray[np.bool_]
    events: dict[str, int] = field(default_factory=dict)
    latched: str | None = None
    latched_at: int | None = None
    wall_s: float = 0.0


@dataclass(frozen=True)
class LtiSimResult:
    """A controller run against an LTI plant (``simulate(ctrl, plant=G)``), per sample.

    Attributes
    ----------
    t : ndarray (N,)
        Time k·dt, s.
    y : ndarray (N, p)
        Plant outputs y[k] (every output, in the plant file's order and units).
    u : ndarray (N, m)
        Plant inputs u[k] as applied: the controller's outputs after the safety layer,
        and the exogenous signals.
    u_cmd : ndarray (N, mc)
        The controller's outputs after its file's limits, before the safety layer (0 once
        a fault latched; NaN in a sample where the controller faulted).
    faults : ndarray of uint8 (N,)
        Latched-fault code per sample (0 = none; see :data:`FAULT_CODES`).
    output_names, input_names, command_names : tuple of str
        Column names of ``y``, ``u`` and ``u_cmd``.
    output_units, input_units : tuple of str
        Units of the plant's outputs and inputs.
    events : dict
        Safety counters over the run (saturated, slew_limited, ...).
    latched : str or None
        Name of the first latched fault, and ``latched_at`` its sample index.
    compute_us : dict
        Per-sample compute time (µs): ``p50``, ``p99``, ``max``, ``mean``.
    wall_s : float
        Wall-clock duration of the run, s.
    """

    t: Array
    y: Array
    u: Array
    u_cmd: Array
    faults: npt.NDArray[np.uint8]
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]
    command_names: tuple[str, ...]
    output_units: tuple[str, ...]
    input_units: tuple[str, ...]
    events: dict[str, int] = field(default_factory=dict)
    latched: str | None = None
    latched_at: int | None = None
    compute_us: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0

    def output(self, name: str) -> Array:
        """The plant output ``name`` over time (its unit: ``output_units``)."""
        return self.y[:, _index(self.output_names, name, "output")]

    def input(self, name: str) -> Array:
        """The plant input ``name`` over time, as applied."""
        return self.u[:, _index(self.input_names, name, "input")]


def _samples(duration: Any, dt: float, columns: int) -> int:
    """Samples of a run of ``duration`` s at period ``dt`` s, checked against
    :data:`MAX_LOG_BYTES` for a record of ``columns`` float64 columns.

    Raises
    ------
    ValueError
        ``duration`` is a bool (``True`` is an int: it would silently mean 1 s), not a
        finite number > 0, or the record would exceed :data:`MAX_LOG_BYTES`; the message
        names the value and the size.
    """
    if isinstance(duration, bool | np.bool_):
        raise ValueError(f"duration is {duration!r} (a bool); expected a finite time > 0 s")
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration is {duration!r}; expected a finite time > 0 s")
    samples = max(1, int(round(duration / dt)))
    size = samples * columns * 8
    if size > MAX_LOG_BYTES:
        raise ValueError(
            f"duration is {duration!r} s: {samples} samples x {columns} channels x 8 bytes "
            f"= {size / 1024**3:.1f} GiB of record; expected at most "
            f"{MAX_LOG_BYTES / 1024**3:.0f} GiB (MAX_LOG_BYTES): simulate a shorter run"
        )
    return samples


def _nan_where_not_finite(a: Array) -> Array:
    """``a`` with ±inf as NaN: a value that overflowed is not a measurement (the trip
    that follows it says what happened)."""
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(a), a, np.nan) if not np.all(np.isfinite(a)) else a


def _index(names: tuple[str, ...], name: str, what: str) -> int:
    if name not in names:
        raise KeyError(f"{name!r} is not a plant {what}; the plant's {what}s are {list(names)}")
    return names.index(name)


def _plant(plant: Any, ctrl: _core.Controller, tmp: str) -> _core.LtiPlant:
    """``plant`` as a loaded plant file at the controller's period."""
    from .export import export_plant, load_plant

    if isinstance(plant, _core.LtiPlant):
        return plant
    if isinstance(plant, str | os.PathLike):
        return load_plant(plant)
    # A python-control system carries names but no units: the controller's units are
    # taken for the channels it shares with the plant (export_plant with explicit units
    # has them checked instead).
    from .robust import systems

    G = systems.as_system(plant, "plant", allow_frd=False)
    units = {n: u for n, u in ctrl.input_channels}
    units.update({n: u for n, u, _, _ in ctrl.output_channels})
    ins = [(str(n), units.get(str(n), "")) for n in G.input_labels]
    outs = [(str(n), units.get(str(n), "")) for n in G.output_labels]
    return export_plant(
        G, os.path.join(tmp, "plant.json"), dt=ctrl.dt, name="plant", inputs=ins, outputs=outs
    )


def _signal(name: str, value: Any, t: Array) -> str | list[float]:
    """An exogenous input as the runtime takes it: a spec string, or one value per sample."""
    if isinstance(value, str):
        return value
    if callable(value):
        return [float(value(float(tk))) for tk in t]
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return [float(arr)] * t.size
    if arr.ndim != 1 or arr.size != t.size:
        raise ValueError(
            f"inputs[{name!r}] has shape {arr.shape}; expected ({t.size},): one value per "
            "sample, a constant, a spec string such as 'step:0.01', or a callable of t (s)"
        )
    return [float(v) for v in arr]


#: Tunables of the runtime's safety layer that ``simulate(safety=...)`` accepts.
_SAFETY_KEYS = frozenset(
    {
        "sat_window_s", "sat_fraction", "osc_cutoff_hz", "osc_window_s",
        "osc_rms_fraction", "growth_factor", "growth_samples", "anti_windup",
    }
)  # fmt: skip


def _safety_options(safety: Mapping[str, float | bool] | None) -> dict[str, float | bool]:
    """``safety`` as a dict, refused if it names a key the safety layer does not have."""
    extra = dict(safety or {})
    refuse_unknown("safety", extra, _SAFETY_KEYS)
    return extra


def _simulate_lti(
    ctrl: _core.Controller,
    plant: Any,
    inputs: Mapping[str, Any] | None,
    duration: float,
    u_max: float | None,
    slew: float | None,
    safety: Mapping[str, float | bool] | None,
) -> LtiSimResult:
    import tempfile

    if inputs is not None and not isinstance(inputs, Mapping):
        raise ValueError(
            f"inputs is a {type(inputs).__name__} ({inputs!r:.80}); expected a mapping of "
            "input name -> signal (a spec string, a constant, one value per sample or a "
            "callable of t), e.g. {'r': 'step:0.01'}"
        )
    extra = _safety_options(safety)
    with tempfile.TemporaryDirectory() as tmp:
        g = _plant(plant, ctrl, tmp)
    # t, outputs, inputs, commands and the fault code: one float64 column each
    columns = 2 + g.outputs + g.inputs + len(ctrl.output_channels)
    samples = _samples(duration, ctrl.dt, columns)
    t = np.arange(samples, dtype=np.float64) * ctrl.dt
    sig = [(str(k), _signal(str(k), v, t)) for k, v in (inputs or {}).items()]
    out = _core.simulate_lti(
        ctrl, g, samples=samples, inputs=sig, u_max=u_max, slew=slew,
        **extra,  # type: ignore[arg-type]  # keys checked above
    )  # fmt: skip
    # The runtime logs a plant output that overflowed as ±inf (and trips sensor_invalid):
    # reported as NaN, so no consumer mistakes it for a value.
    return LtiSimResult(
        t=out["t"], y=_nan_where_not_finite(out["y"]), u=_nan_where_not_finite(out["u"]),
        u_cmd=out["u_cmd"], faults=out["fault"],
        output_names=tuple(n for n, _ in g.output_channels),
        input_names=tuple(n for n, _ in g.input_channels),
        command_names=tuple(c[0] for c in ctrl.output_channels),
        output_units=tuple(u for _, u in g.output_channels),
        input_units=tuple(u for _, u in g.input_channels),
        events=dict(out["faults"]), latched=out["latched"], latched_at=out["latched_at"],
        compute_us=dict(out["compute_us"]), wall_s=out["wall_s"],
    )  # fmt: skip


def env_spec(env: str | Mapping[str, Any] | None) -> str:
    """Normalise an environment to the runtime's text form.

    Parameters
    ----------
    env : str or mapping or None
        ``"free"``, ``"spring:K[:C[:X0]]"``, ``"wire:K[:X0[:C]]"``, ``"contact:K:X0[:C]"``
        (K N/m, C N s/m, X0 m), or a mapping ``{"kind": "spring", "k": 4000, "c": 0,
        "x0": 0}``; None is free space.

    Examples
    --------
    >>> env_spec({"kind": "contact", "k": 1e4, "x0": 0.01})
    'contact:10000.0:0.01:0.0'
    """
    if env is None:
        return "free"
    if isinstance(env, str):
        return env
    if not isinstance(env, Mapping) or "kind" not in env:
        raise ValueError(f"env is {env!r}; expected a spec string or a mapping with 'kind'")
    kind = env["kind"]
    k, c, x0 = float(env.get("k", 0.0)), float(env.get("c", 0.0)), float(env.get("x0", 0.0))
    if kind == "free":
        return "free"
    if kind == "spring":
        return f"spring:{k!r}:{c!r}:{x0!r}"
    if kind in ("wire", "contact"):
        return f"{kind}:{k!r}:{x0!r}:{c!r}"
    raise ValueError(f"env['kind'] is {kind!r}; expected 'free', 'spring', 'wire' or 'contact'")


def human_spec(
    human: str | tuple[npt.ArrayLike, npt.ArrayLike] | None,
) -> tuple[str, tuple[list[float], list[float]] | None]:
    """Normalise a human intention u_n(t) to (spec, table).

    Parameters
    ----------
    human : str or (t, u_n) or None
        ``"zero"``, ``"sine:AMP:OMEGA"`` (N, rad/s), ``"step:AMP[:T0]"``,
        ``"reach:AMP:DURATION[:T0]"`` (minimum-jerk, N and s), or a table of times (s)
        and forces (N), linearly interpolated; None is no intention.

    Examples
    --------
    >>> human_spec(([0.0, 1.0], [0.0, 5.0]))
    ('zero', ([0.0, 1.0], [0.0, 5.0]))
    """
    if human is None:
        return "zero", None
    if isinstance(human, str):
        return human, None
    if isinstance(human, tuple) and len(human) == 2:
        t = [float(v) for v in np.asarray(human[0], dtype=float).ravel()]
        u = [float(v) for v in np.asarray(human[1], dtype=float).ravel()]
        return "zero", (t, u)
    raise ValueError(f"human is {human!r}; expected a spec string or a (t, u_n) pair")


def _controller(controller: Any) -> _core.Controller:
    if isinstance(controller, _core.Controller):
        return controller
    if isinstance(controller, str | os.PathLike):
        return _core.Controller.from_file(os.fspath(controller))
    raise TypeError(
        f"controller is {type(controller).__name__}; expected an extender.Controller "
        "or a controller-file path"
    )


def _number(name: str, v: object, expected: str) -> float:
    """``v`` as a float, refused when it is a bool (``True`` is an int: it would silently
    mean 1) or not a real number; the message names the argument."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise ValueError(f"{name} is {v!r}; expected {expected}")
    return float(v)


def simulate(
    controller: Any,
    *,
    plant: Any = None,
    inputs: Mapping[str, Any] | None = None,
    env: str | Mapping[str, Any] | None = "spring:4000",
    alpha: float = 0.1,
    human: str | tuple[npt.ArrayLike, npt.ArrayLike] | None = "sine:20:6",
    duration: float = 10.0,
    seed: int = 1,
    noise_std: float = 0.2,
    human_params: tuple[float, float, float] = (2.5, 50.0, 60.0),
    link: Sequence[float] = TABLE1_LINK,
    estimator_link: Sequence[float] | None = None,
    friction: bool = True,
    gravity: bool = True,
    counts_per_rev: int = 400_000,
    substeps: int = 4,
    u_sat: float = 10.0,
    sensor_cutoff: float | None = None,
    q0: float = 0.0,
    u_max: float | None = None,
    slew: float | None = None,
    force_trip: float = 800.0,
    watchdog_samples: int = 20,
    inject: Mapping[str, Any] | None = None,
    dead_zone: str = "paper",
    safety: Mapping[str, float | bool] | None = None,
) -> Any:
    """Run the extender closed loop (or your own LTI plant) at full speed through Rust.

    Parameters
    ----------
    controller : extender.Controller or path-like
        A discrete controller (period 1 ms) from measurement y (N) to voltage u (V);
        1 input (``y = Fs f_h − α f̂_e``) or 2 (``[Fs f_h, f̂_e]``). With ``plant``: any
        controller file whose channels the plant has (below).
    plant : LtiPlant, path-like, StateSpace, TransferFunction or (A, B, C, D), optional
        Run against this discrete LTI plant instead of the extender: a plant file
        (:func:`extender.export_plant`), or a python-control system exported on the
        fly at the controller's dt (ZOH if continuous; a discrete one must have that
        dt). Channels are wired by name (``docs/plant-format.md``): the plant inputs
        named like the controller's outputs are driven by it, the others by ``inputs``
        (default 0); the outputs named like the controller's inputs feed it. Names,
        units (a python-control system has none: the controller's are taken) and dt
        must agree, else :class:`extender.LoopMismatchError` names both sides. Only
        ``inputs``, ``duration``, ``u_max``, ``slew`` and ``safety`` apply then; the
        extender's settings (env, alpha, human, link, estimator, ...) are ignored.
        Returns an :class:`LtiSimResult`.
    inputs : mapping of str to spec, number, array or callable, optional
        With ``plant``: the exogenous plant inputs by name, each a spec string
        (``"zero"``, ``"const:V"``, ``"step:AMP[:T0]"``, ``"sine:AMP:OMEGA"``, as
        ``extender-rt --input``), a constant, one value per sample, or a callable of
        t (s); in the input's unit.
    env : str or mapping or None
        Environment (see :func:`env_spec`); stiffness N/m, damping N s/m, offset m.
    alpha : float
        Force feedback ratio α (dimensionless), in (0, 1]: the human feels α times
        the environment force (the same rule as ``extender-rt --alpha`` and the
        design config).
    human : str or (t, u_n) or None
        The human's intentional force u_n(t), N (see :func:`human_spec`).
    duration : float
        Simulated time, s.
    seed : int
        Seed of the force-sensor noise.
    noise_std : float
        Force-sensor noise standard deviation, N.
    human_params : (Hm, Hd, Hk)
        Arm of Eq. 1: kg, N s/m, N/m; within 20 %, 30 %, 30 % of (2.5, 50, 60).
    link : (J, D, Mg, C, E, F_s^max)
        The simulated link (Eq. 2; N m s²/rad, N m s/rad, N m, N m, N m/V, N m).
    estimator_link : same as ``link``, optional
        The link the estimator assumes (default: ``link``, a perfect identification).
    friction, gravity : bool
        Keep Coulomb/static friction (C, F_s^max) and gravity (Mg) in the plant.
    counts_per_rev : int
        Encoder counts per link revolution (0: no quantisation).
    substeps : int
        RK4 substeps per sample.
    u_sat : float
        Amplifier saturation, V (``math.inf``: none).
    sensor_cutoff : float, optional
        Analog bandwidth of the force sensor, rad/s (default: ideal sensor).
    q0 : float
        Initial position, m.
    u_max, slew, force_trip, watchdog_samples
        Safety layer: voltage limit (V, default 10), slew limit (V/s, default 20000),
        over-force trip (N), and samples without a frame before the watchdog trips.
        With ``plant``: ``u_max`` bounds every controller output in its own unit
        (default: each output's limits from the controller file) and ``slew`` is off
        unless given (per second, in the output's unit).
    inject : mapping, optional
        Faults to inject: ``nan_at`` (sample), ``silence_from`` (sample),
        ``drop_prob``, ``delay`` (samples), ``drop_seed``, ``bias`` (N) from ``bias_from``.
    dead_zone : {"paper", "continuous"}
        The estimator's static-friction dead zone while at rest (Eqs. 7-8):
        ``"paper"`` (default) is Eq. 8 (F_m outside ±F_s^max, 0 inside),
        ``"continuous"`` the smallest force consistent with rest (F_m ∓ F_s^max
        outside), which steps by F_s^max whenever sω toggles in contact.
    safety : mapping, optional
        Thresholds of the loop-behaviour trips (defaults in brackets, as
        ``extender-rt``): ``sat_window_s`` (1 s) and ``sat_fraction`` (0.9) for
        sustained saturation; ``osc_cutoff_hz`` (3 Hz), ``osc_window_s`` (0.5 s) and
        ``osc_rms_fraction`` (0.3 of u_max) for oscillation faster than a human
        moves; ``growth_factor`` (10 × u_max) and ``growth_samples`` (50) for a
        controller whose unclamped command runs away. ``math.inf`` disables the
        fraction/factor checks. ``anti_windup`` (True) conditions the controller's
        state on the applied voltage; False only to show what windup does.

    Returns
    -------
    SimResult, or LtiSimResult with ``plant``

    Raises
    ------
    ValueError
        A controller that does not fit the extender's loop (its dt is not 1 ms, its
        channels are not force in, voltage out), or a bad setting.
    LoopMismatchError
        With ``plant``: names, units or dt of the controller and the plant disagree,
        or the plant has feedthrough from a controller-driven input to an output the
        controller reads (an algebraic loop).

    Examples
    --------
    >>> import control, os, tempfile
    >>> from extender import export_controller
    >>> s = control.tf("s")
    >>> path = os.path.join(tempfile.mkdtemp(), "k.json")
    >>> k = export_controller(0.03 * (s + 5) / s * 100 / (s + 100), path, limits=(-10, 10))
    >>> r = simulate(k, env="spring:4000", alpha=0.1, human="sine:20:6", duration=1.0)
    >>> (r.t.shape, r.latched)
    ((1000,), None)

    Your own plant: x'' = f − 10 x' − 40 x at 1 kHz, its tracking error e = r − x fed
    to a PI controller (closed-loop poles −3.3 ± 10.3j, −3.4), r a 1 cm step:

    >>> G = control.ss([[0, 1], [-40, -10]], [[0, 0], [1, 0]], [[-1, 0], [1, 0]],
    ...                [[0, 1], [0, 0]], inputs=["f", "r"], outputs=["e", "x"])
    >>> pi = export_controller(100 * (s + 4) / s, os.path.join(tempfile.mkdtemp(), "pi.json"),
    ...                        inputs=[("e", "m")], outputs=[("f", "N")], limits=(-20, 20))
    >>> r = simulate(pi, plant=G, inputs={"r": "step:0.01"}, duration=3.0)
    >>> (r.output_names, r.latched, round(float(r.output("x")[-1]), 4))
    (('e', 'x'), None, 0.01)
    """
    ctrl = _controller(controller)
    if plant is not None:
        return _simulate_lti(ctrl, plant, inputs, duration, u_max, slew, safety)
    if inputs is not None:
        raise ValueError(
            "inputs is only for plant=...: the extender's own inputs are env and human"
        )
    u_max = 10.0 if u_max is None else u_max
    slew = 20_000.0 if slew is None else slew
    # the controller must fit this loop (1 kHz; forces in, volts out), as extender-rt asks
    check_extender_controller(ctrl)
    _number("alpha", alpha, "a force feedback ratio 0 < alpha <= 1")
    _core.check_alpha(float(alpha))  # the one α rule (extender-core): 0 < α ≤ 1
    samples = _samples(duration, ctrl.dt, _EXTENDER_COLUMNS)
    if len(link) != 6:
        raise ValueError(f"link has {len(link)} entries; expected (J, D, Mg, C, E, fs_max)")
    lk = [_number(f"link[{i}]", v, "a number (J, D, Mg, C, E, fs_max)") for i, v in enumerate(link)]
    if not friction:
        lk[3] = 0.0
        lk[5] = 0.0
    if not gravity:
        lk[2] = 0.0
    el = [
        _number(f"estimator_link[{i}]", v, "a number (J, D, Mg, C, E, fs_max)")
        for i, v in enumerate(estimator_link if estimator_link is not None else lk)
    ]
    if len(el) != 6:
        raise ValueError(f"estimator_link has {len(el)} entries; expected (J, D, Mg, C, E, fs_max)")
    link6 = (lk[0], lk[1], lk[2], lk[3], lk[4], lk[5])
    est = (el[0], el[1], el[2], el[3], el[4], el[5])
    hm, hd, hk = (
        _number(f"human_params[{i}]", v, "a number (kg, N s/m, N/m)")
        for i, v in enumerate(human_params)
    )
    for name, v in (("noise_std", noise_std), ("u_sat", u_sat), ("seed", seed)):
        _number(name, v, "a number")
    spec, table = human_spec(human)
    inj = dict(inject or {})
    allowed = {"nan_at", "silence_from", "drop_prob", "delay", "drop_seed", "bias", "bias_from"}
    refuse_unknown("inject", inj, allowed)
    extra = _safety_options(safety)
    A, B, C, D = ctrl.discrete
    limits = [(lo, hi) for _, _, lo, hi in ctrl.output_channels]
    out = _core.simulate_closed_loop(
        A, B, C, D, ctrl.dt, limits,
        samples=samples,
        env=env_spec(env), human=spec, human_table=table, alpha=float(alpha),
        seed=int(seed), noise_std=float(noise_std), hm=hm, hd=hd, hk=hk,
        link=link6, est_link=est, counts_per_rev=int(counts_per_rev),
        substeps=int(substeps), u_sat=float(u_sat), sensor_cutoff=sensor_cutoff,
        q0=float(q0), u_max=float(u_max), slew=float(slew), force_trip=float(force_trip),
        watchdog_samples=int(watchdog_samples), dead_zone=str(dead_zone), **inj,
        **extra,  # type: ignore[arg-type]  # keys and values checked above
    )  # fmt: skip
    q_meas, f_h_meas = _refused_frame(out)
    return SimResult(
        t=out["t"], f_h=out["f_h"], f_e=out["f_e"], f_e_hat=out["f_e_hat"], u=out["u"],
        q=out["q_true"], faults=out["fault"], q_meas=q_meas, f_h_meas=f_h_meas,
        f_h_filt=out["f_h_filt"], f_ex_hat=out["f_ex_hat"], y=out["y"], u_cmd=out["u_cmd"],
        u_n=out["u_n"], qd=out["qd_true"], fresh=out["fresh"], events=dict(out["faults"]),
        latched=out["latched"], latched_at=out["latched_at"], wall_s=out["wall_s"],
    )  # fmt: skip


def _refused_frame(out: Mapping[str, Any]) -> tuple[Array, Array]:
    """The measured angle and force (rad, N) with NaN in the sample whose frame tripped
    ``sensor_invalid``.

    Why: the runtime never lets a bad value reach its filters: it trips and keeps the
    last good measurement, and that held value is what its record holds for the sample.
    Reported as is, a NaN (or out-of-range) frame would read as a finite, plausible
    measurement at the very sample of the trip; the frame was refused, so it is NaN here.
    """
    q = np.array(out["q"], dtype=np.float64)
    f_h = np.array(out["f_h_meas"], dtype=np.float64)
    k = out.get("latched_at")
    if out.get("latched") == "sensor_invalid" and k is not None and 0 <= k < q.size:
        q[k] = np.nan
        f_h[k] = np.nan
    return q, f_h


def demo_controller(path: str | os.PathLike[str]) -> _core.Controller:
    """Write a simple stabilising controller for demos and tests (not the μ design).

    K(s) = 0.03 (s + 5)/s · 100/(s + 100) V/N, from y (N) to u (V), limited to ±10 V:
    a PI with roll-off with gain margin ≥ 7 and phase margin ≥ 40° on the extender
    with the human of Eq. 1, for environments up to 12.5 kN/m and α = 0.1.

    Parameters
    ----------
    path : path-like
        Controller file to write (format 1, dt = 1 ms).

    Returns
    -------
    Controller
        The file read back.

    Examples
    --------
    >>> import os, tempfile
    >>> demo_controller(os.path.join(tempfile.mkdtemp(), "pi.json")).order
    2
    """
    import control

    from .export import export_controller

    s = control.tf("s")
    return export_controller(
        0.03 * (s + 5) / s * 100 / (s + 100), path, limits=(-10.0, 10.0), name="demo-pi"
    )
