"""The start phase of :func:`extender.robust.dk.musyn` in worker processes (``use_parallel``).

What it is for: musyn's start chains (``starts``) are independent D-K runs until the best
one is chosen, so they can run at once. Each worker steps its chains exactly as the
serial loop does (the same function, :func:`extender.robust.dk._advance`) with BLAS on
one thread (:func:`extender.blas.single_threaded`) and sends them back; the chosen chain
then continues in the calling process. The numbers are the serial run's to the bit
(tests/test_dk_parallel.py compares the controller matrices): which process steps which
chain, and when, changes no chain's arithmetic. So the choice below is about time only.

**Forked workers** (:class:`ForkedChains`, the default where it is safe: see
:func:`parallel_mode`). ``fork`` copies the calling process, its loaded libraries and
their state (the BLAS kernel chosen, the one-thread limit) included, so a worker computes
as its parent does and starts in milliseconds. The calling process steps the first chain
and then takes the next untaken one, as each worker does (a shared counter), so three
chains on two cores take the time of the longest pair, not of one worker running two
(on Skogestad & Postlethwaite's p325: 0.5 + 0.9 + 0.5 s of chains in ~1.0 s). Once no
chain is left to take, a worker steps its last chain on to the end (speculation): if
musyn chooses it, its continuation is done or under way, and meanwhile the calling
process polishes that chain's best iterate so far, kept when it stays the best
(:func:`extender.robust.dk._handed_over`). A worker
that dies without sending its chain back (killed, out of memory) costs time, not the
result: the chains it took are stepped again in the calling process, with a warning.
A fork is only safe where no other thread of this process can hold a lock the child
needs, so the default forks only when this is the process's only thread.

**Spawned workers** (``use_parallel=True`` where forking is not safe). A spawned
interpreter loads OpenBLAS, numpy and libm again, and they read their CPU-dispatch
variables (:data:`extender.reproducible.PINNED`) as they load: a worker computes like its
parent only if it starts with the parent's values. ``spawn`` passes the parent's
``os.environ``; each worker also receives the parent's values explicitly and refuses to
run (``RuntimeError``) when its own differ, so a parent that changed ``os.environ`` after
loading its libraries cannot silently get other bits. Each spawned worker imports the
toolbox (python-control brings scipy.signal and matplotlib): ~2 s of CPU on the
development machine, about as long as the whole start phase of p325; so ``spawn`` is
used only when asked for.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue
import sys
import threading
import traceback
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from ..blas import single_threaded
from ..reproducible import PINNED, SWITCH

__all__ = [
    "ForkedChains",
    "check_picklable",
    "numerics_environment",
    "parallel_mode",
    "run_parallel",
    "start_phase",
    "usable_cpus",
]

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


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one).

    Examples
    --------
    >>> usable_cpus() >= 1
    True
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _fork_is_safe() -> str | None:
    """None where forking workers is safe here, else why not (for the docs and tests)."""
    if "fork" not in multiprocessing.get_all_start_methods() or sys.platform == "darwin":
        # macOS: system frameworks (Accelerate, Objective-C runtime) are not fork-safe,
        # which is why Python's own default there is spawn
        return f"no safe fork on {sys.platform}"
    if usable_cpus() < 2:
        return "one usable CPU"
    if threading.active_count() != 1:
        # another thread may hold a lock (an allocator's, logging's, a library's) that
        # the child, which inherits the lock but not the thread, would wait on for ever
        return f"{threading.active_count()} threads alive in this process"
    if multiprocessing.current_process().daemon:
        return "a daemonic process (it may not have children)"
    return None


def parallel_mode(requested: bool | None, chains: Sequence[Any]) -> str | None:
    """How musyn's start chains run: ``"fork"``, ``"spawn"`` or None (serially, here).

    ``requested`` is ``MusynOptions.use_parallel``: False serial; None (the default) forked
    workers when that is safe (fork exists, two or more usable CPUs, this process runs no
    other thread and is not a daemon) and the chains can be sent back (picklable
    ``accept``, ``score``), else serial; True forked where safe, else spawned, and an
    unpicklable chain is an error. The numbers are the same in every mode.

    Examples
    --------
    >>> parallel_mode(False, ["a", "b"]) is None
    True
    >>> parallel_mode(None, ["only one chain"]) is None
    True
    """
    if requested is False or len(chains) < 2:
        return None
    why_not = _fork_is_safe()
    if requested is None:
        try:
            check_picklable(chains[1], "accept, score or structure")
        except ValueError:
            return None
        return "fork" if why_not is None else None
    check_picklable(chains[1], "accept, score or structure")
    return "fork" if why_not is None else "spawn"


def start_phase(
    chains: list[Any], probe: int, advance: Callable[..., None], bar: Any,
    forked: ForkedChains | None = None,
) -> list[Any]:  # fmt: skip
    """musyn's start phase in workers: every chain (a ``robust.dk._Chain``) to ``probe``
    iterations, by ``forked`` (started before the progress bar: a bar's monitor thread
    would make a later fork unsafe) or else by spawned workers (:func:`run_parallel`);
    the same chains to the bit as the serial loop gives. ``bar`` (tqdm or None) ticks
    once per iteration as a chain comes back."""
    if forked is None:
        check_picklable(chains[1], "accept, score or structure")
    before = {ch.start: min(len(ch.history), probe) for ch in chains}  # starts: distinct

    def tick(ch: Any) -> None:
        if bar is not None:
            bar.update(min(len(ch.history), probe) - before[ch.start])
            bar.set_postfix({"start": f"{ch.start:g}", "mu": f"{ch.rank(probe)[1]:.4f}"})

    if forked is not None:
        return forked.run(tick)
    return run_parallel(chains, probe, advance, tick)


def _take(counter: Any, n: int) -> int | None:
    """The next untaken chain index (shared between the processes), or None."""
    with counter.get_lock():
        i = int(counter.value)
        if i >= n:
            return None
        counter.value = i + 1
    return i


def _error_for_parent(exc: BaseException) -> BaseException:
    """``exc`` if it pickles (the parent raises it as the serial run would), else a
    RuntimeError carrying its traceback."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any failure to pickle means: send the text
        text = "".join(traceback.format_exception(exc))
        return RuntimeError(f"a musyn worker failed:\n{text}")


