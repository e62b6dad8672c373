"""Subcommands of the ``extender`` CLI, one module each, and the options they share."""

from __future__ import annotations

import argparse
import math

import numpy as np


def add_omega_argument(p: argparse.ArgumentParser) -> None:
    """``--omega MIN MAX N``: the μ frequency grid (rad/s); default: the function's own.

    That is 0.01 … 1e5 rad/s, 200 points, except for two-measurement designs, whose
    μ < 1 claim is on 0.05 … 1e5 (:data:`extender.paper.design.OMEGA_MIN`).
    """
    p.add_argument(
        "--omega",
        type=float,
        nargs=3,
        metavar=("MIN", "MAX", "N"),
        default=None,
        help="mu grid: MIN MAX (rad/s) and N points (default 0.01 1e5 200; "
        "0.05 1e5 200 for --measurement two)",
    )


def omega_grid(args: argparse.Namespace) -> np.ndarray | None:
    """The grid ``--omega`` asks for, checked: 0 < MIN < MAX, N >= 3 (rad/s); None if unset."""
    if args.omega is None:
        return None
    lo, hi, n = args.omega
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi) or n < 3 or n != int(n):
        raise ValueError(f"--omega is {lo:g} {hi:g} {n:g}; expected 0 < MIN < MAX and N >= 3")
    return np.logspace(math.log10(lo), math.log10(hi), int(n))


def mu_blocks(blk: np.ndarray, mixed: bool) -> np.ndarray:
    """``blk`` as μ analyses it: real scalar blocks ``[-n, 0]`` kept (``mixed``) or made
    complex ``[n, 0]`` (complex μ, what ``musyn`` reports without ``--mixed``).

    Examples
    --------
    >>> mu_blocks(np.array([[-1, 0], [1, 0], [2, 2]]), False).tolist()
    [[1, 0], [1, 0], [2, 2]]
    """
    out = np.array(blk, dtype=int).reshape(-1, 2)
    if not mixed:
        out[:, 0] = np.abs(out[:, 0])
    return out
