"""PotterRls.fit (Rust) against a numpy RLS loop and padasip's FilterRLS, one run.

The data are the filtered regressors of the Table 1 chirp experiment (n = 4), the
real workload of ``extender.ident.identify``. Prints ns/update for each, the
ratios, and the largest relative difference of theta (all three solve the same
recursion with P0 = p0 I, lambda = 1, r = 1). Target (issue 5): >= 100x.

    python benches/bench_rls.py [--samples N]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import padasip as pa

import extender
from extender import _core, ident
from extender.paper import ident as paper_ident


def timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def numpy_rls(A: np.ndarray, y: np.ndarray, p0: float) -> np.ndarray:
    """Conventional RLS in numpy, one row at a time (the usual hand-written baseline)."""
    n = A.shape[1]
    P = p0 * np.eye(n)
    theta = np.zeros(n)
    for a, yk in zip(A, y, strict=True):
        Pa = P @ a
        k = Pa / (1.0 + a @ Pa)
        theta = theta + k * (yk - a @ theta)
        P = P - np.outer(k, Pa)
    return theta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=60_000, help="rows of A (60 000 = 60 s)")
    args = ap.parse_args()
    T = args.samples / 1000.0
    P = paper_ident.PAPER_TABLE1
    _, u = ident.chirp(T)
    q0 = math.asin(P["E"] * 0.1 / P["Mg"])
    sim = extender.simulate_link(u, 1e-3, P["J"], P["D"], P["Mg"], P["C"], P["E"], q0=q0)
    reg = _core.link_regressors(u, sim["q"], 1e-3, P["E"])
    A = np.ascontiguousarray(reg["A"][reg["usable"]])
    y = np.ascontiguousarray(reg["eu"][reg["usable"]])
    N, p0 = len(y), 1e6

    t_rust, th_rust = timed(lambda: extender.PotterRls(4, p0=p0).fit(A, y))
    t_np, th_np = timed(lambda: numpy_rls(A, y, p0))
    f = pa.filters.FilterRLS(4, mu=1.0, eps=1.0 / p0, w="zeros")
    t_pa, _ = timed(lambda: f.run(y, A))
    th_pa = f.w

    print(f"RLS on {N} rows of the chirp regressors (n = 4), one run each")
    print(f"{'implementation':<28}{'ns/update':>12}{'ratio':>10}{'max rel. dtheta':>18}")
    rows = [
        ("PotterRls.fit (Rust)", t_rust, th_rust),
        ("numpy conventional loop", t_np, th_np),
        ("padasip FilterRLS", t_pa, th_pa),
    ]
    for name, t, th in rows:
        d = np.max(np.abs(np.asarray(th) / th_rust - 1))
        print(f"{name:<28}{1e9 * t / N:>12.1f}{t / t_rust:>9.0f}x{d:>18.1e}")
    ratio = min(t_np, t_pa) / t_rust
    print(
        f"speed-up over the faster baseline: {ratio:.0f}x (target >= 100x): "
        f"{'met' if ratio >= 100 else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
