"""The generalized plant's arguments of ``musyn``: an UncertainPlant, or (P, blk, nmeas, ncon).

What it is for: MATLAB's ``musyn(P, nmeas, ncon)`` takes an uncertain model, whose
uncertainty blocks come from the model itself; the exogenous channels that remain (inputs
that are not controls, outputs that are not measurements) form the performance block,
which is appended last, as a full complex block ``[n_w, n_z]``. The explicit form
``musyn(P, blk, nmeas, ncon)`` stays; there a ``blk`` whose sizes do not cover P's
channels is refused with the block that would complete it.

Channel order (docs/conventions.md): P's inputs are [w_Δ (blk order), w_perf, u] and its
outputs [z_Δ (blk order), z_perf, y], u the last ``ncon`` inputs, y the last ``nmeas``
outputs. Δ_perf maps z_perf to w_perf, so its mussv entry is ``[n_w, n_z]`` with n_w the
number of performance inputs.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any

import control
import numpy as np

from ..uncertain import UncertainPlant
from . import systems
from .mu import parse_blk

__all__ = ["check_prerequisites", "musyn_arguments", "performance_block"]


def _count(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"musyn: {what} = {value!r}; expected an integer >= 1")
    return int(value)


def performance_block(P: control.StateSpace, blk: Any, nmeas: int, ncon: int) -> list[int]:
    """The ``[n_w, n_z]`` full block that completes ``blk`` on P's exogenous channels.

    Examples
    --------
    >>> import control, numpy as np
    >>> P = control.ss([], [], [], np.zeros((4, 3)))        # w_Δ, w_perf, u → z_Δ, 2 z, y
    >>> performance_block(P, [[1, 0]], 1, 1)
    [1, 2]
    """
    s = parse_blk(blk)
    return [
        int(P.ninputs - ncon - int(s.rows.sum())),
        int(P.noutputs - nmeas - int(s.cols.sum())),
    ]


def musyn_arguments(
    P: Any, blk: Any, nmeas: Any, ncon: Any
) -> tuple[control.StateSpace, np.ndarray, int, int]:
    """Normalise musyn's leading arguments to (P as StateSpace, full blk, nmeas, ncon).

    ``musyn(usys, nmeas, ncon)``: ``usys`` an :class:`~extender.uncertain.UncertainPlant`;
    the arguments arrive here as (usys, nmeas, ncon, None). ``musyn(P, blk, nmeas, ncon)``
    with P a StateSpace, TransferFunction or (A, B, C, D) tuple: blk must cover every
    channel of P that is not a control or a measurement.

    Raises
    ------
    ValueError
        Counts that are not positive integers, a ``blk`` that does not cover P's channels
        ("append the performance block [[n_w, n_z]]"), or more blocks than channels.

    Examples
    --------
    >>> import control, numpy as np
    >>> P = control.ss([[-1.0]], [[0, 1.0, 0, 1.0]], [[0.5], [1.0], [-1.0]],
    ...                [[0, 0, 0, 0], [0, 0, 0, 0.1], [0, -1.0, 0.01, 0]])
    >>> musyn_arguments(P, [[1, 1]], 1, 1)
    Traceback (most recent call last):
    ...
    ValueError: musyn: blk = [[1, 1]] covers 1 of P's 3 exogenous inputs and 1 of its 2 exogenous outputs; append the performance block [[2, 1]] (blk = [[1, 1], [2, 1]])
    """  # noqa: E501
    if isinstance(P, UncertainPlant):
        if ncon is not None:
            raise ValueError(
                "musyn: with an UncertainPlant the call is musyn(usys, nmeas, ncon): the "
                "uncertainty blocks come from usys and the performance block is appended; "
                "for an explicit blk pass usys.P"
            )
        nmeas_i, ncon_i = _count(blk, "nmeas"), _count(nmeas, "ncon")
        Pss = systems.as_system(P.P, "musyn: usys.P", allow_frd=False)
        nin, nout = Pss.ninputs - P.nw - ncon_i, Pss.noutputs - P.nz - nmeas_i
        if nin < 1 or nout < 1:
            raise ValueError(
                f"musyn: usys has {Pss.ninputs - P.nw} external inputs and "
                f"{Pss.noutputs - P.nz} external outputs; with ncon = {ncon_i} and "
                f"nmeas = {nmeas_i} no performance channel is left (expected at least one "
                "exogenous input and one error output)"
            )
        full = np.vstack([P.blk, [[nin, nout]]]).astype(int)
        return Pss, full, nmeas_i, ncon_i
    if ncon is None:
        raise ValueError(
            f"musyn: P is {type(P).__name__}; the call is musyn(P, blk, nmeas, ncon) "
            "(musyn(usys, nmeas, ncon) needs an extender.uncertain.UncertainPlant)"
        )
    Pss = systems.as_system(P, "musyn: P", allow_frd=False)
    nmeas_i, ncon_i = _count(nmeas, "nmeas"), _count(ncon, "ncon")
    s = parse_blk(blk)
    nw, nz = Pss.ninputs - ncon_i, Pss.noutputs - nmeas_i
    rows, cols = int(s.rows.sum()), int(s.cols.sum())
    if (rows, cols) != (nw, nz):
        if rows < nw and cols < nz:
            perf = [nw - rows, nz - cols]
            raise ValueError(
                f"musyn: blk = {s.blk.tolist()} covers {rows} of P's {nw} exogenous inputs "
                f"and {cols} of its {nz} exogenous outputs; append the performance block "
                f"[{perf}] (blk = {s.blk.tolist() + [perf]})"
            )
        raise ValueError(
            f"musyn: blk = {s.blk.tolist()} needs {rows} exogenous inputs and {cols} "
            f"exogenous outputs, but P (with ncon = {ncon_i}, nmeas = {nmeas_i}) has {nw} "
            f"and {nz}; expected the uncertainty blocks then the performance block, "
            "covering every channel of P except u and y"
        )
    return Pss, s.blk, nmeas_i, ncon_i


def check_prerequisites(
    blk: Any, *, mixed: bool, gscales: bool, checkpoint: str | os.PathLike[str] | None
) -> None:
    """Fail before any work on what would otherwise fail after the first K-step.

    D-G-K (``mixed=True`` with ``gscales`` and a real block) needs the optional ``dgk``
    extra (cvxpy, clarabel); a checkpoint needs an existing directory to be written in.

    Examples
    --------
    >>> check_prerequisites([[1, 0], [1, 1]], mixed=False, gscales=True,
    ...                     checkpoint="/nonexistent-dir/dk.json")
    Traceback (most recent call last):
    ...
    ValueError: checkpoint = '/nonexistent-dir/dk.json': the directory /nonexistent-dir does not exist; create it first (musyn writes the checkpoint after every iteration)
    """  # noqa: E501
    if checkpoint is not None:
        parent = Path(checkpoint).expanduser().resolve().parent
        if not parent.is_dir():
            raise ValueError(
                f"checkpoint = {os.fspath(checkpoint)!r}: the directory {parent} does not "
                "exist; create it first (musyn writes the checkpoint after every iteration)"
            )
    if mixed and gscales and np.any(np.asarray(blk).reshape(-1, 2)[:, 0] < 0):
        missing = [m for m in ("cvxpy", "clarabel") if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(
                f"mixed=True (D-G-K) needs {' and '.join(missing)}, not installed: "
                "pip install 'extender[dgk]' (or pass gscales=False for D-K with the "
                "mixed bound's D only)"
            )
