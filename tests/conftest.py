"""Fixtures shared by the tests of the ``extender-rt`` binary (runtime, UDP, plant files)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import control
import pytest

import extender

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release" / "extender-rt"


@pytest.fixture(scope="session")
def rt_bin() -> Path:
    """The release binary, built if needed (cargo is incremental: ~1 s when up to date)."""
    subprocess.run(
        ["cargo", "build", "--release", "-q", "--bin", "extender-rt"], cwd=ROOT, check=True
    )
    return BIN


@pytest.fixture(scope="session")
def k_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A stabilising PI with roll-off (not the μ design), as a controller file."""
    s = control.tf("s")
    path = tmp_path_factory.mktemp("k") / "pi.json"
    extender.export_controller(0.03 * (s + 5) / s * 100 / (s + 100), path, limits=(-10, 10))
    return path
