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


# --- simulate() ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def pi(tmp_path_factory: pytest.TempPathFactory) -> extender.Controller:
    """A PI from the tracking error e (m) to the force f (N) of :func:`_msd`."""
    s = control.tf("s")
    path = tmp_path_factory.mktemp("pi") / "pi.json"
    return extender.export_controller(
        100 * (s + 4) / s, path, inputs=[("e", "m")], outputs=[("f", "N")], limits=(-20, 20)
    )


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> extender.Controller:
    from extender.simulate import demo_controller

    return demo_controller(tmp_path_factory.mktemp("demo") / "k.json")


def test_a_run_too_long_to_record_is_refused_with_its_size(pi, demo) -> None:
    from extender.simulate import MAX_LOG_BYTES

    assert MAX_LOG_BYTES == 2 * 1024**3
    with pytest.raises(
        ValueError, match=r"duration is 10000000.0 s: 10000000000 samples x 17"
    ) as info:
        extender.simulate(demo, duration=1e7)
    assert "GiB of record; expected at most 2 GiB (MAX_LOG_BYTES)" in str(info.value)
    # the LTI loop's record: t, 2 outputs, 2 inputs, 1 command, the fault code
    with pytest.raises(ValueError, match=r"10000000000 samples x 7 channels x 8 bytes = 521.5 GiB"):
        extender.simulate(pi, plant=_msd(), duration=1e7)


@pytest.mark.parametrize("plant", [None, "msd"])
def test_a_bool_duration_is_refused(pi, demo, plant) -> None:
    with pytest.raises(
        ValueError, match=r"duration is True \(a bool\); expected a finite time > 0 s"
    ):
        if plant is None:
            extender.simulate(demo, duration=True)
        else:
            extender.simulate(pi, plant=_msd(), duration=True)


def test_inputs_that_are_not_a_mapping_are_refused(pi) -> None:
    with pytest.raises(
        ValueError, match=r"inputs is a list \(\['step:0.01'\]\); expected a mapping"
    ):
        extender.simulate(pi, plant=_msd(), inputs=["step:0.01"], duration=0.1)


def test_an_algebraic_loop_is_named_so(pi, tmp_path: Path) -> None:
    G = _msd()
    G = control.ss(G.A, G.B, G.C, [[0.5, 1.0], [0.0, 0.0]], inputs=["f", "r"], outputs=["e", "x"])
    with pytest.raises(extender.LoopMismatchError, match="algebraic loop") as info:
        extender.simulate(pi, plant=G, duration=0.1)
    assert "plant D from input `f`" in str(info.value) and "is 0.5; expected 0" in str(info.value)
    # the uncertain-system algebra's own interconnection
    from extender.uncertain import _connect

    a = control.ss([], [], [], [[1.0]], inputs=["v"], outputs=["w"])
    b = control.ss([], [], [], [[1.0]], inputs=["w"], outputs=["v"])
    with pytest.raises(ValueError, match="has an algebraic loop that is not well posed"):
        _connect([a, b], [], ["w"])


def test_a_refused_sensor_frame_is_nan_at_the_trip(demo) -> None:
    r = extender.simulate(demo, duration=0.6, inject={"nan_at": 500})
    assert (r.latched, r.latched_at) == ("sensor_invalid", 500)
    # before: the held last good frame, a plausible finite value at the very trip
    assert np.isnan(r.q_meas[500]) and np.isnan(r.f_h_meas[500])
    assert np.all(np.isfinite(r.q_meas[:500])) and np.all(np.isfinite(r.f_h_meas[:500]))
    assert np.all(r.u[500:] == 0.0)


def test_an_overflowing_plant_output_is_nan_with_the_trip(tmp_path: Path) -> None:
    k = extender.export_controller(
        control.tf([1.0], [1.0]), tmp_path / "k.json", inputs=[("e", "m")], outputs=[("f", "N")]
    )
    G = control.ss([[1.9]], [[0.0, 1.0]], [[1.0]], [[0.0, 0.0]], dt=1e-3)
    G = control.ss(G.A, G.B, G.C, G.D, dt=1e-3, inputs=["f", "r"], outputs=["e"])
    from extender.robust.systems import UnstableSystemWarning

    with pytest.warns(UnstableSystemWarning):
        r = extender.simulate(
            k, plant=G, inputs={"r": "step:1e300"}, duration=0.04, u_max=1e308,
            safety={"growth_factor": float("inf"), "sat_fraction": 2.0},
        )  # fmt: skip
    assert r.latched == "sensor_invalid"
    k0 = r.latched_at
    assert np.all(np.isfinite(r.y[:k0])) and np.all(np.isnan(r.y[k0:]))
    assert not np.any(np.isinf(r.y)) and not np.any(np.isinf(r.u))


# --- the sweep store -----------------------------------------------------------------

