"""``extender musyn``: μ-synthesis for any uncertain plant file, reduction and export.

The plant is an uncertain-plant file (docs/uncertain-format.md, written by
:meth:`extender.uncertain.UncertainPlant.save`); its last ``--nmeas`` outputs are the
measurements and its last ``--ncon`` inputs the controls. The controller file's channels
are named after them (inputs: the measurement labels, outputs: the control labels, with
the plant file's units), so the runtime wires it to the plant by name.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from . import add_omega_argument, mu_blocks, omega_grid

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "musyn"
HELP = "D-K iteration on your own uncertain plant file, reduction and export"
DESCRIPTION = (
    "mu-synthesis (D-K iteration, extender.robust.musyn) of an uncertain "
    "plant file (docs/uncertain-format.md): the plant's blocks plus a performance "
    "block over the remaining channels; optional balanced reduction; the controller "
    "exported for the 1 kHz runtime with the plant's channel names."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender musyn``."""
    p.add_argument("plant", type=Path, help="uncertain-plant file (UncertainPlant.save)")
    p.add_argument("--nmeas", type=int, required=True, help="measurements: the last N outputs")
    p.add_argument("--ncon", type=int, required=True, help="controls: the last M inputs")
    p.add_argument("--out", type=Path, required=True, help="controller file to write (JSON)")
    p.add_argument("--iterations", type=int, default=4, help="D-K iterations after H-inf (4)")
    p.add_argument("--dscale-order", type=int, default=5, help="max D-scale fit order (5)")
    add_omega_argument(p)
    p.add_argument("--mixed", action="store_true", help="keep real parameters real (D-G-K)")
    p.add_argument(
        "--starts",
        type=float,
        nargs="+",
        metavar="C",
        help="initial D scalings, one D-K chain each (default 1 0.6 1.7; 1 = classic D-K)",
    )
    p.add_argument("--dfit-method", choices=["batch", "trf"], default="batch")
    p.add_argument("--checkpoint", type=Path, help="JSON checkpoint, resumed if it exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    red = p.add_mutually_exclusive_group()
    red.add_argument("--order", type=int, help="reduce the controller to this order (balred)")
    red.add_argument("--tol", type=float, help="reduce: keep Hankel singular values > TOL")
    p.add_argument("--dt", type=float, default=1e-3, help="controller sample period, s (1e-3)")
    p.add_argument("--name", default="musyn-controller", help="controller name in the file")
    p.add_argument(
        "--limits",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="output limits, in the control's unit (the runtime's safety layer needs "
        "them, or its --u-max)",
    )


def _musyn_options(args: argparse.Namespace) -> Any:
    """The :class:`~extender.robust.MusynOptions` the command line sets (the rest default).

    ``--progress``/``--checkpoint`` are not options of the design (they change how a run
    is watched and saved, not what it computes) and are passed to ``musyn`` apart.
    """
    from ..robust import MusynOptions

    opts: dict[str, Any] = {
        "iterations": args.iterations,
        "dscale_order": args.dscale_order,
        "omega": omega_grid(args),
        "mixed": args.mixed,
        "dfit_method": args.dfit_method,
    }
    if args.starts is not None:
        opts["starts"] = tuple(args.starts)
    return MusynOptions(**opts)


def _check_args(args: argparse.Namespace) -> None:
    """Refuse, before any work, what would fail after the synthesis."""
    if args.iterations < 0:
        raise ValueError(f"--iterations is {args.iterations}; expected an integer >= 0")
    if args.dscale_order < 0:
        raise ValueError(f"--dscale-order is {args.dscale_order}; expected an integer >= 0")
    if args.order is not None and args.order < 1:
        raise ValueError(f"--order is {args.order}; expected an integer >= 1")
    if args.tol is not None and not (math.isfinite(args.tol) and args.tol > 0):
        raise ValueError(f"--tol is {args.tol}; expected a finite number > 0")
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise ValueError(f"--dt is {args.dt} s; expected a finite sample period > 0")
    if args.limits is not None:
        lo, hi = args.limits
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"--limits is {lo:g} {hi:g}; expected finite MIN < MAX")
    parent = args.out.parent if str(args.out.parent) else Path(".")
    if args.out.is_dir() or not parent.is_dir():
        raise ValueError(f"--out {args.out}: expected a file path in an existing directory")


