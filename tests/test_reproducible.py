"""Reproducible numerics (extender.reproducible): every CPU-dependent layer pinned.

A probe computes, in a fresh interpreter, numpy ufuncs (numpy's own SIMD dispatch),
``math`` functions (glibc's libm, whose FMA variants SLICOT's and scipy's compiled code
also call), a matrix product and an eigenvalue problem (OpenBLAS's kernels and LAPACK
on them), an H∞ synthesis through slycot and its controller stepped by the Rust runtime,
and prints a hash of every bit (the probe of tools/cross_cpu_check.py, which runs it
under emulated CPUs: tests/test_cross_cpu.py).

- Control: on a CPU with AVX2 and FMA, releasing any one layer's pin while keeping the
  others changes the hash: each pin is needed (skipped on a CPU without them, where the
  native code is the baseline already).
- Claim: pinned, the hash is the same whatever the caller's environment says for those
  layers (another kernel family, threads, a machine's own numpy dispatch setting).
"""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from extender import reproducible
from extender.reproducible import PINNED, is_pinned, pinned_environment

ROOT = Path(__file__).resolve().parents[1]


def _load_tool() -> ModuleType:
    """tools/cross_cpu_check.py, whose probe this file runs natively (one probe for both)."""
    path = ROOT / "tools/cross_cpu_check.py"
    spec = importlib.util.spec_from_file_location("cross_cpu_check", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


PROBE: str = _load_tool().PROBE


def _probe(env: dict[str, str]) -> str:
    env = {**env, "PYTHONPATH": str(ROOT / "python") + os.pathsep + env.get("PYTHONPATH", "")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def _clean() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in PINNED}
    env.pop(reproducible.SWITCH, None)
    return env


def _has_avx2_fma() -> bool:
    from numpy._core._multiarray_umath import __cpu_features__ as feats

    return bool(feats.get("AVX2") and feats.get("FMA3"))


needs_x86_linux = pytest.mark.skipif(
    not reproducible.supported(), reason="pinning applies to x86-64 Linux only"
)


@needs_x86_linux
def test_pinned_probe_ignores_the_callers_cpu_settings() -> None:
    """The same bits with the caller asking for other kernels, threads and dispatch."""
    base = _clean()
    callers = [
        {},
        {"OPENBLAS_CORETYPE": "Sandybridge", "OPENBLAS_NUM_THREADS": "2"},
        {"NPY_DISABLE_CPU_FEATURES": "X86_V4", "OMP_NUM_THREADS": "2"},
        {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F:glibc.malloc.arena_max=2"},
    ]
    hashes = {_probe(pinned_environment({**base, **c})) for c in callers}
    assert len(hashes) == 1


@needs_x86_linux
@pytest.mark.skipif(not _has_avx2_fma(), reason="this CPU lacks AVX2/FMA: native is baseline")
@pytest.mark.parametrize("layer", list(PINNED))
def test_each_pin_is_needed(layer: str) -> None:
    """Releasing one layer's pin (the others kept) changes the probe on this CPU."""
    pinned = pinned_environment(_clean())
    released = {k: v for k, v in pinned.items() if k != layer}
    assert _probe(released) != _pinned_probe(), layer


@functools.cache
def _pinned_probe() -> str:
    """The pinned probe, run once for every layer's case (each run costs ~6 s)."""
    return _probe(pinned_environment(_clean()))


def test_environment_helpers() -> None:
    env = pinned_environment(
        {"OPENBLAS_CORETYPE": "Zen", "GLIBC_TUNABLES": "a=1:glibc.cpu.hwcaps=-AVX"}
    )
    assert env["OPENBLAS_CORETYPE"] == "Prescott"
    assert env["GLIBC_TUNABLES"] == "a=1:" + PINNED["GLIBC_TUNABLES"]
    assert is_pinned(env) and not is_pinned({})
    assert pinned_environment(env) == env  # idempotent


def test_a_bad_switch_is_refused_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(reproducible.SWITCH, "fast")
    with pytest.raises(ValueError, match="EXTENDER_NUMERICS='fast'.*'reproducible' or 'native'"):
        reproducible.status()


@needs_x86_linux
def test_the_command_runs_itself_pinned_and_records_it() -> None:
    """``extender`` started as a process re-starts itself pinned (its ``--version`` says
    so); ``EXTENDER_NUMERICS=native`` keeps it native; the provenance records the mode."""
    env = {**_clean(), "PYTHONPATH": str(ROOT / "python")}
    run = "import sys; from extender.cli import main; sys.argv = ['extender', '--version']; main()"

    def version(e: dict[str, str]) -> str:
        out = subprocess.run([sys.executable, "-c", run], env=e, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return out.stdout.strip()

    assert version(env).endswith("(numerics: pinned)")
    assert version({**env, reproducible.SWITCH: "native"}).endswith(
        "(numerics: native (EXTENDER_NUMERICS=native))"
    )
    show = "from extender import provenance; print(provenance.provenance()['numerics']['mode'])"
    got = subprocess.run(
        [sys.executable, "-c", show], env=pinned_environment(env), capture_output=True, text=True
    )
    assert got.stdout.strip() == "pinned", got.stderr