def _send(out: Any, i: int, final: bool, step: Callable[[], None], chain: Any) -> bool:
    """``step()``, then chain ``i`` pickled (here, so that a pickling failure is reported,
    not lost in the queue's feeder thread) or the error, with this process's id: whether
    it went well."""
    try:
        step()
        out.put((os.getpid(), i, final, pickle.dumps(chain), None))
        return True
    except BaseException as exc:  # noqa: BLE001 - sent to the parent, raised there
        out.put((os.getpid(), i, final, None, _error_for_parent(exc)))
        return False


@single_threaded
def _forked_worker(
    chains: Sequence[Any], upto: int, then: int | None, advance: Callable[..., None],
    counter: Any, out: Any,
) -> None:  # fmt: skip
    """A forked worker's loop: take the next chain, step it to ``upto``, send it back;
    when none is left, step its last chain on to ``then`` (speculation: should the parent
    choose that chain, its continuation is done or under way) and send it again."""
    last = None
    try:
        while (i := _take(counter, len(chains))) is not None:
            if not _send(out, i, False, lambda: advance(chains[i], upto, None, False), chains[i]):
                return
            last = i
        if then is not None and last is not None:
            ch = chains[last]
            _send(out, last, True, lambda: advance(ch, then, None, False), ch)
    finally:
        out.close()
        out.join_thread()  # every message flushed before the process exits


