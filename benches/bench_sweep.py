"""extender.sweep on 1 and 2 local Dask workers: the same 8-point grid, one run.

Each run gets a fresh LocalCluster (single-threaded worker processes, BLAS pinned to one
thread), warmed up (extender imported on every worker) before the clock starts, and a
fresh output directory, so both compute all 8 designs. Prints the wall times, the
2-vs-1 ratio (target, issue 15: >= 1.7x), the per-point design seconds (wall and CPU),
and two overheads: what the sweep adds to the design itself (1 worker: wall minus the
points' seconds, per point) and the time per empty task of 200 (scheduler round trips).
On a shared machine the ratio also measures whether two cores were free: the run prints
the load average and how much longer each point took with two workers.
docs/sweep.md projects the 100-node case from these figures.

    python benches/bench_sweep.py [--iterations N] [--omega-points N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from distributed import Client, LocalCluster

from extender.sweeps import BLAS_ENV, sweep
from extender.sweeps.spec import spec_from_dict

TARGET = 1.7


def _noop(i: int) -> int:
    return i


def _warm() -> bool:
    import extender.paper.design  # noqa: F401 - the imports a point pays once per worker
    import extender.paper.sweep  # noqa: F401
    import extender.sweeps.point  # noqa: F401

    return True


def run(spec, workers: int) -> tuple[float, list[dict], float]:
    """(wall s of the sweep, its rows, empty-task round trip s) on a fresh cluster."""
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address="127.0.0.1:0",
            env=BLAS_ENV,
        ) as cluster,
        Client(cluster) as client,
        tempfile.TemporaryDirectory(prefix="bench-sweep-") as out,
    ):
        client.run(_warm)
        t0 = time.perf_counter()
        res = sweep(spec, Path(out), scheduler=cluster.scheduler_address, progress=False)
        wall = time.perf_counter() - t0
        n = 200
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        noop = (time.perf_counter() - t0) / n
    if res.failed:
        raise SystemExit(f"bench: {len(res.failed)} points failed: {res.failed[0]['reason']}")
    return wall, res.rows, noop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=1, help="D-K iterations per point (1)")
    ap.add_argument("--omega-points", type=int, default=30, help="mu grid points (30)")
    args = ap.parse_args()
    spec = spec_from_dict(
        {
            "base": {"k_real": True},
            "axes": {"alpha": [0.1, 0.2], "k_e_max": [10000, 25000, 50000, 100000]},
            "design": {
                "iterations": args.iterations,
                "omega": [0.01, 1e5, args.omega_points],
                "order": 12,
                "disturbance": "human",
            },
        },
        "bench_sweep",
    )
    points = len(spec.points())
    print(
        f"grid: {points} points, {args.iterations} D-K iteration(s), "
        f"{args.omega_points} frequencies, complex mu, order 12"
    )
    results = {}
    for workers in (1, 2):
        wall, rows, noop = run(spec, workers)
        secs = [r["seconds"] for r in rows]
        cpu = [r["cpu_seconds"] for r in rows]
        results[workers] = (wall, secs, noop)
        print(
            f"{workers} worker(s): wall {wall:.1f} s; per point {statistics.mean(secs):.1f} s "
            f"mean ({min(secs):.1f}-{max(secs):.1f}), CPU {statistics.mean(cpu):.1f} s mean; "
            f"empty tasks {1e3 * noop:.2f} ms each"
        )
    w1, s1, noop1 = results[1]
    w2, s2, _ = results[2]
    overhead = (w1 - sum(s1)) / points
    ratio = w1 / w2
    print(f"sweep overhead per point (1 worker: wall - sum of point seconds): {overhead:.3f} s")
    print(
        f"2-worker scheduling efficiency: sum of point seconds {sum(s2):.1f} s / 2 = "
        f"{sum(s2) / 2:.1f} s, wall {w2:.1f} s ({100 * sum(s2) / 2 / w2:.0f} %); per-point "
        f"wall {statistics.mean(s2) / statistics.mean(s1):.2f}x the 1-worker run's "
        "(>1: the two workers did not get two free cores)"
    )
    try:
        print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    except OSError:
        pass
    verdict = "PASS" if ratio >= TARGET else "FAIL"
    print(f"TARGET 2 workers vs 1 >= {TARGET}x: {ratio:.2f}x {verdict}")


if __name__ == "__main__":
    main()
