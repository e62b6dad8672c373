"""The three-joint arm's experiments (the paper's Sec. 5 in Cartesian space): the Rust
loop ``extender-rt run --plant arm:MODEL.json`` run in free space, against a spring and
against a slack wire at the tool, each along two directions, and the estimated against
the true environment force, per joint and in Cartesian space, with its error.

The loop runs in the compiled ``extender._core`` (``python -m extender._rt``: the same
Rust code as ``target/release/extender-rt``) in a subprocess, so a run is the binary's run,
its JSON summary and its CSV log (per-joint columns, ``arm_loop::log`` in Rust).
The experiments (:data:`EXPERIMENTS`) use the environment the design verified (the model
file's ``environment``: the stiffness disk's centre k_0 along the normal n;
examples/arm3.toml: 12.5 kN/m along (1, 0)) along n and along the tangent t = (−n_z, n_x);
the person pushes 20 N (the design's intention scale on x and z) as a sine at 1 rad/s
along the same direction:

- ``free_n``, ``free_t``: no environment; the arm follows the person, whose 200 N/m
  holds the handle 10 cm from the start at the push's peak (the estimate's error is in N:
  the true force is 0);
- ``spring_n``, ``spring_t``: a spring of k_0 at the tool's start;
- ``wire_n``, ``wire_t``: a wire of k_0 with 5 mm of slack: the arm moves 5 mm freely,
  meets it moving, and moves freely (away from it) on the sine's other half.

Along t the contact is not the design's (its k_e disk acts along n only): those runs are
the controller outside what μ verified. Each run also says how far the tool and the joints
went (the joints' closest approach to their URDF limits) and, with the model file's
schedule, for what fraction of the run the arm was outside the nominal pose's cell (the
runtime holds the nominal pose's controller throughout).

The error figure of a signal is RMS(estimate − true) / max |true| over the run (%).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from . import fileio

__all__ = ["EXPERIMENTS", "ArmRun", "arm_experiments", "run_arm"]

Array = npt.NDArray[np.float64]

#: The experiments: name → (``--env``, ``--human``, ``--push``), the environment's and the
#: push's ``{k}`` (N/m), ``{nx}``, ``{nz}`` (the normal) and ``{tx}``, ``{tz}`` (the
#: tangent) filled in with the design's (:func:`_environment`); the wire's slack in m.
EXPERIMENTS: dict[str, tuple[str, str, str]] = {
    "free_n": ("free", "sine:20:1", "{nx}:{nz}"),
    "free_t": ("free", "sine:20:1", "{tx}:{tz}"),
    "spring_n": ("spring:{k}:{nx}:{nz}", "sine:20:1", "{nx}:{nz}"),
    "spring_t": ("spring:{k}:{tx}:{tz}", "sine:20:1", "{tx}:{tz}"),
    "wire_n": ("wire:{k}:{nx}:{nz}:0.005", "sine:20:1", "{nx}:{nz}"),
    "wire_t": ("wire:{k}:{tx}:{tz}:0.005", "sine:20:1", "{tx}:{tz}"),
}


def _environment(path: Path, doc: dict[str, Any]) -> dict[str, str]:
    """The model file's ``environment`` (stiffness N/m, unit normal) as EXPERIMENTS' fields."""
    env = doc.get("environment")
    try:
        k = float(env["stiffness"])  # type: ignore[index]
        nx, nz = (float(v) for v in env["normal"])  # type: ignore[index]
    except (TypeError, KeyError, ValueError) as e:
        raise ValueError(
            f'{path}: "environment" is {env!r}; expected {{"stiffness": N/m, "normal": '
            "[nx, nz]}} (extender design-arm writes it)"
        ) from e
    if not (np.isfinite(k) and k >= 0.0 and np.isfinite(nx) and np.isfinite(nz) and (nx or nz)):
        raise ValueError(
            f'{path}: "environment" is {env!r}; expected a stiffness >= 0 N/m and a '
            "non-zero finite normal"
        )
    return {"k": repr(k), "nx": repr(nx), "nz": repr(nz), "tx": repr(-nz + 0.0), "tz": repr(nx)}


@dataclass(frozen=True)
class ArmRun:
    """One run of the arm's loop: the binary's JSON summary and its CSV log.

    Attributes
    ----------
    summary : dict
        ``extender-rt run --json``'s object (``joints``: per-joint figures; ``trip``).
    log : dict of str to ndarray
        The CSV log's columns by name (``q0``, ``tau_e_hat0``, ``fe_x_true``, ...).
    """

    summary: dict[str, Any]
    log: dict[str, Array]

    @property
    def joints(self) -> int:
        """The number of joints."""
        return int(self.summary["plant"]["joints"])


def _check_file(name: str, path: str | PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{name} is {str(p)!r}; expected an existing file")
    return p


def run_arm(
    controller: str | PathLike[str],
    model: str | PathLike[str],
    log: str | PathLike[str],
    *,
    env: str = "spring:4000",
    human: str = "sine:20:1",
    push: str = "1:0",
    duration: float = 10.0,
    alpha: float = 0.1,
    realtime: bool = False,
    schedule: bool = False,
    extra: Sequence[str] = (),
    binary: str | PathLike[str] | None = None,
) -> ArmRun:
    """Run ``extender-rt run --plant arm:MODEL`` and read its summary and log.

    Parameters
    ----------
    controller : path
        A controller file with one input and one output per joint (N m).
    model : path
        An arm model file (``extender design-arm``'s ``arm_model.json``).
    log : path
        Where the CSV log is written.
    env, human, push : str
        ``--env`` (``free | spring:K[:NX:NZ] | wire:K:NX:NZ[:SLACK]``, N/m, m),
        ``--human`` (the intention's profile, N, rad/s, s) and ``--push`` (its direction).
    duration : float
        Simulated time, s.
    alpha : float
        The force feedback ratio, in (0, 1].
    realtime : bool
        Run on 1 ms deadlines.
    schedule : bool
        Run the model file's gain-scheduled family (``--schedule``: the controller of
        the pose nearest the measured q, switched with hysteresis) instead of
        ``controller`` (then only checked to exist).
    extra : sequence of str
        More ``extender-rt run`` flags.
    binary : path, optional
        An ``extender-rt`` executable (e.g. ``target/release/extender-rt``); default: the
        one compiled into this package (``python -m extender._rt``).

    Returns
    -------
    ArmRun

    Raises
    ------
    ValueError
        A missing file, a bad duration, or the binary's refusal (its message).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from extender import export_controller
    >>> from extender.arm_experiments import run_arm
    >>> import control as ct, numpy as np
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> K = ct.ss([], [], [], np.zeros((3, 3)))
    >>> _ = export_controller(K, d / "K.json", dt=1e-3)
    >>> model = d / "arm.json"
    >>> _ = model.write_text(json.dumps({"format": "extender-arm", "version": 1,
    ...     "urdf": pathlib.Path("examples/arm3.urdf").read_text(),
    ...     "gravity": [0, 0, -9.81], "q0": [0.3, -0.6, 0.3]}))
    >>> r = run_arm(d / "K.json", model, d / "log.csv", duration=0.1)
    >>> r.joints, r.summary["samples"], len(r.log["q0"])
    (3, 100, 100)
    """
    c, m = _check_file("controller", controller), _check_file("model", model)
    if not (np.isfinite(duration) and 0.0 < duration <= 86_400.0):
        raise ValueError(f"duration is {duration!r}; expected a duration in (0, 86400] s")
    exe = [sys.executable, "-m", "extender._rt"] if binary is None else [str(binary)]
    argv = [
        *exe, "run", *(["--schedule"] if schedule else ["--controller", str(c)]),
        "--plant", f"arm:{m}", "--env", env, "--human", human, "--push", push,
        "--alpha", repr(float(alpha)), "--duration", repr(float(duration)),
        "--log", str(log), "--json", *(["--realtime"] if realtime else []), *extra,
    ]  # fmt: skip
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise ValueError(proc.stderr.strip() or f"extender-rt exited {proc.returncode}")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    data = np.genfromtxt(log, delimiter=",", names=True, dtype=float)
    names = data.dtype.names or ()
    cols = {str(n): np.atleast_1d(np.asarray(data[n], dtype=float)) for n in names}
    return ArmRun(summary=summary, log=cols)


def _error_pct(est: Array, true: Array) -> float:
    """RMS(est − true) / max |true|, % (nan when the true signal is all zero)."""
    scale = float(np.max(np.abs(true)))
    rms = float(np.sqrt(np.mean((est - true) ** 2)))
    return 100.0 * rms / scale if scale > 0.0 else float("nan")


def _errors(run: ArmRun) -> dict[str, float]:
    lg = run.log
    out = {
        f"joint{i}": _error_pct(lg[f"tau_e_hat{i}"], lg[f"tau_e_true{i}"])
        for i in range(run.joints)
    }
    for ax in ("x", "z"):
        out[f"cartesian_{ax}"] = _error_pct(lg[f"fe_{ax}_hat"], lg[f"fe_{ax}_true"])
    # the error vector's RMS length over the largest true force, in the x-z plane
    err = np.hypot(lg["fe_x_hat"] - lg["fe_x_true"], lg["fe_z_hat"] - lg["fe_z_true"])
    scale = float(np.max(np.hypot(lg["fe_x_true"], lg["fe_z_true"])))
    out["cartesian_norm"] = 100.0 * float(np.sqrt(np.mean(err**2))) / scale if scale else np.nan
    # absolute: what a run without a true force (free space) can only say
    out["cartesian_rms_N"] = float(np.sqrt(np.mean(err**2)))
    out["cartesian_true_max_N"] = scale
    return out


#: The runtime's switching margin, rad: a controller is kept until another pose is nearer
#: by this much (the schedule's hysteresis; extender.arm.schedule verifies the cells so).
HYSTERESIS = 0.02


def _urdf_limits(urdf: str) -> list[tuple[float, float]]:
    """The movable joints' ``<limit lower upper>`` (rad), in the file's order."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf)
    out = []
    for j in root.iter("joint"):
        lim = j.find("limit")
        if j.get("type") in ("revolute", "prismatic") and lim is not None:
            out.append((float(lim.get("lower", "nan")), float(lim.get("upper", "nan"))))
    return out


def _motion(run: ArmRun, doc: dict[str, Any]) -> dict[str, Any]:
    """How far the run went: the tool's excursion (m), the joints' closest approach to
    their limits (rad) and, with a schedule, the time outside the nominal pose's cell."""
    lg, n = run.log, run.joints
    q = np.column_stack([lg[f"q{i}"] for i in range(n)])
    out: dict[str, Any] = {
        "tool_dx_max_m": float(np.max(np.abs(lg["x_true"] - lg["x_true"][0]))),
        "tool_dz_max_m": float(np.max(np.abs(lg["z_true"] - lg["z_true"][0]))),
    }
    limits = _urdf_limits(str(doc.get("urdf", "<robot/>")))
    if len(limits) == n:
        lo, hi = np.array(limits).T
        out["joint_limit_margin_rad"] = float(np.min(np.minimum(q - lo, hi - q)))
    poses = np.asarray((doc.get("schedule") or {}).get("poses") or [], float)
    if poses.ndim == 2 and poses.shape[1] == n and len(poses):
        d = np.linalg.norm(q[:, None, :] - poses[None, :, :], axis=2)
        out["outside_cell0_fraction"] = float(np.mean(d[:, 0] > d.min(axis=1) + HYSTERESIS))
        out["cells_visited"] = sorted({int(k) for k in np.argmin(d, axis=1)})
        out["cell0_distance_max_rad"] = float(np.max(d[:, 0]))
    return out


def _plot(run: ArmRun, name: str, names: Sequence[str], path: Path) -> None:
    """Per joint and per Cartesian axis: estimated vs true, and the error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lg, n = run.log, run.joints
    t = lg["t"]
    fig, axes = plt.subplots(2, n + 2, figsize=(4 * (n + 2), 6), sharex=True)
    series = [(f"tau_e_hat{i}", f"tau_e_true{i}", f"{names[i]} τ_e, N m") for i in range(n)]
    series += [
        ("fe_x_hat", "fe_x_true", "tool f_e,x, N"),
        ("fe_z_hat", "fe_z_true", "tool f_e,z, N"),
    ]
    for k, (est, true, label) in enumerate(series):
        top, bottom = axes[0, k], axes[1, k]
        top.plot(t, lg[true], label="true", lw=1.2)
        top.plot(t, lg[est], "--", label="estimated", lw=1.0)
        top.set_title(label)
        bottom.plot(t, lg[est] - lg[true], color="C3", lw=1.0)
        pct = _error_pct(lg[est], lg[true])
        rms = float(np.sqrt(np.mean((lg[est] - lg[true]) ** 2)))
        # without a true force (free space) only the absolute error says something
        bottom.set_title(f"error ({pct:.1f} % of max)" if pct == pct else f"error (RMS {rms:.3g})")
        bottom.set_xlabel("t, s")
    axes[0, 0].legend()
    dx = float(np.max(np.abs(lg["x_true"] - lg["x_true"][0])))
    dz = float(np.max(np.abs(lg["z_true"] - lg["z_true"][0])))
    fig.suptitle(
        f"arm3 {name}: the environment's force, estimated vs true (the tool moved up to "
        f"{100 * dx:.1f} cm in x, {100 * dz:.1f} cm in z)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def arm_experiments(
    design: str | PathLike[str],
    out: str | PathLike[str],
    *,
    duration: float = 10.0,
    binary: str | PathLike[str] | None = None,
    only: Sequence[str] | None = None,
) -> dict[str, dict[str, Any]]:
    """Run :data:`EXPERIMENTS` (or those named in ``only``) with a design's controller
    and model file; figures and a summary into ``out``.

    Parameters
    ----------
    design : path
        A directory with ``controller_reduced.json`` and ``arm_model.json``
        (``extender design-arm --out DIR``); when the model file has a ``schedule`` (the
        design's one controller per pose), the runs use it (:func:`run_arm`'s ``schedule``).
    out : path
        Output directory: ``arm_<name>.png``, ``arm_<name>.csv`` per experiment and
        ``arm_experiments.json`` (the errors, the motion and each run's summary).
    duration : float
        Simulated seconds per experiment.
    binary : path, optional
        The ``extender-rt`` executable (:func:`run_arm`'s).
    only : sequence of str, optional
        Names of :data:`EXPERIMENTS` to run (default: all).

    Returns
    -------
    dict
        Per experiment: ``env`` and ``push`` (the flags run), ``errors`` (per joint
        ``joint<i>`` and ``cartesian_x``, ``cartesian_z``, ``cartesian_norm``: RMS error /
        max |true|, %, nan without a true force; ``cartesian_rms_N``: the error vector's
        RMS, N), ``motion`` (the tool's excursion ``tool_dx_max_m``, ``tool_dz_max_m``, the
        joints' ``joint_limit_margin_rad`` and, with the model file's schedule,
        ``outside_cell0_fraction``, ``cells_visited``) and ``summary``.

    Examples
    --------
    >>> import tempfile, pathlib, json
    >>> import control as ct, numpy as np
    >>> from extender import export_controller
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = export_controller(ct.ss([], [], [], np.zeros((3, 3))), d / "controller_reduced.json",
    ...                       dt=1e-3)
    >>> _ = (d / "arm_model.json").write_text(json.dumps({"format": "extender-arm",
    ...     "version": 1, "urdf": pathlib.Path("examples/arm3.urdf").read_text(),
    ...     "gravity": [0, 0, -9.81], "q0": [0.3, -0.6, 0.3], "alpha": 0.1,
    ...     "environment": {"stiffness": 12500.0, "normal": [1.0, 0.0]}}))
    >>> res = arm_experiments(d, d / "out", duration=0.2, only=["free_t", "wire_t"])
    >>> sorted(res), sorted(p.name for p in (d / "out").glob("*.png"))
    (['free_t', 'wire_t'], ['arm_free_t.png', 'arm_wire_t.png'])
    >>> res["free_t"]["env"], res["wire_t"]["env"], res["wire_t"]["push"]
    ('free', 'wire:12500.0:0.0:1.0:0.005', '0.0:1.0')
    """
    names_run = list(EXPERIMENTS) if only is None else list(only)
    unknown = [n for n in names_run if n not in EXPERIMENTS]
    if unknown or not names_run:
        raise ValueError(f"only is {only!r}; expected names of {sorted(EXPERIMENTS)}")
    d, o = Path(design), Path(out)
    ctrl, model = d / "controller_reduced.json", d / "arm_model.json"
    doc = json.loads(_check_file("design's arm_model.json", model).read_text())
    alpha = float(doc.get("alpha", 0.1))
    fields = _environment(model, doc)
    names = doc.get("joint_names") or []
    o.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}
    for name in names_run:
        env, human, push = EXPERIMENTS[name]
        env, push = env.format(**fields), push.format(**fields)
        run = run_arm(
            ctrl, model, o / f"arm_{name}.csv", env=env, human=human, push=push,
            duration=duration, alpha=alpha, binary=binary, schedule="schedule" in doc,
        )  # fmt: skip
        labels = names if len(names) == run.joints else [f"joint {i}" for i in range(run.joints)]
        _plot(run, name, labels, o / f"arm_{name}.png")
        results[name] = {
            "env": env, "push": push, "errors": _errors(run), "motion": _motion(run, doc),
            "summary": run.summary,
        }  # fmt: skip
    fileio.atomic_write_text(o / "arm_experiments.json", fileio.strict_json(results) + "\n")
    return results
