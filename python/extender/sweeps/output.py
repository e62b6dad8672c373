"""What a sweep writes of its rows: results.csv (and results.parquet with pyarrow).

The point module may add its own files (the paper's frontier.png) through its
``outputs`` hook (:class:`~extender.sweeps.spec.SweepHooks`)."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..fileio import atomic_write_text

__all__ = ["COLUMNS_FIRST", "COLUMNS_LAST", "columns", "write_tables"]

#: Columns that open and close every row; the point module's constant columns follow
#: ``index`` and ``key``, the axes follow the first, results the axes.
COLUMNS_FIRST = ("index", "key", "status", "reason")
COLUMNS_LAST = ("seconds", "cpu_seconds", "worker", "worker_address", "host")


def _cell(v: Any) -> Any:
    """A CSV/Parquet cell: tuples (coefficient axes) as JSON text, the rest as is."""
    if isinstance(v, tuple | list):
        return json.dumps(list(v))
    return v


def columns(
    rows: Sequence[dict[str, Any]], axes: Sequence[str], first: Sequence[str] = ()
) -> list[str]:
    """Column order: ``index``, ``key``, ``first``, ``status``, ``reason``, the axes,
    results (first-seen order), :data:`COLUMNS_LAST`.

    Examples
    --------
    >>> columns([{"index": 0, "key": "k", "y": 1.0, "x": 2}], ["x"], ["mode"])[:7]
    ['index', 'key', 'mode', 'status', 'reason', 'x', 'y']
    """
    head = [*COLUMNS_FIRST[:2], *first, *COLUMNS_FIRST[2:]]
    fixed = set(head) | set(axes) | set(COLUMNS_LAST)
    middle: list[str] = []
    for r in rows:
        middle += [k for k in r if k not in fixed and k not in middle]
    return [*head, *axes, *middle, *COLUMNS_LAST]


def write_tables(
    out: Path, rows: Sequence[dict[str, Any]], axes: Sequence[str], *, first: Sequence[str] = ()
) -> list[Path]:
    """Write ``results.csv`` (always) and ``results.parquet`` (when pyarrow imports).

    Columns in :func:`columns`'s order (``first``: the point module's constant columns).
    A failed row leaves its result cells empty in the CSV and null in Parquet.
    """
    cols = columns(rows, axes, first)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _cell(r.get(c, "")) for c in cols})
    written = [atomic_write_text(out / "results.csv", buf.getvalue())]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pa.Table.from_pylist([{c: _cell(r.get(c)) for c in cols} for r in rows])
    # an exclusively created temporary beside the target, then an atomic rename (a
    # predictable name would follow a planted symlink; see extender.fileio)
    fd, name = tempfile.mkstemp(prefix=".results.parquet.", suffix=".tmp", dir=out)
    os.close(fd)
    try:
        pq.write_table(table, name)
        os.replace(name, out / "results.parquet")
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    written.append(out / "results.parquet")
    return written
