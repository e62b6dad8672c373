"""Hostile inputs across the Python API: each refused with a message that names the
field, the value and what was expected (or reported as a trip), with nothing lost.

One test per case class of the hardening issue: files (export), the robust API (mussv,
mu_sweep, as_system), simulate() and the sweep store.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest

import extender
from extender import PlantFileError

# --- files: export_plant / export_controller ----------------------------------------


def _msd() -> control.StateSpace:
    """x'' = f − 10 x' − 40 x, with e = r − x: inputs f, r; outputs e, x."""
    return control.ss(
        [[0, 1], [-40, -10]],
        [[0, 0], [1, 0]],
        [[-1, 0], [1, 0]],
        [[0, 1], [0, 0]],
        inputs=["f", "r"],
        outputs=["e", "x"],
    )


@pytest.mark.parametrize(
    ("kwargs", "error", "named"),
    [
        ({"inputs": ["a", "a"]}, PlantFileError, 'inputs[1].name` is "a"'),
        ({"outputs": ["", "x"]}, PlantFileError, "outputs[0].name` is the empty string"),
        ({"inputs": [1, "r"]}, ValueError, "inputs[0] is 1; expected a (name, unit) pair"),
        ({"name": 5}, PlantFileError, "field `name` is the number 5; expected a string"),
        ({"dt": True}, ValueError, "dt is True (a bool); expected a finite number > 0 (s)"),
    ],
)
def test_a_refused_plant_export_leaves_the_old_file_intact(
    tmp_path: Path, kwargs: dict, error: type[Exception], named: str
) -> None:
    path = tmp_path / "G.json"
    extender.export_plant(_msd(), path)
    good = path.read_bytes()
    with pytest.raises(error) as info:
        extender.export_plant(_msd(), path, **kwargs)
    assert named in str(info.value)
    assert path.read_bytes() == good  # validated before writing: nothing lost
    assert sorted(p.name for p in tmp_path.iterdir()) == ["G.json"]  # no temporary left


def test_an_order_above_the_cap_is_refused_before_the_write(tmp_path: Path) -> None:
    path = tmp_path / "G.json"
    extender.export_plant(_msd(), path)
    good = path.read_bytes()
    n = 600
    big = control.ss(-np.eye(n), np.ones((n, 1)), np.ones((1, n)), [[0.0]], dt=1e-3)
    with pytest.raises(PlantFileError, match="512"):
        extender.export_plant(big, path)
    assert path.read_bytes() == good


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"outputs": [("", "N")]}, "outputs[0].name is the empty string; expected a channel name"),
        ({"inputs": [("", "N")]}, "inputs[0].name is the empty string; expected a channel name"),
        ({"inputs": [("e", 1)]}, "inputs[0] is ('e', 1); expected a (name, unit) pair of strings"),
        ({"limits": (True, 5.0)}, "limits[0] is True (a bool); expected a finite number or None"),
        ({"limits": [(0.0, float("nan"))]}, "limits[0] is nan; expected a finite number or None"),
        ({"dt": True}, "dt is True (a bool); expected a finite number > 0 (s)"),
        ({"name": 5}, "field `name` is the number 5; expected a string"),
    ],
)
def test_a_refused_controller_export_names_the_field_and_keeps_the_old_file(
    tmp_path: Path, kwargs: dict, named: str
) -> None:
    path = tmp_path / "k.json"
    K = control.tf([1.0], [1.0, 10.0])
    extender.export_controller(K, path, limits=(-10, 10))
    good = path.read_bytes()
    with pytest.raises((ValueError, extender.ControllerFileError)) as info:
        extender.export_controller(K, path, **kwargs)
    assert named in str(info.value)
    assert path.read_bytes() == good


def test_an_improper_controller_is_refused_naming_the_argument(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="K is an improper transfer function") as info:
        extender.export_controller(control.tf([1.0, 2.0, 3.0], [1.0, 1.0]), tmp_path / "k.json")
    assert "numerator has degree 2 > 1" in str(info.value)
    assert not (tmp_path / "k.json").exists()