def controller_channels(
    usys: Any, nmeas: int, ncon: int
) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """The channels of a controller for ``usys``, as ``export_controller`` takes them.

    Parameters
    ----------
    usys : extender.uncertain.UncertainPlant
        The plant; its last ``nmeas`` outputs are measured, its last ``ncon`` inputs driven.
    nmeas, ncon : int
        Number of measurements and controls.

    Returns
    -------
    (inputs, outputs) : two lists of (name, unit)
        Inputs: the measurement labels; outputs: the control labels; units (SI strings,
        e.g. "m", "N") from ``usys.units``, "" for a channel without one.
    """
    meas = list(usys.P.output_labels[usys.P.noutputs - nmeas :])
    cons = list(usys.P.input_labels[usys.P.ninputs - ncon :])
    return (
        [(lab, usys.units.get(lab, "")) for lab in meas],
        [(lab, usys.units.get(lab, "")) for lab in cons],
    )


def run(args: argparse.Namespace) -> int:
    """Run ``extender musyn``; 0 when the exported controller stabilises the nominal plant."""
    import numpy as np

    from .. import analysis, export, uncertain
    from ..robust import balred, mu_sweep, musyn
    from ..robust.generalized import musyn_arguments
    from ..robust.systems import lft

    _check_args(args)
    usys = uncertain.load(args.plant)
    if usys.P.dt:
        raise ValueError(
            f"{args.plant}: dt is {usys.P.dt} s; musyn designs from a continuous plant "
            "(expected dt 0); the controller is discretised at --dt on export"
        )
    P, blk, nmeas, ncon = musyn_arguments(usys, args.nmeas, args.ncon, None)
    inputs, outputs = controller_channels(usys, nmeas, ncon)
    res = musyn(
        usys,
        nmeas,
        ncon,
        options=_musyn_options(args),
        progress=not args.no_progress,
        checkpoint=args.checkpoint,
    )
    K, kind = res.K, res.mu_kind
    reduced = None
    if args.order is not None or args.tol is not None:
        K = balred(res.K, args.order) if args.order is not None else balred(res.K, tol=args.tol)
        reduced = mu_sweep(lft(P, K, nmeas, ncon), mu_blocks(blk, kind == "mixed"), res.omega)
    stable = analysis.closed_loop_stable(P, K, nmeas, ncon)
    rho = analysis.sampled_loop_spectral_radius(P, K, nmeas, ncon, args.dt)
    meta: dict[str, Any] = {
        "plant": str(args.plant),
        "nmeas": nmeas,
        "ncon": ncon,
        "mu_kind": kind,
        "mu_upper_peak": res.mu_upper_peak,
        "mu_lower_peak": res.mu_lower_peak,
        "mu_upper_hinf": res.history[0].mu_upper_peak,  # the H∞ design's, before any D-K step
        "omega_min": float(np.min(res.omega)),
        "omega_max": float(np.max(res.omega)),
        "order_full": int(res.K.nstates),
        "iterations": len(res.history) - 1,
    }
    if reduced is not None:
        meta |= {"mu_upper_reduced": reduced.peak_upper, "mu_lower_reduced": reduced.peak_lower}
    ctrl = export.export_controller(
        K, args.out, dt=args.dt, name=args.name, inputs=inputs, outputs=outputs,
        limits=tuple(args.limits) if args.limits else None, **meta,
    )  # fmt: skip
    chans = ", ".join(f"{n} [{u}]" if u else n for n, u in inputs)
    cmds = ", ".join(f"{n} [{u}]" if u else n for n, u in outputs)
    red = (
        f", reduced to {ctrl.order} by balred (μ upper {reduced.peak_upper:.4f}, lower "
        f"{reduced.peak_lower:.4f})"
        if reduced is not None
        else ""
    )
    stop = f"; stopped early: {res.stopped}" if res.stopped else ""
    print(
        f"musyn {args.plant}: μ upper {res.mu_upper_peak:.4f}, lower {res.mu_lower_peak:.4f} "
        f"({kind} μ, robust performance over blocks {blk.tolist()}, "
        f"[{meta['omega_min']:g}, {meta['omega_max']:g}] rad/s, {meta['iterations']} D-K "
        f"iteration(s){stop}); controller order {res.K.nstates}{red}; nominal closed loop "
        f"stable: {stable}, sampled at {args.dt:g} s: spectral radius {rho:.6g}; wrote "
        f"{args.out} (order {ctrl.order}, dt {ctrl.dt:g} s, inputs {chans}, outputs {cmds})."
    )
    if stable and rho < 1:
        return 0
    print(
        f"extender musyn: error: the controller written to {args.out} does not stabilise the "
        f"nominal plant (continuous: {stable}, sampled spectral radius {rho:.6g}); expected "
        "a stabilising design (more --iterations, another --omega band or other weights)",
        file=sys.stderr,
    )
    return 1
