"""``extender analyze``: μ analysis of any saved controller file."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from . import add_omega_argument, mu_blocks, omega_grid

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "analyze"
HELP = "mu analysis of a saved controller against the extender problem or your plant"
DESCRIPTION = (
    "Re-run robust stability/performance analysis (mu upper and lower "
    "bounds) of a controller file's continuous matrices on the analysis plant: the "
    "extender problem's, or with --plant any uncertain-plant file whose channels the "
    "controller's match by name (docs/uncertain-format.md)."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender analyze``."""
    p.add_argument("controller", type=Path, help="controller file (format 1)")
    p.add_argument(
        "--plant",
        type=Path,
        help="uncertain-plant file (UncertainPlant.save): analyse against it instead of the "
        "extender problem; controller inputs are its outputs, controller outputs its inputs, "
        "by name",
    )
    p.add_argument(
        "--no-worst-case",
        action="store_true",
        help="with --plant: skip robstab and wcgain (the μ sweep is kept)",
    )
    p.add_argument(
        "--config",
        type=Path,
        help="problem TOML (default: the file's own problem, else the paper's values)",
    )
    p.add_argument(
        "--measurement",
        choices=["one", "two"],
        default=None,
        help="measurement set (default: from the file's metadata, else one)",
    )
    add_omega_argument(p)
    p.add_argument(
        "--mixed",
        action="store_true",
        help="keep real parameters real (default for a file designed with mixed mu)",
    )
    p.add_argument("--plot", type=Path, help="write the mu plot to this PNG")


def run(args: argparse.Namespace) -> int:
    """Run ``extender analyze``."""
    import dataclasses

    import control
    import numpy as np

    from ..export import load_controller
    from ..paper.design import analyze_controller
    from ..paper.models import ExtenderProblem

    ctrl = load_controller(args.controller)
    if ctrl.continuous is None:
        raise ValueError(
            f"{args.controller}: field `continuous` is missing; expected the continuous "
            "matrices (export_controller stores them)"
        )
    K = control.ss(*ctrl.continuous)
    if args.plant is not None:
        return _run_on_plant(args, ctrl, K)
    if "plant" in ctrl.metadata and "nmeas" in ctrl.metadata:  # written by `extender musyn`
        print(
            f"note: {args.controller} was designed by `extender musyn` for "
            f"{ctrl.metadata['plant']}; analysing it against the extender loop (--plant "
            "PLANT.json analyses it against its own plant)",
            file=sys.stderr,
        )
    measurement = args.measurement or str(ctrl.metadata.get("measurement", "one"))
    disturbance = str(ctrl.metadata.get("disturbance", "actuator"))
    meta: dict[str, Any] = dict(ctrl.metadata)
    if args.config:
        problem = ExtenderProblem.from_toml(args.config)
    elif isinstance(meta.get("problem"), dict):
        # the problem the file was designed for (write_design stores it)
        known = {f.name for f in dataclasses.fields(ExtenderProblem)}
        unknown = sorted(set(meta["problem"]) - known)
        if unknown:
            raise ValueError(
                f"{args.controller}: metadata.problem has fields {unknown}; expected those of "
                "ExtenderProblem (pass --config to analyse against another problem)"
            )
        problem = ExtenderProblem(**meta["problem"])
    else:
        problem = ExtenderProblem()
    # a design made with mixed μ (real parameters kept real) is analysed the same way
    mixed = bool(args.mixed or meta.get("mu_kind") == "mixed")
    omega = omega_grid(args)
    if omega is None and "omega_min" in meta and "omega_max" in meta:
        # the band the design's μ claim was made on (200 points, like the design default)
        lo, hi = float(meta["omega_min"]), float(meta["omega_max"])
        if math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi:
            omega = np.logspace(math.log10(lo), math.log10(hi), 200)
    _check_paper_channels(args.controller, ctrl, problem, measurement, disturbance)
    sweep, stable = analyze_controller(
        K,
        problem,
        measurement=measurement,
        omega=omega,
        mixed=mixed,
        disturbance=disturbance,
    )
    kind = "mixed" if mixed else "complex"
    print(f"controller {ctrl.name}: order {ctrl.order}, closed loop stable: {stable}")
    print(
        f"mu ({kind}) on [{sweep.omega[0]:g}, {sweep.omega[-1]:g}] rad/s: upper peak "
        f"{sweep.peak_upper:.4f} at {sweep.omega_peak:.3g} rad/s, lower peak "
        f"{sweep.peak_lower:.4f}"
    )
    if args.plot:
        from .. import plots

        plots.mu(sweep, path=args.plot)
        print(f"wrote {args.plot}")
    return 0 if stable else 1


