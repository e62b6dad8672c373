"""The paper's sweep figure: achievable performance against the stiffness range.

:func:`write_outputs` is the engine's ``outputs`` hook (``DIR/frontier.png``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ...sweeps import Point, SweepSpec

__all__ = ["write_frontier_png", "write_outputs"]


def _label(v: Any) -> Any:
    """An axis value in a legend: tuples (coefficient axes) as JSON text, the rest as is."""
    if isinstance(v, tuple | list):
        return json.dumps(list(v))
    return v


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
        label = (r["_alpha"], *(_label(r[a]) for a in others))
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


def write_outputs(
    out: Path, rows: list[dict[str, Any]], points: list[Point], spec: SweepSpec
) -> dict[str, Path]:
    """The engine's ``outputs`` hook: ``out/frontier.png`` from every row.

    Each row gets its problem's α, k_n (N/m) and k_percent (%) as ``_alpha``, ``_k_n``,
    ``_k_percent`` (from the point's parameters), for the axes that are not in the file.
    """
    plot_rows = [
        r | {"_alpha": pt.params["alpha"], "_k_n": pt.params["k_n"],
             "_k_percent": pt.params["k_percent"]}
        for r, pt in zip(rows, points, strict=True)
    ]  # fmt: skip
    path = write_frontier_png(
        out / "frontier.png", plot_rows, list(spec.axes), spec.options["mode"]
    )
    return {"frontier.png": path}
