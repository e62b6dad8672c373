"""``extender sweep``: a sweep file's point function on Dask (by default the paper's
trade-off of Sec. 4.3 as a map, designed point by point)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "sweep"
HELP = (
    "parameter sweep on Dask (by default the paper's design grid or performance "
    "frontier): results.csv, frontier.png"
)
DESCRIPTION = (
    'Run the sweep TOML\'s point function (point = "module:function"; by '
    "default the paper's, extender.paper.sweep:evaluate_point) at every point of its "
    "[axes] grid and write DIR/results.csv and each point's files under "
    "DIR/points/<key>/. The paper's point designs a controller per point (or, with a "
    "[frontier] table, finds the largest performance scale s, W_pf -> s W_pf, with "
    "mu < 1) and also writes DIR/frontier.png. Points run on a local Dask cluster "
    "(one single-threaded worker process per core) or on a cluster given by its "
    "scheduler's address. Resumable: points already in DIR are not recomputed."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender sweep``."""
    p.add_argument("--config", type=Path, required=True, help="sweep TOML (docs/sweep.md)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="connect to a running Dask scheduler"
    )
    where.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--retry-failed", action="store_true", help="recompute points stored as failed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``extender sweep``; exit 1 when any point failed (the rows say why)."""
    from ..sweeps import sweep

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers is {args.workers}; expected an integer >= 1")
    try:
        res = sweep(
            args.config,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            retry_failed=args.retry_failed,
        )
    except ModuleNotFoundError as err:
        if err.name != "distributed":
            raise
        # the sweep extra is not installed: say so, without a traceback
        print(f"extender sweep: error: {err}", file=sys.stderr)
        return 1
    failed = res.failed
    print(
        f"{len(res.rows)} points: {res.computed} computed, {res.reused} already done, "
        f"{len(failed)} failed; {res.wall_seconds:.1f} s"
    )
    for r in failed:
        print(f"  failed {r['key']} (index {r['index']}): {r.get('reason', '')}")
    for name, path in res.files.items():
        print(f"wrote {name}: {path}")
    return 1 if failed else 0
