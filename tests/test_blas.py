"""Same input, same numbers, whatever the BLAS thread setting: the toolbox's entry points
run BLAS on one thread (extender.blas), so a design computed with OPENBLAS_NUM_THREADS
unset, 1 or 2 is the same to the last bit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from threadpoolctl import threadpool_info, threadpool_limits

from extender.blas import single_threaded

ROOT = Path(__file__).resolve().parents[1]

# a small D-K problem (tests/test_dk.py's): hinfsyn, then μ of the loop, then one D-K step
SCRIPT = """
import hashlib, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_hinf import _dk_iteration4
from extender.robust import hinfsyn, mu_sweep, musyn
from extender.robust.systems import lft
Ps, _ = _dk_iteration4()
K, CL, g = hinfsyn(Ps, 1, 1)
h = hashlib.sha256()
for m in (K.A, K.B, K.C, K.D):
    h.update(np.ascontiguousarray(m, dtype=float).tobytes())
sw = mu_sweep(CL, [[CL.ninputs, CL.noutputs]], np.logspace(-2, 3, 30))
h.update(np.asarray(sw.upper).tobytes())
print(h.hexdigest(), repr(g))
"""


def _blas_threads() -> dict[str, int]:
    """Each loaded BLAS library's thread count, by file (some builds are single-threaded
    and report 1 whatever is set: an SDP solver's bundled OpenBLAS, say)."""
    return {
        i["filepath"]: int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"
    }


def test_one_thread_inside_and_the_callers_setting_after() -> None:
    @single_threaded
    def inner() -> dict[str, int]:
        return _blas_threads()

    @single_threaded
    def outer() -> tuple[dict[str, int], dict[str, int]]:
        return _blas_threads(), inner()  # nested: one limit, still one thread

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        assert 2 in before.values()  # a threaded BLAS is there to limit
        one = dict.fromkeys(before, 1)
        assert outer() == (one, one)
        assert _blas_threads() == before  # restored


def test_calls_from_two_threads_restore_the_callers_setting() -> None:
    """Overlapping calls from two threads: both finish and the caller's setting is as it
    was afterwards. (What a thread other than the main one reads back is OpenBLAS's own
    affair: the scipy-openblas builds here report, and keep, the main thread's count in
    other threads whatever is set there; the toolbox's work runs on the caller's thread.)"""
    import threading

    inside: list[dict[str, int]] = []
    gate = threading.Barrier(2)

    @single_threaded
    def work() -> None:
        gate.wait(timeout=10)  # both threads inside at once
        inside.append(_blas_threads())

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        threads = [threading.Thread(target=work) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=10)
        assert len(inside) == 2
        assert _blas_threads() == before


def test_a_design_is_the_same_with_any_thread_setting() -> None:
    code = SCRIPT.format(tests=str(ROOT / "tests"))
    digests = set()
    for threads in (None, "1", "2"):
        env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS",)}
        if threads is not None:
            env["OPENBLAS_NUM_THREADS"] = threads
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        digests.add(out.stdout.strip())
    assert len(digests) == 1, digests


def test_single_threaded_keeps_the_docstring_examples_collectable() -> None:
    """doctest takes a function for its module's only when their globals are the same."""
    from extender.robust import hinf

    assert hinf.hinfsyn.__globals__ is vars(hinf)
    assert hinf.hinfsyn.__wrapped__.__name__ == "hinfsyn"  # type: ignore[attr-defined]
