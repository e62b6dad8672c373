"""``extender simulate``: a closed-loop run of a controller file on the Rust simulator."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "simulate"
HELP = "run a controller file against the extender simulator (full speed)"
DESCRIPTION = (
    "Closed-loop run through the same Rust pipeline as extender-rt "
    "(estimate -> control -> safety) against the simulated link, human and environment."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender simulate``."""
    p.add_argument("controller", type=Path, help="controller file (format 1)")
    p.add_argument(
        "--env",
        default="spring:4000",
        help="free | spring:K[:C[:X0]] | wire:K[:X0[:C]] | contact:K:X0[:C] (N/m, N s/m, m)",
    )
    p.add_argument("--alpha", type=float, default=0.1, help="force feedback ratio")
    p.add_argument(
        "--human",
        default="sine:20:6",
        help="zero | sine:AMP:OMEGA | step:AMP[:T0] | reach:AMP:DURATION[:T0] (N, rad/s, s)",
    )
    p.add_argument("--duration", type=float, default=10.0, help="simulated time, s")
    p.add_argument("--seed", type=int, default=1, help="sensor-noise seed")
    p.add_argument("--noise", type=float, default=0.2, help="sensor-noise std, N")
    p.add_argument(
        "--human-params",
        type=float,
        nargs=3,
        default=(2.5, 50.0, 60.0),
        metavar=("HM", "HD", "HK"),
        help="arm of Eq. 1: kg, N s/m, N/m",
    )
    p.add_argument("--out", type=Path, help="write the arrays to this .npz")


def run(args: argparse.Namespace) -> int:
    """Run ``extender simulate``; prints a one-line summary."""
    from ..paper.experiments import force_error
    from ..simulate import simulate

    r = simulate(
        args.controller, env=args.env, alpha=args.alpha, human=args.human,
        duration=args.duration, seed=args.seed, noise_std=args.noise,
        human_params=tuple(args.human_params),
    )  # fmt: skip
    err = r.f_h - args.alpha * r.f_e
    rms = float(np.sqrt(np.mean(err**2)))
    peak = float(np.abs(r.f_h).max())
    settle = min(2.0, 0.5 * args.duration)
    # the paper's metric (extender.paper.experiments.force_error): what the claims table reports
    metric = force_error(r, args.alpha, settle=settle)
    print(
        f"{len(r.t)} samples in {r.wall_s * 1e3:.1f} ms; |f_h| max {peak:.2f} N; "
        f"rms(f_h - alpha f_e) {rms:.3f} N; max|Fs f_h - alpha f_e_hat| / max|Fs f_h| "
        f"after {settle:g} s {100 * metric:.1f} %; fault {r.latched or 'none'}; "
        f"saturated {r.events['saturated']} slew-limited {r.events['slew_limited']}"
    )
    if args.out is not None:
        np.savez(
            args.out, t=r.t, f_h=r.f_h, f_e=r.f_e, f_e_hat=r.f_e_hat, u=r.u, q=r.q,
            faults=r.faults,
        )  # fmt: skip
    return 0