ECHO = 'point = "extender.sweeps.point:echo"\n[axes]\nx = [1.0, 2.0]\n'


def test_swapped_results_are_recomputed_never_wrong_rows(tmp_path: Path) -> None:
    import json

    from extender.sweeps import sweep
    from extender.sweeps.runner import StoredResultWarning

    cfg = tmp_path / "s.toml"
    cfg.write_text(ECHO)
    out = tmp_path / "out"
    first = sweep(cfg, out, workers=1, progress=False)
    a, b = (out / "points" / r["key"] / "result.json" for r in first.rows)
    ta, tb = a.read_text(), b.read_text()
    a.write_text(tb)
    b.write_text(ta)
    with pytest.warns(StoredResultWarning) as record:
        again = sweep(cfg, out, workers=1, progress=False)
    messages = sorted(str(w.message) for w in record)
    assert len(messages) == 2 and all("field 'row.key' is" in m for m in messages)
    assert any(str(a) in m for m in messages) and any(str(b) in m for m in messages)
    assert (again.computed, again.reused) == (2, 0)
    assert [(r["x"], r["key"]) for r in again.rows] == [(r["x"], r["key"]) for r in first.rows]
    assert json.loads(a.read_text())["row"]["key"] == a.parent.name  # rewritten


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("{}", "field 'row' is 'missing'; expected a JSON object"),
        ("[1, 2]", "is a JSON list; expected an object with 'row' and 'detail'"),
        ('{"row": null, "detail": {}}', "field 'row' is None; expected a JSON object"),
        ('{"row": {}, "detail": 3}', "field 'detail' is 3; expected a JSON object"),
        ("garbage", "is not readable JSON (JSONDecodeError"),
        ('{"row": {"key": "K", "status": 5}, "detail": {}}', "field 'row.status' is 5"),
        ('{"row": {"key": "K", "status": "ok", "seconds": "x"}, "detail": {}}', "row.seconds"),
        ('{"row": {"key": "K", "status": "ok", "mu": {"a": 1}}, "detail": {}}', "'row.mu' is"),
        ('{"row": {"key": "other", "status": "ok"}, "detail": {}}', "expected 'K', the key of"),
    ],
)
def test_a_bad_stored_result_is_not_done_with_a_warning_naming_file_and_field(
    tmp_path: Path, text: str, named: str
) -> None:
    from extender.sweeps.runner import StoredResultWarning, _load_done

    pdir = tmp_path / "K"
    pdir.mkdir()
    (pdir / "result.json").write_text(text)
    with pytest.warns(StoredResultWarning) as record:
        assert _load_done(pdir, retry_failed=False) is None
    (w,) = record
    assert str(pdir / "result.json") in str(w.message) and named in str(w.message)
    # a good one is done
    (pdir / "result.json").write_text('{"row": {"key": "K", "status": "ok"}, "detail": {}}')
    assert _load_done(pdir, retry_failed=False) == {
        "row": {"key": "K", "status": "ok"},
        "detail": {},
    }


@pytest.mark.parametrize("text", ["", 'point = "extender.sweeps.point:echo"\n'])
def test_an_empty_sweep_file_is_refused(tmp_path: Path, text: str) -> None:
    from extender.sweeps import load_spec

    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"s.toml: no \[base\] and no \[axes\] table; expected"):
        load_spec(path)


def test_a_huge_grid_is_refused_with_its_size() -> None:
    from extender.sweeps.spec import MAX_POINTS, spec_from_dict

    axes = {n: list(range(1000)) for n in ("a", "b", "c")}
    with pytest.raises(ValueError) as info:
        spec_from_dict({"point": "extender.sweeps.point:echo", "axes": axes}, "s.toml")
    assert MAX_POINTS == 100_000
    assert "s.toml: [axes] make 1000000000 points (a (1000) x b (1000) x c (1000))" in str(
        info.value
    )
    assert "expected at most 100000 (MAX_POINTS)" in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": True}, r"alpha is True; expected a force feedback ratio"),
        ({"noise_std": "0.1"}, r"noise_std is '0.1'; expected a number"),
        ({"link": (4.48, 23.2, 35.01, True, 118.0, 17.4)}, r"link\[3\] is True"),
        ({"human_params": (1.0, "d", 100.0)}, r"human_params\[1\] is 'd'"),
    ],
)
def test_simulate_refuses_bools_and_strings_where_numbers_are_expected(
    tmp_path: Path, kwargs: dict, match: str
) -> None:
    """True is an int to Python and '0.1' converts with float(): neither may pass as a
    number (fault injection found alpha=True running as α = 1)."""
    ctrl = extender.export_controller(
        control.tf([0.1], [1.0, 1.0]), tmp_path / "K.json", dt=1e-3, limits=(-10.0, 10.0)
    )
    with pytest.raises(ValueError, match=match):
        extender.simulate(ctrl, duration=0.01, **kwargs)
