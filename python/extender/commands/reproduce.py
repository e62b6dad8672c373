"""``extender reproduce``: the whole paper, end to end, in one command."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "reproduce"
HELP = "design, identify, run the paper's experiments at 1 kHz, write figures and claims"
DESCRIPTION = (
    "Run the whole pipeline (mu-synthesis, reduction, export, identification, "
    "spring and wire experiments through the Rust runtime, robustness sweep) and write "
    "the paper's figures, out/claims.md and out/summary.json. Resumable: a finished "
    "design in OUT/design is reused unless --fresh."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender reproduce``."""
    p.add_argument("--out", type=Path, default=Path("out"), help="output directory (out)")
    p.add_argument("--fresh", action="store_true", help="redo the design")
    p.add_argument(
        "--quick",
        action="store_true",
        help="shortened run (CI): 1 D-K iteration, 40 frequencies, short experiments",
    )
    # the defaults shown are read from the configurations, so the help cannot go stale
    from ..paper.reproduce import FULL, QUICK

    def dflt(field: str) -> str:
        return f"{getattr(FULL, field):g}; --quick: {getattr(QUICK, field):g}"

    p.add_argument(
        "--iterations", type=int, help=f"D-K iterations after H-inf ({dflt('iterations')})"
    )
    p.add_argument("--omega-points", type=int, help=f"mu grid points ({dflt('omega_points')})")
    p.add_argument("--duration", type=float, help=f"experiment length, s ({dflt('duration')})")
    p.add_argument(
        "--mc",
        type=int,
        help=f"Monte Carlo samples of the robustness sweep ({dflt('random_samples')})",
    )
    p.add_argument(
        "--rt-seconds",
        type=float,
        help=f"real-time extender-rt run, s ({dflt('rt_seconds')}; 0 skips)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Run ``extender reproduce``; exit 0 even when a claim fails (claims.md says so)."""
    from ..paper.reproduce import FULL, QUICK, reproduce

    cfg = QUICK if args.quick else FULL
    changes = {
        "iterations": args.iterations,
        "omega_points": args.omega_points,
        "duration": args.duration,
        "random_samples": args.mc,
        "rt_seconds": args.rt_seconds,
    }
    cfg = dataclasses.replace(cfg, **{k: v for k, v in changes.items() if v is not None})
    summary = reproduce(args.out, cfg, fresh=args.fresh, progress=not args.no_progress)
    print((args.out / "claims.md").read_text())
    failed = [k for k, ok in summary["claims"].items() if not ok]
    print(
        f"claims: {len(summary['claims']) - len(failed)} pass, {len(failed)} fail"
        + (f" ({', '.join(failed)})" if failed else "")
    )
    return 0
