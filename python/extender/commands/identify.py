"""``extender identify``: link identification (Sec. 3.3.1) and Table 1 beside the paper's."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

#: The subcommand's name, its one-line help and its ``--help`` description.
NAME = "identify"
HELP = "identify J, D, Mg, C of the link (Potter RLS) and print Table 1"
DESCRIPTION = (
    "Identify the link of Eq. 2 with Potter's square-root RLS from a CSV "
    "record (columns t, u, q: s, V, rad) or from a simulated chirp experiment with the "
    "paper's Table 1 values, and print the result beside Table 1."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``extender identify``."""
    src = p.add_mutually_exclusive_group()
    src.add_argument("--csv", type=Path, help="record with header t,u,q (s, V, rad)")
    src.add_argument("--simulate", action="store_true", help="simulated chirp (the default)")
    # --E and --cutoff default to None so that a --simulate run can tell they were given
    p.add_argument(
        "--E", type=float, default=None, help="motor gain K_t N / R, N m/V (118); --csv only"
    )
    p.add_argument("--delta", type=float, default=0.005, help="sω band, rad/s (0.005)")
    p.add_argument(
        "--cutoff", type=float, default=None, help="filter cut-off, rad/s (50); --csv only"
    )
    p.add_argument("--duration", type=float, default=60.0, help="simulated chirp length, s")
    p.add_argument("--out", type=Path, help="directory for table1.md, fig9.png, fig11.png")


def _positive(value: float, flag: str) -> float:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{flag} is {value!r}; expected a finite number > 0")
    return float(value)


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, float]:
    if not path.is_file() or path.stat().st_size == 0:
        what = "is empty" if path.is_file() else "does not exist"
        raise ValueError(f"{path} {what}; expected a CSV record with header t,u,q (s, V, rad)")
    try:
        data = np.genfromtxt(path, delimiter=",", names=True)
    except (IndexError, ValueError) as exc:  # genfromtxt's own errors on malformed files
        raise ValueError(f"{path} is not a CSV record with header t,u,q ({exc})") from None
    names = data.dtype.names or ()
    missing = [c for c in ("t", "u", "q") if c not in names]
    if missing:
        raise ValueError(f"{path} columns are {list(names)}; expected t, u, q (missing {missing})")
    t = np.asarray(data["t"], dtype=float)
    if len(t) < 2:
        raise ValueError(f"{path} has {len(t)} rows; expected a record of many samples")
    dt = float(np.median(np.diff(t)))
    if not (dt > 0 and np.allclose(np.diff(t), dt, rtol=1e-3, atol=1e-9)):
        raise ValueError(f"{path} column t is not uniformly sampled; expected a fixed period")
    return np.asarray(data["u"], dtype=float), np.asarray(data["q"], dtype=float), dt


def run(args: argparse.Namespace) -> int:
    """Run ``extender identify``."""
    from .. import ident
    from ..paper import ident as paper_ident

    delta = _positive(args.delta, "--delta")
    if args.csv is not None:
        E = _positive(118.0 if args.E is None else args.E, "--E")
        cutoff = _positive(50.0 if args.cutoff is None else args.cutoff, "--cutoff")
        u, q, dt = _read_csv(args.csv)
        p = ident.identify(u, q, dt, E=E, delta=delta, cutoff=cutoff)
        table = paper_ident.Table1(identified=p, truth=dict(paper_ident.PAPER_TABLE1))
        print(
            f"identified from {args.csv} ({len(u)} samples, dt = {dt:g} s); "
            "error column: against the paper's values"
        )
    else:
        given = [f for f, v in (("--E", args.E), ("--cutoff", args.cutoff)) if v is not None]
        if given:
            raise ValueError(
                f"{' and '.join(given)} apply to --csv records; the simulated chirp uses the "
                "paper's E = 118 N m/V and a 50 rad/s cut-off (drop the option, or pass --csv)"
            )
        _positive(args.duration, "--duration")
        table = paper_ident.reproduce_table1(T=args.duration, delta=delta)
        p = table.identified
        print(
            f"simulated chirp ({args.duration:g} s at 1 kHz, 400 000 counts/rev encoder), "
            "true values = the paper's Table 1"
        )
    print(table.to_markdown())
    print(
        f"samples used {p.samples_used}, residual RMS {p.residual_rms:.3g} N m, "
        f"F_s^max estimate {p.fs_max:.3g} N m"
    )
    if args.out is not None:
        from ..paper.plots.ident import plot_fig9, plot_fig11

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table1.md").write_text(table.to_markdown() + "\n")
        for f in (plot_fig9(args.out / "fig9.png"), plot_fig11(args.out / "fig11.png")):
            print(f"wrote {f}")
    return 0