def _check_paper_channels(
    path: Path, ctrl: Any, problem: Any, measurement: str, disturbance: str
) -> None:
    """Refuse a controller whose channel counts are not the paper loop's (before any μ)."""
    _, _, nmeas, ncon = problem.generalized_plant(
        measurement=measurement, noise=False, disturbance=disturbance
    )
    if (ctrl.inputs, ctrl.outputs) == (nmeas, ncon):
        return
    ins = ", ".join(f"`{n}` [{u}]" for n, u in ctrl.input_channels)
    outs = ", ".join(f"`{c[0]}` [{c[1]}]" for c in ctrl.output_channels)
    other, other_n = ("two", 2) if measurement == "one" else ("one", 1)
    hint = f"--measurement {other} for a design with {other_n}, " if ctrl.inputs == other_n else ""
    raise ValueError(
        f"{path}: controller `{ctrl.name}` has {ctrl.inputs} input(s) ({ins}) and "
        f"{ctrl.outputs} output(s) ({outs}), but the extender loop with --measurement "
        f"{measurement} measures {nmeas} channel(s) and commands {ncon}; expected a "
        f"controller for that loop ({hint}--plant PLANT.json for your own plant)"
    )


def _label(name: str, unit: str) -> str:
    return f"`{name}` [{unit}]" if unit else f"`{name}`"


def _match_channels(path: Path, ctrl: Any, usys: Any, plant: Path) -> tuple[list[int], list[int]]:
    """Indices of the plant's external outputs read by the controller's inputs and of its
    external inputs driven by the controller's outputs, in the controller's order.

    Raises ValueError naming both sides' channels on a missing name or a unit that differs.
    """
    P = usys.P
    ext_out = list(P.output_labels[usys.nz :])
    ext_in = list(P.input_labels[usys.nw :])
    pairs = (
        ("input", [c[:2] for c in ctrl.input_channels], "output", ext_out),
        ("output", [c[:2] for c in ctrl.output_channels], "input", ext_in),
    )
    found: list[list[int]] = []
    for side, chans, pside, labels in pairs:
        idx = []
        for name, unit in chans:
            have = ", ".join(_label(lab, usys.units.get(lab, "")) for lab in labels)
            if name not in labels:
                raise ValueError(
                    f"controller `{ctrl.name}` ({path}) {side} {_label(name, unit)} has no "
                    f"plant {pside} of that name; plant {plant} has external {pside}s {have}; "
                    f"expected every controller {side} to be a plant {pside} of the same name"
                )
            punit = usys.units.get(name, "")
            if unit and punit and unit != punit:
                raise ValueError(
                    f"controller `{ctrl.name}` ({path}) {side} `{name}` is in [{unit}] but "
                    f"plant {plant} {pside} `{name}` is in [{punit}]; expected the same unit"
                )
            idx.append(labels.index(name))
        found.append(idx)
    return found[0], found[1]