class ForkedChains:
    """Chains stepped to ``upto`` iterations by forked workers and this process.

    Made (the workers forked, at most ``usable_cpus() - 1`` and one fewer than the
    chains) when constructed; :meth:`run` steps chain 0 here, then any chain not yet taken,
    and collects the workers' chains. With ``then``, each worker, once no chain is left
    to take, steps its last chain on to ``then`` iterations, and :meth:`finish` hands that
    copy over if the caller chooses that chain. :meth:`close` (or leaving a ``with``
    block) ends the workers. Use it only where :func:`parallel_mode` says ``"fork"``.

    Examples
    --------
    >>> def advance(ch, upto, bar, label):
    ...     ch.extend(range(len(ch), upto))
    >>> if parallel_mode(None, [[], []]) == "fork":
    ...     with ForkedChains([[], [0]], 3, advance) as fc:
    ...         done = fc.run()
    ... else:
    ...     done = [[0, 1, 2], [0, 1, 2]]
    >>> done
    [[0, 1, 2], [0, 1, 2]]
    """

    def __init__(
        self, chains: Sequence[C], upto: int, advance: Callable[..., None],
        then: int | None = None,
    ) -> None:  # fmt: skip
        self.chains, self.upto, self.advance, self.then = list(chains), upto, advance, then
        ctx = multiprocessing.get_context("fork")
        n = len(self.chains)
        self.counter = ctx.Value("i", 1)  # chain 0 is this process's
        self.out: Any = ctx.Queue()
        self.done: dict[int, Any] = {}  # chains at upto, by index
        self.by_worker: dict[int, int] = {}  # a worker's pid -> the last chain it sent
        self.finals: dict[int, tuple[bytes | None, BaseException | None]] = {}
        workers = max(1, min(n - 1, usable_cpus() - 1))
        self.procs = [
            ctx.Process(
                target=_forked_worker,
                args=(self.chains, upto, then, advance, self.counter, self.out),
                daemon=True,  # never outlives musyn, even if it is interrupted
            )
            for _ in range(workers)
        ]
        for pr in self.procs:
            pr.start()

    def __enter__(self) -> ForkedChains:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """End the workers (a speculating one is not waited for)."""
        for pr in self.procs:
            if pr.is_alive():
                pr.terminate()
            pr.join()

    def run(self, on_done: Callable[[Any], None] | None = None) -> list[Any]:
        """The chains, every one at ``upto`` iterations, in the given order; ``on_done``
        is called here as each finishes."""
        try:
            for i in self._own_share():
                self.done[i] = self.chains[i]
                if on_done is not None:
                    on_done(self.done[i])
            self._collect(on_done)
        except BaseException:
            self.close()
            raise
        return [self.done[i] for i in range(len(self.chains))]

    def speculating(self, i: int) -> bool:
        """Whether a worker is stepping chain ``i`` on to ``then`` (or has done so)."""
        return self.then is not None and i in self.by_worker.values()

    def finish(self, i: int) -> Any:
        """Chain ``i`` as far as it has got: a worker's copy stepped on to ``then`` when
        that worker speculated on it (waited for; its error raised, as the serial run
        would raise it when continuing the chain), else the chain at ``upto``. Every
        worker is ended."""
        owner = next((pid for pid, j in self.by_worker.items() if j == i), None)
        # the others are ended only after the wait (in close): a process ended while it
        # writes to the shared queue would leave a part of a message there, which the
        # next read would wait on for ever
        while owner is not None and i not in self.finals:
            alive = any(pr.pid == owner and pr.is_alive() for pr in self.procs)
            if not self._next(on_done=None, block=alive) and not alive:
                break  # it ended without the copy: the chain at upto, stepped on here
        self.close()
        if i in self.finals:
            blob, err = self.finals[i]
            if err is not None:
                raise err
            assert blob is not None
            return pickle.loads(blob)
        return self.done[i]

    def _own_share(self) -> list[int]:
        """Step chain 0, then every chain no worker has taken yet."""
        mine = [0]
        self.advance(self.chains[0], self.upto, None, False)
        while (i := _take(self.counter, len(self.chains))) is not None:
            self.advance(self.chains[i], self.upto, None, False)
            mine.append(i)
        return mine

    def _next(self, on_done: Callable[[Any], None] | None, block: bool) -> bool:
        """Receive one message (waiting while ``block``, else only what is flushed
        already): whether there was one. A worker's error at ``upto`` is raised."""
        try:
            pid, i, final, blob, err = self.out.get(timeout=0.02 if block else 0.05)
        except queue.Empty:
            return False
        if final:
            self.finals[i] = (blob, err)
            return True
        if err is not None:
            raise err
        assert blob is not None
        self.done[i] = pickle.loads(blob)
        self.by_worker[pid] = i
        if on_done is not None:
            on_done(self.done[i])
        return True

    def _collect(self, on_done: Callable[[Any], None] | None) -> None:
        """The workers' chains, as they arrive; those of a worker that died are stepped
        here again."""
        n = len(self.chains)
        while len(self.done) < n:
            alive = any(pr.is_alive() for pr in self.procs)
            if not self._next(on_done, block=alive) and not alive:
                self._redo_lost(on_done)

    def _redo_lost(self, on_done: Callable[[Any], None] | None) -> None:
        lost = [i for i in range(len(self.chains)) if i not in self.done]
        codes = [pr.exitcode for pr in self.procs]
        warnings.warn(
            f"musyn: a start-phase worker ended without its chains (exit codes {codes}); "
            f"stepping chains {lost} again in this process (the same numbers, more time)",
            RuntimeWarning,
            stacklevel=5,
        )
        for i in lost:
            self.advance(self.chains[i], self.upto, None, False)
            self.done[i] = self.chains[i]
            if on_done is not None:
                on_done(self.done[i])
