"""``extender design-arm``: the three-joint extender's μ design (extender.arm.design)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "design-arm"
HELP = "mu-synthesis of a three-joint extender arm over a set of poses"
DESCRIPTION = (
    "A gain-scheduled family: per pose of a TOML config (examples/arm3.toml: the URDF, the "
    "person's 3x3 impedance, the environment's stiffness disk, the poses) D-K iteration "
    "(extender.robust.musyn), balanced reduction, and at that pose mu of the full and reduced "
    "loop, robstab and the 1 kHz sampled loop; writes OUT/controller_pose{i}.json, "
    "OUT/controller_reduced.json (the first pose's) and OUT/arm_model.json (with the "
    "schedule: the nearest pose's controller) for extender-rt. With a [workspace] in the "
    "config, each controller is verified on its cell (the region where the nearest-pose "
    "rule, widened by the runtime's hysteresis, holds it) and failing cells get a new pose "
    "(--refine rounds). Exits 0 only when every pose's controller is verified at its pose "
    "and every cell passes."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender design-arm``."""
    p.add_argument("--config", type=Path, required=True, help="design config (TOML)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--iterations", type=int, default=None, help="D-K iterations (config's)")
    p.add_argument("--order", type=int, default=None, help="reduced order (config's)")
    p.add_argument(
        "--omega", type=float, nargs=3, metavar=("MIN", "MAX", "N"), default=None,
        help="frequency grid, rad/s (config's)",
    )  # fmt: skip
    p.add_argument(
        "--poses", type=int, nargs="+", default=None, metavar="I",
        help="design these poses only (indices of the config's; default all)",
    )  # fmt: skip
    p.add_argument(
        "--refine", type=int, default=None, metavar="R",
        help="rounds of poses added where a cell fails (config's [design] refine)",
    )  # fmt: skip
    p.add_argument(
        "--resume", action="store_true",
        help="reuse OUT's per-pose checkpoints whose pose and problem match",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Run ``extender design-arm``; 0 when every pose's controller is verified at its pose
    (both loops stable, μ < 1 full and reduced, robstab margin > 1, the 1 kHz loop stable)."""
    from ..arm.design import design_arm

    for name in ("iterations", "order"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise ValueError(f"--{name} is {v}; expected an integer >= 1")
    if args.refine is not None and args.refine < 0:
        raise ValueError(f"--refine is {args.refine}; expected a number of rounds >= 0")
    om = None if args.omega is None else (args.omega[0], args.omega[1], int(args.omega[2]))
    res = design_arm(
        args.config, args.out, iterations=args.iterations, order=args.order, omega=om,
        poses=args.poses, refine=args.refine, resume=args.resume,
    )  # fmt: skip
    print(
        f"design-arm {args.config}: wrote {res.controller}, {res.model} and one controller per pose"
    )
    print(
        f"verified at each pose on {res.omega.size} frequencies "
        f"({res.omega[1]:.3g} … {res.omega[-1]:.3g} rad/s and 0): μ upper bound of robust "
        "performance (actuators, k_e disk, performance), robstab of the reduced loop"
    )
    print("pose  order full→red  stable full/red  μ full   μ reduced  robstab  radius (1 kHz)  ok")
    for i, p in enumerate(res.poses):
        print(
            f"{i:>4}  {p.K.nstates:>4} → {p.K_reduced.nstates:<4}   {p.stable_full!s:>5} / "
            f"{p.stable_reduced!s:<5}   {p.mu_full:<7.4f}  {p.mu_reduced:<9.4f}  "
            f"{p.robstab_margin:<7.3f}  {p.sampled_radius:.6f}        {p.verified}"
        )
    print("μ of each pose's reduced controller at every pose (rows: controller; inf: unstable):")
    for i, row in enumerate(res.cross_mu):
        print(f"{i:>4}  " + "  ".join(f"{m:7.3f}" for m in row))
    _print_cells(res)
    return 0 if res.verified else 1


def _print_cells(res: Any) -> None:
    """The schedule's per-cell table (:func:`extender.arm.schedule.verify_schedule`)."""
    chk = res.schedule
    if chk is None:
        print("the config declares no [workspace]: the schedule is not verified between poses")
        return
    print(
        f"schedule verified on each controller's cell (nearest pose, hysteresis "
        f"{chk.hysteresis:g} rad; {chk.candidates} workspace samples, seed {chk.seed}; "
        f"{res.added} pose(s) added): robust stability margin 1/μ (actuators, k_e disk) on "
        "the grid, robstab at the worst point, the 1 kHz loop's largest spectral radius"
    )
    for k, old in enumerate(res.refinements):
        for c in old.failing:
            print(
                f"refinement {k + 1}: cell {c.index} of {len(old.cells)} failed at "
                f"({', '.join(f'{v:.3f}' for v in c.worst_pose)}) rad (1/μ {c.worst_margin:.3f}, "
                f"robstab {c.worst_robstab:.3f}, radius {c.worst_radius:.7f}): added as a pose"
            )
    print("cell  pose (rad)                  points (boundary)  worst pose (rad)            "
          "|Δq| rad  1/μ     robstab  radius     ok")  # fmt: skip
    for c in chk.cells:
        pose = "(" + ", ".join(f"{v:6.3f}" for v in c.pose) + ")"
        worst = "(" + ", ".join(f"{v:6.3f}" for v in c.worst_pose) + ")"
        print(
            f"{c.index:>4}  {pose:<26}  {c.points:>4} ({c.boundary_points:>2})          "
            f"{worst:<26}  {c.worst_distance:<8.3f}  {c.worst_margin:<6.3f}  "
            f"{c.worst_robstab:<7.3f}  {c.worst_radius:.7f}  {c.passed}"
        )
    bad = [c.index for c in chk.failing]
    print(
        "every cell passes"
        if not bad
        else f"cells {bad} fail: the region they cover is not "
        "verified (robstab < 1 or an unstable sampled loop at their worst pose)"
    )
    print("not verified: the switch itself (the controllers' states across a change of pose)")