def _reordered(usys: Any, meas: list[int], cons: list[int]) -> Any:
    """``usys`` with the measured outputs last and the controls last, in the given order
    (indices into the external outputs and inputs)."""
    import control

    from ..uncertain import UncertainPlant

    P, nw, nz = usys.P, usys.nw, usys.nz
    n_in, n_out = P.ninputs - nw, P.noutputs - nz
    ins = list(range(nw)) + [nw + i for i in range(n_in) if i not in cons] + [nw + i for i in cons]
    outs = (
        list(range(nz)) + [nz + i for i in range(n_out) if i not in meas] + [nz + i for i in meas]
    )
    A, B, C, D = (np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D))
    Pr = control.ss(
        A, B[:, ins], C[outs], D[np.ix_(outs, ins)], P.dt,
        inputs=[P.input_labels[i] for i in ins], outputs=[P.output_labels[i] for i in outs],
    )  # fmt: skip
    return UncertainPlant(Pr, usys.blk.copy(), usys.elements, usys.sizes, dict(usys.units))


def _run_on_plant(args: argparse.Namespace, ctrl: Any, K: Any) -> int:
    """``extender analyze K.json --plant PLANT.json``: the controller on any uncertain plant."""
    from .. import analysis, uncertain
    from ..robust import mu_sweep, robstab, wcgain
    from ..robust.dk import default_omega

    if args.config or args.measurement:
        raise ValueError("--config and --measurement describe the extender loop; with --plant "
                         "the loop is the plant file's (drop them)")  # fmt: skip
    usys = uncertain.load(args.plant)
    if usys.P.dt:
        raise ValueError(
            f"{args.plant}: dt is {usys.P.dt} s; expected a continuous plant (dt 0): the "
            "controller's continuous matrices are analysed against it"
        )
    meas, cons = _match_channels(args.controller, ctrl, usys, args.plant)
    up = _reordered(usys, meas, cons)
    nmeas, ncon = len(meas), len(cons)
    meta: dict[str, Any] = dict(ctrl.metadata)
    mixed = bool(args.mixed or meta.get("mu_kind") == "mixed")
    omega = omega_grid(args)
    if omega is None:
        lo, hi = float(meta.get("omega_min", 0.0)), float(meta.get("omega_max", 0.0))
        ok = math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi
        omega = np.logspace(math.log10(lo), math.log10(hi), 200) if ok else default_omega()
    stable = analysis.closed_loop_stable(up.P, K, nmeas, ncon)
    rho = analysis.sampled_loop_spectral_radius(up.P, K, nmeas, ncon, ctrl.dt)
    print(
        f"controller {ctrl.name}: order {ctrl.order} on plant {args.plant} (blocks "
        f"{usys.blk.tolist()}); nominal closed loop stable: {stable}, sampled at "
        f"{ctrl.dt:g} s: spectral radius {rho:.6g}"
    )
    ucl = uncertain.lft(up, K)
    n_pi, n_po = ucl.P.ninputs - ucl.nw, ucl.P.noutputs - ucl.nz
    kind = "mixed" if mixed else "complex"
    if stable and n_pi and n_po:
        blk = mu_blocks(np.vstack([usys.blk, [[n_pi, n_po]]]), mixed)
        sweep = mu_sweep(ucl.P, blk, omega)
        print(
            f"mu ({kind}, robust performance, blocks {blk.tolist()}) on [{omega[0]:g}, "
            f"{omega[-1]:g}] rad/s: upper peak {sweep.peak_upper:.4f} at "
            f"{sweep.omega_peak:.3g} rad/s, lower peak {sweep.peak_lower:.4f}"
        )
    if not stable:
        print("μ, robstab and wcgain not computed: the nominal closed loop is unstable")
    if stable and not args.no_worst_case:
        rs, wc = robstab(ucl, omega), wcgain(ucl, omega)
        print(
            f"robstab ({rs.mu_kind} μ): stability margin {rs.lower:.4f}-{rs.upper:.4f} × the "
            f"declared uncertainty; wcgain: worst-case gain {wc.lower:.4f}-{wc.upper:.4f} "
            f"(nominal {wc.nominal:.4f})"
        )
    if args.plot and stable and n_pi and n_po:
        from .. import plots

        plots.mu(sweep, path=args.plot)
        print(f"wrote {args.plot}")
    return 0 if stable and rho < 1 else 1
