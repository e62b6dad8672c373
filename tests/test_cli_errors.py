"""What a new user hit on the command line: each gets a clear error before any work."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from extender.cli import main
from extender.paper.reproduce import FULL


def test_identify_empty_csv_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert main(["identify", "--csv", str(empty)]) == 1
    assert "empty.csv is empty; expected a CSV record with header t,u,q" in capsys.readouterr().err


def test_identify_simulate_refuses_the_options_it_would_ignore(
    capsys: pytest.CaptureFixture,
) -> None:
    assert main(["identify", "--simulate", "--E", "-5", "--cutoff", "3"]) == 1
    err = capsys.readouterr().err
    assert "--E and --cutoff apply to --csv records" in err


def test_identify_negative_gain_on_a_record(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rec = tmp_path / "r.csv"
    rec.write_text("t,u,q\n0,0,0\n0.001,0,0\n")
    assert main(["identify", "--csv", str(rec), "--E", "-5"]) == 1
    assert "--E is -5.0; expected a finite number > 0" in capsys.readouterr().err


def test_reproduce_help_shows_the_configured_defaults(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"experiment length, s ({FULL.duration:g};" in out


def test_design_mixed_without_the_dgk_extra_fails_first(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = importlib.util.find_spec

    def no_cvxpy(name: str, *a: object, **k: object) -> object:
        return None if name == "cvxpy" else real(name, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(importlib.util, "find_spec", no_cvxpy)
    out = tmp_path / "d"
    assert main(["design", "--mixed", "--out", str(out)]) == 1
    assert "pip install 'extender[dgk]'" in capsys.readouterr().err
    assert not out.exists()  # nothing was started


def test_musyn_checkpoint_in_a_missing_directory_fails_first(tmp_path: Path) -> None:
    import control
    import numpy as np

    from extender.robust import musyn

    P = control.ss(
        [[-1.0]], [[0, 1.0, 0, 1.0]], [[0.5], [1.0], [-1.0]],
        [[0, 0, 0, 0], [0, 0, 0, 0.1], [0, -1.0, 0.01, 0]],
    )  # fmt: skip
    with pytest.raises(ValueError, match="does not exist; create it first"):
        musyn(
            P, [[1, 1], [2, 1]], 1, 1, omega=np.logspace(-1, 1, 5), progress=False,
            checkpoint=tmp_path / "missing" / "dk.json",
        )  # fmt: skip


def test_unstable_controller_warning_says_what_it_is(tmp_path: Path) -> None:
    import control

    import extender

    s = control.tf("s")
    integ = extender.export_controller(1 / s, tmp_path / "i.json")  # Tustin: z = 1 exactly
    assert any("pole on the unit circle (an integrator?)" in w for w in integ.warnings)
    unst = extender.export_controller(1 / (s - 500), tmp_path / "u.json")  # z = 1.667
    warn = [w for w in unst.warnings if "spectral radius" in w]
    assert warn and "an unstable pole" in warn[0] and "integrator" not in warn[0]
