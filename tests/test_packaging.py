"""The package as a user installs it: console scripts, python -m, licences, wheel tag.

The wheel itself was checked by hand (maturin build --release, pip install into a fresh
venv: extender-rt on PATH, runs and exits 2 on a missing file); these tests pin the
pieces that make it work, fast.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_extender_rt_console_script_runs_the_binarys_cli() -> None:
    cmd = [sys.executable, "-m", "extender._rt", "run", "--help"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert "--controller" in out.stdout and "--realtime" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "extender._rt", "run", "--controller", "/nonexistent/k.json"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "--controller" in bad.stderr


def test_python_dash_m_extender() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "extender", "--help"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0 and "design" in out.stdout


def test_console_scripts_licences_and_python_tag_agree() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    scripts = meta["project"]["scripts"]
    assert scripts["extender-rt"] == "extender._rt:main"
    assert scripts["extender"] == "extender.cli:main"
    assert meta["project"]["license"]["text"] == "MIT OR Apache-2.0"
    assert (ROOT / "LICENSE-MIT").is_file() and (ROOT / "LICENSE-APACHE").is_file()
    # the abi3 floor of the compiled module is the requires-python floor
    cargo = (ROOT / "Cargo.toml").read_text()
    abi = re.search(r'"abi3-py3(\d+)"', cargo)
    req = re.fullmatch(r">=3\.(\d+)", meta["project"]["requires-python"])
    assert abi and req and abi.group(1) == req.group(1)
