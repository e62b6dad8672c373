"""Pinned numerics on other CPU models, emulated: tools/cross_cpu_check.py under pytest.

qemu-user (``qemu-x86_64 -cpu MODEL``) runs this venv's interpreter on an emulated CPU
whose CPUID reports MODEL's features, so every layer that picks its code by CPU
(OpenBLAS's core detection, numpy's dispatch, glibc's ifuncs, the Rust runtime's kernel)
sees another machine. Nehalem has SSE4.2 only, SandyBridge AVX without AVX2/FMA; the
host here has AVX2+FMA.

- Claim: pinned, the probe's bits (tools/cross_cpu_check.py's PROBE, the one of
  tests/test_reproducible.py) under each emulated CPU equal the native pinned run's.
- Control: unpinned, the emulated SSE4.2-only CPU's bits differ from the native
  unpinned run's (the emulation changes the code paths, so the claim can fail), and
  each process saw the features its model has.
- The design (one D-K iteration, ``--what design``) pinned under emulated Nehalem equals
  the native pinned design's controllers to the bit.

Skipped without qemu-x86_64 (Debian: ``apt-get install qemu-user``). Emulation is
7-15x slower than native (the probe: 6-36 s native, 40-360 s emulated on the shared
2-core machine; the design 17-68 s native, 17-47 min emulated): marked slow.
"""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pytest

from extender import reproducible

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        shutil.which("qemu-x86_64") is None,
        reason="qemu-x86_64 (Debian's qemu-user) is not installed: no CPU to emulate",
    ),
    pytest.mark.skipif(not reproducible.supported(), reason="pinning applies to x86-64 Linux"),
]


def _tool() -> ModuleType:
    path = ROOT / "tools/cross_cpu_check.py"
    spec = importlib.util.spec_from_file_location("cross_cpu_check", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def test_pinned_probe_equal_on_emulated_cpus() -> None:
    tool = _tool()
    runs, ok = tool.check("probe", ["Nehalem", "SandyBridge"], unpinned=True)
    by = {(r.cpu, r.pinned): r for r in runs}
    assert "AVX" not in by["Nehalem", True].features
    assert "AVX" in by["SandyBridge", True].features
    assert "FMA3" not in by["SandyBridge", True].features
    assert ok, [(r.cpu, r.digest) for r in runs if r.pinned]
    if {"AVX2", "FMA3"} <= set(by["native", False].features):
        assert by["Nehalem", False].digest != by["native", False].digest


def test_pinned_design_equal_on_emulated_nehalem() -> None:
    runs, ok = _tool().check("design", ["Nehalem"], unpinned=False)
    assert ok, [(r.cpu, r.detail) for r in runs]
