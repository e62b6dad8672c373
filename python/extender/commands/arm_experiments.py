"""``extender arm-experiments``: the arm's spring and wire runs (extender.arm_experiments)."""

from __future__ import annotations

import argparse
from pathlib import Path

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "arm-experiments"
HELP = "free-space, spring and wire experiments of a three-joint arm design in the 1 kHz loop"
DESCRIPTION = (
    "Runs extender-rt run --plant arm:DESIGN/arm_model.json with DESIGN/controller_reduced.json "
    "(extender design-arm --out DESIGN) in free space, against a spring and against a wire with "
    "5 mm of slack at the tool, each along the design's normal and its tangent; writes, into "
    "OUT, per experiment the CSV log and a figure of the estimated vs the true environment "
    "force per joint and in Cartesian space, and arm_experiments.json (the errors, %)."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender arm-experiments``."""
    p.add_argument("--design", type=Path, required=True, help="design-arm output directory")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    p.add_argument(
        "--rt", type=Path, default=None,
        help="an extender-rt executable (default: the one compiled into this package)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Run ``extender arm-experiments``; prints the errors."""
    from ..arm_experiments import arm_experiments

    res = arm_experiments(args.design, args.out, duration=args.duration, binary=args.rt)
    print(
        "experiment  env  push  | τ_e error per joint, % | tool force error x, z, vector, % | "
        "vector RMS N, max |true| N | tool |dx|, |dz| max m | joint-limit margin rad | "
        "outside cell 0 | trip"
    )
    for name, r in res.items():
        e, m = r["errors"], r["motion"]
        joints = ", ".join(_pct(e[k]) for k in sorted(e) if k.startswith("joint"))
        cart = ", ".join(_pct(e[f"cartesian_{a}"]) for a in ("x", "z", "norm"))
        outside = m.get("outside_cell0_fraction")
        print(
            f"{name}  {r['env']}  {r['push']}  | {joints} | {cart} | "
            f"{e['cartesian_rms_N']:.2f}, {e['cartesian_true_max_N']:.1f} | "
            f"{m['tool_dx_max_m']:.3f}, {m['tool_dz_max_m']:.3f} | "
            f"{m.get('joint_limit_margin_rad', float('nan')):.2f} | "
            f"{'-' if outside is None else f'{100 * outside:.0f} %'} | {_trip(r['summary'])}"
        )
    print(f"wrote {args.out}/arm_<experiment>.png, .csv and arm_experiments.json")
    return 0


def _pct(v: float) -> str:
    return "-" if v != v else f"{v:.1f}"  # nan: no true force


def _trip(summary: dict[str, object]) -> str:
    """'none' or the latched fault and its time."""
    faults = summary.get("faults")
    if isinstance(faults, dict) and faults.get("latched"):
        at = faults.get("latched_at_sample")
        return f"{faults['latched']} at sample {at}"
    return "none"
