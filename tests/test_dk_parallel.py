"""musyn's start chains in worker processes (use_parallel, robust.dk_parallel): the same
controller to the bit as the serial run, the numerics environment checked, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from test_dk import BLK, OMEGA, _small_plant

from extender.robust import dk_parallel
from extender.robust.dk import musyn

KW = {
    "iterations": 2,
    "omega": OMEGA,
    "dscale_order": 3,
    "starts": (1.0, 0.6),
    "start_iterations": 1,
    "progress": False,
}


def test_parallel_start_phase_is_the_serial_run_to_the_bit():
    """Two chains, the first in this process and the other in a spawned worker (on 2
    cores): the controller matrices, every iteration's γ and μ and the starts' summary
    are equal, not close (the same arithmetic in a process with the same numerics)."""
    P = _small_plant()
    serial = musyn(P, BLK, 1, 1, **KW)
    par = musyn(P, BLK, 1, 1, use_parallel=True, **KW)
    for m in "ABCD":
        assert np.array_equal(getattr(serial.K, m), getattr(par.K, m)), m
    assert [(h.gamma, h.mu_upper_peak, h.fit_orders) for h in serial.history] == [
        (h.gamma, h.mu_upper_peak, h.fit_orders) for h in par.history
    ]
    assert serial.starts == par.starts and serial.start == par.start
    assert len(serial.starts) == 2


def test_worker_refuses_other_numerics_variables():
    """A worker whose CPU-dispatch variables differ from its parent's would compute other
    bits: it raises instead of running (called here in-process with a changed parent
    environment, as a worker would see it)."""
    env = dk_parallel.numerics_environment()
    kernel = "Haswell" if env["OPENBLAS_CORETYPE"] != "Haswell" else None
    other = {**env, "OPENBLAS_CORETYPE": kernel}
    ran = []
    with pytest.raises(RuntimeError, match="OPENBLAS_CORETYPE"):
        dk_parallel._advance_in_worker(lambda *a: ran.append(a), object(), 1, other)
    assert not ran
    dk_parallel._advance_in_worker(lambda *a: ran.append(a), "chain", 1, env)
    assert ran == [("chain", 1, None, False)]


def test_unpicklable_accept_is_a_clear_error():
    P = _small_plant()
    with pytest.raises(ValueError, match="use_parallel=True: accept, score or structure"):
        musyn(P, BLK, 1, 1, use_parallel=True, accept=lambda K: True, **KW)
