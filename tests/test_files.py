"""Hostile and clumsy paths: what the loaders and writers do with files that are not
what they should be (missing, directories, FIFOs, devices, huge, duplicate or unknown
keys), through Python and through ``extender-rt``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import control
import pytest

import extender
from extender import ControllerFileError

GOOD = {
    "format": "extender.controller",
    "version": 1,
    "dt": 0.001,
    "A": [[0.5]],
    "B": [[1.0]],
    "C": [[1.0]],
    "D": [[0.0]],
}


@pytest.fixture
def k_path(tmp_path: Path) -> Path:
    path = tmp_path / "k.json"
    extender.export_controller(control.tf([1.0], [1.0, 10.0]), path, limits=(-10, 10))
    return path


def _run(rt_bin: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(rt_bin), *args], capture_output=True, text=True, timeout=30, check=False
    )


# --- Python: load_controller / export_controller ----------------------------------


def test_missing_file_is_file_not_found_with_the_path() -> None:
    with pytest.raises(FileNotFoundError) as info:
        extender.load_controller("/nope")
    assert info.value.filename == "/nope" and "/nope" in str(info.value)
    assert info.value.errno == 2


def test_directory_is_is_a_directory_error(tmp_path: Path) -> None:
    with pytest.raises(IsADirectoryError) as info:
        extender.load_controller(tmp_path)
    assert str(tmp_path) in str(info.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file_is_permission_error(tmp_path: Path) -> None:
    path = tmp_path / "k.json"
    path.write_text(json.dumps(GOOD))
    path.chmod(0)
    with pytest.raises(PermissionError):
        extender.load_controller(path)


def test_fifo_and_dev_zero_are_refused_without_reading(tmp_path: Path) -> None:
    fifo = tmp_path / "k.fifo"
    os.mkfifo(fifo)
    # A FIFO without a writer used to block forever in open().
    with pytest.raises(ControllerFileError, match="is a FIFO"):
        extender.load_controller(fifo)
    with pytest.raises(ControllerFileError, match="is a character device"):
        extender.load_controller("/dev/zero")


def test_export_onto_a_directory_fails_cleanly(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    with pytest.raises(IsADirectoryError):
        extender.export_controller(control.tf([1.0], [1.0, 10.0]), target)
    assert list(tmp_path.iterdir()) == [target] and list(target.iterdir()) == []


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (json.dumps(GOOD).replace('"dt": 0.001', '"dt": 0.001, "dt": 0.002'), "key `dt` twice"),
        (
            json.dumps({**GOOD, "outputs": [{"name": "v", "unit": "V", "min": 1}]}).replace(
                '"min": 1', '"min": 1, "min": -1'
            ),
            "key `min` twice in outputs[0]",
        ),
        (json.dumps({**GOOD, "contnuous": {}}), "field `contnuous` is an unknown key"),
        (
            json.dumps({**GOOD, "inputs": [{"name": "f", "unit": "N", "gain": 2}]}),
            "field `inputs[0].gain` is an unknown key",
        ),
    ],
)
def test_duplicate_and_unknown_keys_are_refused_by_name(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "k.json"
    path.write_text(text)
    with pytest.raises(ControllerFileError, match=None) as info:
        extender.load_controller(path)
    assert message in str(info.value), str(info.value)


def test_a_63_mib_file_is_refused_in_bounded_memory(tmp_path: Path) -> None:
    """One 63 MiB matrix row of zeros took 1.1 GB to parse; now the parse stops at the
    value cap. Measured in a child process: its peak RSS grows by less than 2x the file
    (the file's bytes plus a capped tree), not by the 17x of a full JSON tree."""
    path = tmp_path / "big.json"
    n = (63 * 1024 * 1024) // 2
    with path.open("w") as f:
        f.write('{"format":"extender.controller","version":1,"dt":0.001,"A":[[')
        f.write("0," * (n - 1) + "0")
        f.write(']],"B":[[1]],"C":[[1]],"D":[[0]]}')
    code = (
        "import resource, sys, extender\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "try:\n"
        "    extender.load_controller(sys.argv[1])\n"
        "except extender.ControllerFileError as e:\n"
        "    print(e)\n"
        "after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "print((after - before) // 1024)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True
    )
    message, grown_mib = res.stdout.strip().splitlines()
    assert "JSON values" in message and "expected at most" in message, message
    assert int(grown_mib) < 130, grown_mib  # 63 MiB of bytes + a tree capped at ~40 MiB


# --- extender-rt: --log, --human table: ---------------------------------------------


def test_log_onto_the_controller_is_refused_before_the_run(rt_bin: Path, k_path: Path) -> None:
    before = k_path.read_bytes()
    for spelling in (str(k_path), str(k_path.parent / "." / k_path.name)):
        res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
                   "--log", spelling)  # fmt: skip
        assert res.returncode != 0 and "is the same file as --controller" in res.stderr
    link = k_path.parent / "link.csv"
    link.symlink_to(k_path)
    res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
               "--log", str(link))  # fmt: skip
    assert res.returncode != 0 and "is the same file as --controller" in res.stderr
    assert k_path.read_bytes() == before


def test_log_onto_a_directory_or_nowhere_is_refused(
    rt_bin: Path, k_path: Path, tmp_path: Path
) -> None:
    res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
               "--log", str(tmp_path))  # fmt: skip
    assert res.returncode != 0 and "is a directory" in res.stderr, res.stderr
    res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
               "--log", str(tmp_path / "missing" / "x.csv"))  # fmt: skip
    assert res.returncode != 0 and "--log" in res.stderr, res.stderr
    assert "samples" not in res.stdout  # refused before the run


def test_log_is_written(rt_bin: Path, k_path: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
               "--log", str(log))  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert len(log.read_text().splitlines()) == 51


def test_human_table_from_a_device_or_fifo_is_refused(
    rt_bin: Path, k_path: Path, tmp_path: Path
) -> None:
    fifo = tmp_path / "t.fifo"
    os.mkfifo(fifo)
    for path, what in (("/dev/zero", "a character device"), (str(fifo), "a FIFO")):
        res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
                   "--human", f"table:{path}")  # fmt: skip
        assert res.returncode != 0 and what in res.stderr, res.stderr


def test_log_onto_the_human_table_is_refused(rt_bin: Path, k_path: Path, tmp_path: Path) -> None:
    table = tmp_path / "u_n.csv"
    table.write_text("t,u_n\n0,0\n1,5\n")
    res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.05",
               "--human", f"table:{table}", "--log", str(table))  # fmt: skip
    assert res.returncode != 0 and "same file as --human table:" in res.stderr, res.stderr
    assert table.read_text() == "t,u_n\n0,0\n1,5\n"
