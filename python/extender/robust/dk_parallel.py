"""The start phase of :func:`extender.robust.dk.musyn` in worker processes (``use_parallel``).

What it is for: musyn's start chains (``starts``) are independent D-K runs until the best
one is chosen, so they can run at once. The first chain runs in the calling process; the
others go to a ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method
(a fresh interpreter: no forked BLAS thread pools or locks), at most one worker per other
core. Each worker steps its chains exactly as the serial loop does (the same function,
:func:`extender.robust.dk._advance`, on the same pickled chain) with BLAS on one thread
(:func:`extender.blas.single_threaded`), and sends the chain back; the chosen chain then
continues in the calling process. The numbers are the serial run's to the bit
(tests/test_dk_parallel.py compares the controller matrices).

**The numerics environment.** A spawned interpreter loads OpenBLAS, numpy and libm again,
and they read their CPU-dispatch variables (:data:`extender.reproducible.PINNED`) as they
load: a worker computes like its parent only if it starts with the parent's values.
``spawn`` passes the parent's ``os.environ``; each worker also receives the parent's
values explicitly and refuses to run (``RuntimeError``) when its own differ, so a parent
that changed ``os.environ`` after loading its libraries cannot silently get other bits.

**The cost.** Each worker imports the toolbox (python-control brings scipy.signal and
matplotlib): ~2 s of CPU on the development machine, about as long as the whole start
phase of Skogestad & Postlethwaite's p325 (benches/bench_hinfstruct.py part 3). So it is
off by default (as MATLAB's ``musynOptions('UseParallel', false)``; dkpy runs its μ-steps
on every core by default) and pays off for problems whose chains take longer than that.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from ..blas import single_threaded
from ..reproducible import PINNED, SWITCH

__all__ = ["check_picklable", "numerics_environment", "run_parallel", "start_phase"]

C = TypeVar("C")

#: The variables a worker must share with its parent: the CPU-dispatch pins, the pinning
#: switch and BLAS's thread count (read once, when each library loads).
NUMERICS_VARIABLES = (*PINNED, SWITCH, "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def numerics_environment() -> dict[str, str | None]:
    """This process's values of :data:`NUMERICS_VARIABLES` (None where unset).

    Examples
    --------
    >>> env = numerics_environment()
    >>> sorted(env) == sorted(NUMERICS_VARIABLES)
    True
    """
    return {k: os.environ.get(k) for k in NUMERICS_VARIABLES}


@single_threaded
def _advance_in_worker(
    advance: Callable[[C, int, Any, bool], None], chain: C, upto: int,
    parent_env: dict[str, str | None],
) -> C:  # fmt: skip
    """``advance(chain, upto)`` in a worker, after checking that the worker computes in
    its parent's numerics environment; returns the advanced chain."""
    own = numerics_environment()
    if own != parent_env:
        diff = {k: (parent_env.get(k), own.get(k)) for k in own if own[k] != parent_env.get(k)}
        raise RuntimeError(
            f"musyn worker started with other numerics variables than its parent "
            f"(parent, worker): {diff}; its results would not be the serial run's"
        )
    advance(chain, upto, None, False)
    return chain


def check_picklable(obj: object, what: str) -> None:
    """A ``ValueError`` naming ``what`` when ``obj`` cannot be sent to a worker."""
    try:
        pickle.dumps(obj)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise ValueError(
            f"use_parallel=True: {what} cannot be sent to a worker process ({exc}); "
            "expected module-level functions for accept and score, or use_parallel=False"
        ) from None


def run_parallel(
    chains: Sequence[C], upto: int, advance: Callable[[C, int, Any, bool], None],
    on_done: Callable[[C], None] | None = None,
) -> list[C]:  # fmt: skip
    """Every chain advanced to ``upto`` iterations: ``chains[0]`` in this process, the
    others in spawned worker processes (at most ``os.cpu_count() - 1``, at least 1).

    Returns the advanced chains in the given order (the workers' are copies: the chain
    objects given are not changed, except ``chains[0]``). ``on_done(chain)`` is called
    in this process as each chain finishes (a progress bar's tick).
    """
    rest = list(chains[1:])
    if not rest:
        advance(chains[0], upto, None, False)
        return list(chains)
    env = numerics_environment()
    workers = max(1, min(len(rest), (os.cpu_count() or 2) - 1))
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(_advance_in_worker, advance, ch, upto, env) for ch in rest]
        advance(chains[0], upto, None, False)  # while the workers run the others
        if on_done is not None:
            on_done(chains[0])
        done = []
        for fut in futures:
            ch = fut.result()
            if on_done is not None:
                on_done(ch)
            done.append(ch)
    return [chains[0], *done]


def start_phase(chains: list[Any], probe: int, advance: Callable[..., None], bar: Any) -> list[Any]:
    """musyn's start phase with ``use_parallel``: every chain (a ``robust.dk._Chain``) to
    ``probe`` iterations by :func:`run_parallel`, the same chains to the bit as the serial
    loop gives; ``bar`` (tqdm or None) ticks once per iteration as a chain comes back."""
    check_picklable(chains[1], "accept, score or structure")
    before = {ch.start: min(len(ch.history), probe) for ch in chains}  # starts: distinct

    def tick(ch: Any) -> None:
        if bar is not None:
            bar.update(min(len(ch.history), probe) - before[ch.start])
            bar.set_postfix({"start": f"{ch.start:g}", "mu": f"{ch.rank(probe)[1]:.4f}"})

    return run_parallel(chains, probe, advance, tick)
