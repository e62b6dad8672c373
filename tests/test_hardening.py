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


# --- robust API: mussv, mu_sweep, as_system ------------------------------------------

M3 = np.array([[1.0, 2.0, 0.3], [0.5, -1.0j, 1.0], [0.2, 0.1, 1.0j]])


@pytest.mark.parametrize(
    ("blk", "named"),
    [
        ([[1e12, 0]], "blk = [[1000000000000.0, 0.0]] has a block size above 100000 but M has"),
        ([[3, 0], [1, 1]], "blk = [[3, 0], [1, 1]] needs M of shape (4, 4) but M has shape (3, 3)"),
    ],
)
def test_a_blk_that_does_not_fit_m_is_refused_before_any_allocation(blk, named) -> None:
    from extender.robust.mu import mussv

    with pytest.raises(ValueError) as info:
        mussv(M3, blk)
    assert named in str(info.value) and "(3, 3)" in str(info.value)


@pytest.mark.parametrize(
    "blk", [[[1, 1], [1, 1], [1, 1]], [[-1, 0], [1, 1], [1, 1]], [[2, 0], [1, 1]]]
)
@pytest.mark.parametrize("c", [1e300, 1e-300, 2.0**600, 1e200, -1e-200])
def test_the_bounds_of_a_scaled_m_are_the_scaled_bounds(blk, c) -> None:
    """μ(cM) = |c| μ(M): before, M × 1e300 gave upper = inf and M × 1e-300 upper = 0."""
    from extender.robust.mu import mussv

    b0, b = mussv(M3, blk), mussv(M3 * c, blk)
    assert b.upper == pytest.approx(abs(c) * b0.upper, rel=1e-12)
    assert b.lower == pytest.approx(abs(c) * b0.lower, rel=1e-12)
    assert b.delta is not None and np.all(np.isfinite(b.delta))
    # the certificate still certifies: I − (cM)Δ is singular, σ̄(Δ) = 1/lower
    s = np.linalg.svd(np.eye(3) - (M3 * c) @ b.delta, compute_uv=False)
    assert s[-1] < 1e-8 and np.linalg.norm(b.delta, 2) == pytest.approx(1 / b.lower, rel=1e-9)


def test_a_matrix_whose_certificate_cannot_be_represented_is_refused_clearly() -> None:
    from extender.robust.mu import mussv

    # Δ ~ 1/μ ~ 5e309 overflows float64 (before: a LinAlgError from inside numpy)
    with pytest.raises(ValueError, match=r"M's largest entry is 2e-310: its μ bounds") as info:
        mussv(M3 * 1e-310, [[1, 1], [1, 1], [1, 1]])
    assert "expected M whose scale keeps μ and 1/μ within ~1e308" in str(info.value)


@pytest.mark.parametrize("rtol", [float("nan"), float("inf"), True, 0.0, -1e-6, "1e-6"])
def test_a_bad_rtol_is_refused(rtol) -> None:
    from extender.robust.mu import mu_sweep, mussv

    with pytest.raises(ValueError, match="expected a finite relative tolerance > 0") as info:
        mussv(M3, [[1, 1], [1, 1], [1, 1]], rtol=rtol)
    assert f"rtol is {rtol!r}" in str(info.value)
    with pytest.raises(ValueError, match=f"rtol is {rtol!r}"):
        mu_sweep(control.tf([2.0], [1.0, 1.0]), [[1, 1]], [1.0], rtol=rtol)


def test_an_improper_transfer_function_is_refused_naming_the_argument() -> None:
    from extender.robust import systems
    from extender.robust.mu import mu_sweep, mussv

    G = control.tf([1.0, 2.0, 3.0], [1.0, 1.0])
    for call, name in [
        (lambda: mussv(G, [[1, 1]], omega=[1.0]), "M"),
        (lambda: mu_sweep(G, [[1, 1]], [1.0]), "sys"),
        (lambda: systems.as_system(G, "P"), "P"),
    ]:
        with pytest.raises(ValueError) as info:
            call()
        assert f"{name} is an improper transfer function" in str(info.value)
        assert "numerator has degree 2 > 1, the denominator's; expected a proper one" in str(
            info.value
        )
