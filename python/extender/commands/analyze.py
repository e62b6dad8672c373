"""``extender analyze``: μ analysis of any saved controller file."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from . import add_omega_argument, omega_grid


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``analyze`` subcommand."""
    p = sub.add_parser(
        "analyze",
        help="mu analysis of a saved controller against the extender problem",
        description="Re-run robust stability/performance analysis (mu upper and lower "
        "bounds) of a controller file's continuous matrices on the analysis plant.",
    )
    p.add_argument("controller", type=Path, help="controller file (format 1)")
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
    p.set_defaults(func=run)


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
