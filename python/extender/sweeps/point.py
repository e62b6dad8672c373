"""One sweep point, computed on a worker: the point function, timed, pinned, never raising.

:func:`run_point` is what the Dask workers run. It takes plain data (the point's key, the
point function's name, its parameters and the options), imports the function by name
on the worker (:func:`~extender.sweeps.spec.resolve_point`), and returns plain data: the
row of results and the text of the point's files, which the client writes under
``DIR/points/<key>/``. Workers therefore need no shared filesystem with the client, as
on a cluster whose nodes each have their own disk. It never raises: a failure, of the
function or of its answer, is a row with ``status = "failed"`` and the reason.

BLAS is pinned to one thread around the call (threadpoolctl, whatever the worker's
environment says): the points of a sweep are many small computations, and one thread
per worker process makes every worker compute alike.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from typing import Any

from .spec import resolve_point

__all__ = ["echo", "run_point"]


def _worker_identity() -> tuple[str, str]:
    """(name, address) of the Dask worker running this, or the process for a local call."""
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.name), str(w.address)
    except (ImportError, ValueError):
        return f"local-{os.getpid()}", f"pid://{socket.gethostname()}/{os.getpid()}"


def echo(params: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The simplest point function: its row is its parameters (a dry run of a grid).

    Parameters
    ----------
    params : dict
        The point's parameters.
    options : dict
        The sweep's options (unused).

    Returns
    -------
    dict
        ``{"row": params, "files": {}, "detail": {}}``.

    Examples
    --------
    >>> echo({"x": 2.0}, {})
    {'row': {'x': 2.0}, 'files': {}, 'detail': {}}
    """
    return {"row": dict(params), "files": {}, "detail": {}}


def _checked(out: object) -> tuple[dict[str, Any], dict[str, str], dict[str, Any]]:
    """(row, files, detail) of a point function's answer, or TypeError saying what is off."""
    if not (isinstance(out, dict) and isinstance(out.get("row"), dict)):
        raise TypeError(
            f"the point function returned {type(out).__name__}; expected a dict with a "
            "'row' dict (and optional 'files' name -> text, 'detail' dict)"
        )
    files = out.get("files") or {}
    if not (
        isinstance(files, dict)
        and all(isinstance(k, str) and isinstance(v, str) for k, v in files.items())
    ):
        raise TypeError("the point function's 'files' is not a dict of file name -> text")
    bad = [k for k in files if not k or "/" in k or "\\" in k or k.startswith(".")]
    if bad or "result.json" in files:
        raise TypeError(
            f"the point function's files {sorted(bad or ['result.json'])} are not plain "
            "file names (no folder, not hidden, not result.json)"
        )
    detail = out.get("detail") or {}
    if not isinstance(detail, dict):
        raise TypeError("the point function's 'detail' is not a dict")
    return out["row"], files, detail


def run_point(task: dict[str, Any]) -> dict[str, Any]:
    """Compute one point; never raises.

    Parameters
    ----------
    task : dict
        ``key`` (the point's key), ``point`` (``"module:function"``), ``params`` and
        ``options`` (what the function receives).

    Returns
    -------
    dict
        ``row``: the key, the worker's name and address and the host, then the
        function's row, then ``status`` (``"ok"`` unless the function said otherwise,
        ``"failed"`` on an exception), ``reason``, ``seconds`` and ``cpu_seconds`` (wall
        and CPU time of the point, s); ``files`` (file name → text, as the function
        gave them; empty on an exception);
        ``detail`` (the function's, and the traceback on failure).
    """
    from threadpoolctl import threadpool_limits

    t0, c0 = time.perf_counter(), time.process_time()
    name, address = _worker_identity()
    row: dict[str, Any] = {"key": task["key"], "worker": name, "worker_address": address}
    row["host"] = socket.gethostname()
    files: dict[str, str] = {}
    detail: dict[str, Any] = {}
    try:
        fn, _ = resolve_point(task["point"])
        # small matrices: one BLAS thread is faster and makes every worker compute alike
        with threadpool_limits(limits=1, user_api="blas"):
            out = fn(dict(task["params"]), dict(task["options"]))
        got, files, detail = _checked(out)
        row.update(got)
        row["key"] = task["key"]  # the engine's, whatever the function wrote
        row.setdefault("status", "ok")
        row.setdefault("reason", "")
    except Exception as err:  # noqa: BLE001 - a failed point is recorded, never fatal
        files = {}
        row["status"] = "failed"
        row["reason"] = f"{type(err).__name__}: {err}".replace("\n", " ")[:500]
        detail = {**detail, "traceback": traceback.format_exc()}
    row["seconds"] = time.perf_counter() - t0
    # CPU seconds of this process: against ``seconds`` it shows how much of the wall
    # time the point waited for a core (a shared machine), not computed
    row["cpu_seconds"] = time.process_time() - c0
    return {"row": row, "files": files, "detail": detail}
