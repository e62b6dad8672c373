"""Running a sweep on Dask: the cluster, the progress bar, resuming, and what is stored.

Layout of the output directory ``DIR``::

    DIR/spec.json                  the sweep as parsed (provenance)
    DIR/points/<key>/result.json   one point's row and detail: written last, so its
                                   presence means the point is done
    DIR/points/<key>/<files>       the files the point function returned (the paper's:
                                   controller_{full,reduced}.json, design.json)
    DIR/results.csv (+ results.parquet with pyarrow), and the point module's own
    outputs (the paper's: DIR/frontier.png)

A re-run reads ``result.json`` of every point whose key it finds and submits only the
others; with nothing left it does not even start a cluster.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..fileio import atomic_write_text
from .output import write_tables
from .spec import Point, SweepSpec, _version, load_spec

__all__ = ["SweepResult", "StoredResultWarning", "sweep", "BLAS_ENV"]


class StoredResultWarning(UserWarning):
    """A stored ``result.json`` was refused (unreadable, malformed, or another point's):
    the point is recomputed; the message names the file and the field."""


#: Environment of the local workers: one BLAS/OpenMP thread each (one worker process per
#: core; a point's matrices are small, and threads only contend on a busy machine).
#: The point itself also pins BLAS with threadpoolctl, which covers external workers.
BLAS_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class SweepResult:
    """What :func:`sweep` did.

    Attributes
    ----------
    rows : list of dict
        One per point, in grid order (the rows of results.csv).
    out : Path
        The output directory.
    computed, reused : int
        Points computed in this run, and points found done and not recomputed.
    files : dict of str to Path
        results.csv, results.parquet (if written), and the point module's outputs (the
        paper's frontier.png).
    wall_seconds : float
        Wall time of this run, s.
    """

    rows: list[dict[str, Any]]
    out: Path
    computed: int = 0
    reused: int = 0
    files: dict[str, Path] = field(default_factory=dict)
    wall_seconds: float = 0.0

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows whose status is not ``ok``."""
        return [r for r in self.rows if r.get("status") != "ok"]


def _task(spec: SweepSpec, point: Point) -> dict[str, Any]:
    """What a worker receives for ``point`` (:func:`~extender.sweeps.point.run_point`)."""
    return {"key": point.key, "point": spec.point, "params": point.params, "options": spec.options}


def _load_done(pdir: Path, retry_failed: bool) -> dict[str, Any] | None:
    """The stored result of the point whose directory is ``pdir``, or None to compute it.

    Why every field is checked: the rows are built from these files, so a file edited,
    truncated, swapped with another point's or written by another tool must never give a
    traceback or a wrong row. A refused file is treated as not done (recomputed, and
    overwritten) with a :class:`StoredResultWarning` naming the file and the field.
    """
    path = pdir / "result.json"
    if not path.exists():
        return None
    try:
        stored = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        _refused(path, f"is not readable JSON ({type(err).__name__}: {err})")
        return None
    problem = _stored_problem(stored, pdir.name)
    if problem is not None:
        _refused(path, problem)
        return None
    if retry_failed and stored["row"]["status"] != "ok":
        return None
    return stored


def _refused(path: Path, problem: str) -> None:
    warnings.warn(f"{path}: {problem}; recomputing the point", StoredResultWarning, stacklevel=3)


def _stored_problem(stored: Any, key: str) -> str | None:
    """What is wrong with a parsed result.json of the point ``key`` (None: nothing)."""
    if not isinstance(stored, dict):
        return f"is a JSON {type(stored).__name__}; expected an object with 'row' and 'detail'"
    for name in ("row", "detail"):
        if not isinstance(stored.get(name), dict):
            value = stored.get(name, "missing")
            return f"field {name!r} is {value!r:.80}; expected a JSON object"
    row = stored["row"]
    if row.get("key") != key:
        # the stored key overrode the directory's in the rows: a swapped file gave
        # another point's results under this point's parameters
        return (
            f"field 'row.key' is {row.get('key')!r:.80}; expected {key!r}, the key of its "
            "directory (the file belongs to another point)"
        )
    if not isinstance(row.get("status"), str):
        return f"field 'row.status' is {row.get('status', 'missing')!r:.80}; expected a string"
    if not isinstance(row.get("reason", ""), str):
        return f"field 'row.reason' is {row['reason']!r:.80}; expected a string"
    for name in ("seconds", "cpu_seconds"):
        v = row.get(name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            return f"field 'row.{name}' is {v!r:.80}; expected a number of seconds or null"
    for name, v in row.items():
        if not _cell(v):
            return f"field 'row.{name}' is {v!r:.80}; expected a number, a string, a bool or null"
    return None


def _cell(v: Any) -> bool:
    """A value a results.csv cell can hold: a JSON scalar, or a list of them (a tuple
    parameter)."""
    if v is None or isinstance(v, str | int | float | bool):
        return True
    return isinstance(v, list) and all(
        x is None or isinstance(x, str | int | float | bool) for x in v
    )


def _store(pdir: Path, result: dict[str, Any]) -> None:
    """Write a point's files, then result.json (last: it marks the point done)."""
    pdir.mkdir(parents=True, exist_ok=True)
    for name, text in result["files"].items():
        atomic_write_text(pdir / name, text)
    doc = {"row": result["row"], "detail": result["detail"]}
    atomic_write_text(pdir / "result.json", json.dumps(doc, indent=1, default=_json_default))


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """(client, cluster-or-None): connect to ``scheduler`` or start a LocalCluster."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ModuleNotFoundError(
            "extender sweep runs on Dask (dask.distributed); install the sweep extra: "
            "pip install 'extender[sweep]'",
            name="distributed",
        ) from None
    if scheduler is not None:
        if workers is not None:
            raise ValueError(
                f"workers = {workers!r} with scheduler = {scheduler!r}: expected one of them "
                "(workers sizes a local cluster; an external cluster has its own)"
            )
        return Client(scheduler), None
    n = (os.cpu_count() or 1) if workers is None else workers
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"workers = {workers!r}: expected an integer >= 1 (worker processes)")
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,  # one single-threaded worker process per core
        processes=True,
        # the scheduler's HTTP server on a free loopback port: never 8787 taken by another
        # cluster (a warning), never on every interface
        dashboard_address="127.0.0.1:0",
        env=BLAS_ENV,
    )
    return Client(cluster), cluster


class _Progress:
    """tqdm bar of points done, with the running count in its postfix."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, desc="sweep", unit="point")

    def update(self, done: int, running: int, failed: int) -> None:
        if self.bar is None:
            return
        self.bar.update(done)
        self.bar.set_postfix(running=running, failed=failed, refresh=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _running(client: Any, keys: set[str]) -> int:
    """Points executing now: ours among each worker's processing set, capped by its threads."""
    try:
        processing = client.processing()
        nthreads = client.nthreads()
    except Exception:  # noqa: BLE001 - the bar's count is cosmetic; never fail a sweep on it
        return 0
    return sum(
        min(sum(1 for k in ks if k in keys), nthreads.get(w, 1)) for w, ks in processing.items()
    )


def _compute(
    client: Any,
    spec: SweepSpec,
    todo: list[Point],
    pdirs: dict[str, Path],
    stored: dict[str, dict[str, Any]],
    bar: _Progress,
    on_submit: Callable[[dict[str, Any]], None] | None,
) -> None:
    from distributed import as_completed

    from .point import run_point

    futures = {}
    for pt in todo:
        # the key names the task on the scheduler: the same point is one task
        fut = client.submit(run_point, _task(spec, pt), key=f"extender-point-{pt.key}")
        futures[fut] = pt
    if on_submit is not None:
        on_submit({"keys": [f.key for f in futures], "client": client})
    ours = {f.key for f in futures}
    ac = as_completed(futures)
    failed = 0
    last_poll = 0.0
    while not ac.is_empty():
        batch = ac.next_batch(block=False) if ac.has_ready() else []
        for fut in batch:
            pt = futures[fut]
            try:
                result = fut.result()
            except Exception as err:  # noqa: BLE001 - e.g. KilledWorker after 3 worker deaths
                result = {
                    "row": {"key": pt.key, "status": "failed", "seconds": math.nan,
                            "reason": f"{type(err).__name__}: {err}".replace("\n", " ")[:500]},
                    "files": {}, "detail": {},
                }  # fmt: skip
            failed += result["row"]["status"] != "ok"
            _store(pdirs[pt.key], result)
            stored[pt.key] = {"row": result["row"], "detail": result["detail"]}
            ours.discard(fut.key)
        now = time.monotonic()
        if batch or now - last_poll > 1.0:
            bar.update(len(batch), _running(client, ours), failed)
            last_poll = now
        if not batch:
            time.sleep(0.1)


def _rows(spec: SweepSpec, points: list[Point], stored: dict[str, dict[str, Any]]) -> list[dict]:
    rows = []
    constants = spec.columns()
    for pt in points:
        r = dict(stored[pt.key]["row"])
        # the stored key equals the directory's (checked on load), so it cannot override
        rows.append({"index": pt.index, "key": pt.key, **constants, **pt.axes, **r})
    return rows


def sweep(
    config: str | os.PathLike[str] | SweepSpec,
    out: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    on_submit: Callable[[dict[str, Any]], None] | None = None,
) -> SweepResult:
    """Run a sweep on Dask and write its results under ``out``.

    Every point not already stored under ``out/points/<key>/`` runs the sweep file's point
    function on a worker (the paper's design, grid or frontier, when the file names none).

    Parameters
    ----------
    config : path or SweepSpec
        The sweep TOML (:func:`~extender.sweeps.spec.load_spec`) or a parsed spec.
    out : path
        Output directory (created); see the module docstring for its layout.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``); default: a
        ``LocalCluster`` of ``workers`` single-threaded worker processes.
    workers : int, optional
        Size of the local cluster (default: one per core).
    progress : bool
        A tqdm bar of points done, with the running count.
    retry_failed : bool
        Recompute points stored as failed (by default a stored failure counts as done:
        a re-run recomputes nothing).
    on_submit : callable, optional
        Called with ``{"keys": task keys, "client": the Dask client}`` once the points are
        submitted (for tests and monitoring).

    Returns
    -------
    SweepResult

    Examples
    --------
    >>> import extender  # doctest: +SKIP
    >>> res = extender.sweep("examples/sweep_small.toml", "out/sweep")  # doctest: +SKIP
    >>> res.computed + res.reused == len(res.rows)  # doctest: +SKIP
    True
    """
    t0 = time.perf_counter()
    spec = config if isinstance(config, SweepSpec) else load_spec(config)
    out = Path(out)
    points = spec.points()
    pdirs = {pt.key: out / "points" / pt.key for pt in points}
    (out / "points").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "spec.json", json.dumps(_spec_doc(spec, points), indent=1))
    stored: dict[str, dict[str, Any]] = {}
    for pt in points:
        done = _load_done(pdirs[pt.key], retry_failed)
        if done is not None:
            stored[pt.key] = done
    todo = [pt for pt in points if pt.key not in stored]
    reused = len(points) - len(todo)
    if todo:
        bar = _Progress(len(points), reused, progress)
        client, cluster = _client(scheduler, workers)
        try:
            _compute(client, spec, todo, pdirs, stored, bar, on_submit)
        finally:
            bar.close()
            client.close()
            if cluster is not None:
                cluster.close()
    elif progress:
        print(f"sweep: all {len(points)} points done in {out}; nothing to compute", file=sys.stderr)
    rows = _rows(spec, points, stored)
    first = list(spec.columns())
    files = {p.name: p for p in write_tables(out, rows, list(spec.axes), first=first)}
    if spec.hooks.outputs is not None:
        files.update(spec.hooks.outputs(out, rows, points, spec))
    return SweepResult(
        rows=rows,
        out=out,
        computed=len(todo),
        reused=reused,
        files=files,
        wall_seconds=time.perf_counter() - t0,
    )


def _spec_doc(spec: SweepSpec, points: list[Point]) -> dict[str, Any]:
    return {
        "source": spec.source,
        "point": spec.point,
        "version": _version(),
        "base": {k: list(v) if isinstance(v, tuple) else v for k, v in spec.base.items()},
        "axes": {
            k: [list(x) if isinstance(x, tuple) else x for x in v] for k, v in spec.axes.items()
        },
        "options": spec.options,
        "points": [{"index": p.index, "key": p.key} for p in points],
    }
