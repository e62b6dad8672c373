"""What a sweep writes: results.csv (and results.parquet with pyarrow) and frontier.png."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..fileio import atomic_write_text

__all__ = ["COLUMNS_FIRST", "COLUMNS_LAST", "write_frontier_png", "write_tables"]

#: Columns that open and close every row; the axes follow the first, results the axes.
COLUMNS_FIRST = ("index", "key", "mode", "status", "reason")
COLUMNS_LAST = ("seconds", "cpu_seconds", "worker", "worker_address", "host")


def _cell(v: Any) -> Any:
    """A CSV/Parquet cell: tuples (coefficient axes) as JSON text, the rest as is."""
    if isinstance(v, tuple | list):
        return json.dumps(list(v))
    return v


def columns(rows: Sequence[dict[str, Any]], axes: Sequence[str]) -> list[str]:
    """Column order: :data:`COLUMNS_FIRST`, the axes, results (first-seen order), the rest."""
    fixed = set(COLUMNS_FIRST) | set(axes) | set(COLUMNS_LAST)
    middle: list[str] = []
    for r in rows:
        middle += [k for k in r if k not in fixed and k not in middle]
    return [*COLUMNS_FIRST, *axes, *middle, *COLUMNS_LAST]


def write_tables(out: Path, rows: Sequence[dict[str, Any]], axes: Sequence[str]) -> list[Path]:
    """Write ``results.csv`` (always) and ``results.parquet`` (when pyarrow imports).

    A failed row leaves its result cells empty in the CSV and null in Parquet.
    """
    cols = columns(rows, axes)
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


def _k_e_max(row: dict[str, Any]) -> float:
    """The environment's upper stiffness of a row's problem, N/m: k_n (1 + k_percent/100)."""
    if "k_e_max" in row:
        return float(row["k_e_max"])
    return float(row["_k_n"]) * (1 + float(row["_k_percent"]) / 100)


def write_frontier_png(
    path: Path, rows: Sequence[dict[str, Any]], axes: Sequence[str], mode: str
) -> Path:
    """Achievable performance against k_e_max, one curve per α (and per other axis value).

    Frontier mode: the DC error level μ < 1 guarantees at the best scale s,
    100 / (s |W_pf(0)|) %, with the paper's choice (0 … 25 000 N/m at 10 %) marked;
    grid mode: μ's upper bound with the μ = 1 line. Below: the linear spring and wire
    errors of the design shown. Rows are the sweep's (``_alpha``, ``_k_n``,
    ``_k_percent`` carry each point's problem values when they are not axes).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    others = [a for a in axes if a not in ("alpha", "k_e_max", "k_n", "k_percent")]
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in ok:
        label = (r["_alpha"], *(_cell(r[a]) for a in others))
        groups.setdefault(label, []).append(r)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    for label, rs in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0]))):
        rs = sorted(rs, key=_k_e_max)
        x = [_k_e_max(r) / 1000 for r in rs]
        name = f"α = {label[0]:g}" + "".join(
            f", {a} = {v}" for a, v in zip(others, label[1:], strict=True)
        )
        if mode == "frontier":
            y = [100 * r["performance_bound"] for r in rs]
        else:
            y = [r["mu_upper"] for r in rs]
        (line,) = top.plot(x, y, "o-", label=name)
        for kind, style in (("spring", "-"), ("wire", "--")):
            bottom.plot(
                x,
                [100 * r[f"{kind}_error_linear"] for r in rs],
                style,
                marker="o",
                color=line.get_color(),
                label=f"{kind}, {name}",
            )
    if mode == "frontier":
        top.plot([25.0], [10.0], "k*", ms=14, label="paper: 0-25 kN/m at 10 %")
        top.set_ylabel("guaranteed DC error 100/(s |W_pf(0)|), %")
        top.set_title("Achievable performance (largest s with μ < 1)")
        finite = [v for r in ok if math.isfinite(v := r["performance_bound"]) and v > 0]
        if finite and max(finite) / min(finite) > 20:
            top.set_yscale("log")
    else:
        top.axhline(1.0, color="k", lw=0.8)
        top.set_ylabel("μ upper bound")
        top.set_title("Robust performance of each design (μ < 1: met)")
    bottom.axhline(10.0, color="k", lw=0.8)
    bottom.set_ylabel("linear error at the intention, %")
    bottom.set_xlabel("k_e_max, kN/m (environment stiffness range 0 … k_e_max)")
    top.legend(fontsize=8)
    bottom.legend(fontsize=7, ncol=2)
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
