"""Your own plant in the loop: the plant file, the Rust LTI plant, ``simulate(ctrl,
plant=G)`` and ``extender-rt run --plant lti:``.

References are independent of the code under test: scipy's ``dlsim`` and
``cont2discrete`` for the plant, a numpy loop of the discrete matrices for the closed
loop, and the binary's own CSV log against ``simulate``.
"""

from __future__ import annotations

import csv
import json
import math
import random
import subprocess
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
import scipy.signal

import extender
from extender import LoopMismatchError, PlantFileError
from extender.robust.systems import UnstableSystemWarning

M, C, K = 1.0, 2.0, 40.0  # kg, N s/m, N/m
DT = 1e-3


def msd(k: float = K, d_fe: float = 0.0) -> control.StateSpace:
    """m x'' + c x' + k x = f; outputs e = r − x (fed to the controller) and x.

    ``d_fe`` puts feedthrough from the force f into e (an algebraic loop)."""
    A = [[0.0, 1.0], [-k / M, -C / M]]
    B = [[0.0, 0.0], [1.0 / M, 0.0]]
    Cm = [[-1.0, 0.0], [1.0, 0.0]]
    D = [[d_fe, 1.0], [0.0, 0.0]]
    return control.ss(A, B, Cm, D, inputs=["f", "r"], outputs=["e", "x"])


def export_msd(path: Path, G: control.StateSpace | None = None, **kw: Any) -> extender.LtiPlant:
    return extender.export_plant(
        msd() if G is None else G, path, DT, name="msd",
        inputs=[("f", "N"), ("r", "m")], outputs=[("e", "m"), ("x", "m")], **kw,
    )  # fmt: skip


def pi_controller(path: Path, *, inputs: Any = None, outputs: Any = None, **kw: Any) -> Any:
    """A PID with a filtered derivative from e (m) to f (N): the mass-spring-damper's
    closed loop has poles left of Re s = −2 and 66° phase margin."""
    s = control.tf("s")
    Kc = 200 + 400 / s + 20 * s / (0.005 * s + 1)
    kw.setdefault("limits", (-1000.0, 1000.0))
    return extender.export_controller(
        Kc, path, kw.pop("dt", DT), name="k",
        inputs=inputs or [("e", "m")], outputs=outputs or [("f", "N")], **kw,
    )  # fmt: skip


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    pi_controller(tmp_path / "K.json")
    export_msd(tmp_path / "G.json")
    return tmp_path / "K.json", tmp_path / "G.json"


# --- the plant and its file ----------------------------------------------------------


def test_rust_lti_step_matches_dlsim_on_a_random_stable_system(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    n, m, p = 6, 3, 2
    A = rng.standard_normal((n, n))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    B, Cm, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    G = control.ss(A, B, Cm, D, DT)
    g = extender.export_plant(G, tmp_path / "g.json", DT)
    assert g.discretization == "discrete" and g.input_channels[0] == ("u[0]", "")
    U = rng.standard_normal((2000, m))
    Y = g.run(U)
    _, y_ref, _ = scipy.signal.dlsim((A, B, Cm, D, DT), U)
    scale = float(np.abs(y_ref).max())
    assert np.abs(Y - y_ref).max() <= 1e-12 * scale
    # one step at a time is the same code: identical, and reset goes back to x0
    g.reset()
    for k in range(5):
        np.testing.assert_array_equal(g.step(U[k]), Y[k])


def test_continuous_plant_is_discretised_by_zoh_and_the_file_keeps_it(tmp_path: Path) -> None:
    g = export_msd(tmp_path / "g.json")
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete(
        tuple(np.asarray(getattr(msd(), n)) for n in "ABCD"), DT, method="zoh"
    )
    for got, want in zip(g.discrete, (Ad, Bd, Cd, Dd), strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert g.continuous is not None and g.discretization == "zoh"
    assert g.output_channels == [("e", "m"), ("x", "m")]
    tu = extender.export_plant(msd(), tmp_path / "t.json", DT, method="tustin")
    assert tu.discretization == "tustin"
    assert not np.allclose(tu.discrete[0], g.discrete[0], rtol=0, atol=1e-12)


def test_discrete_plant_must_have_the_requested_dt(tmp_path: Path) -> None:
    Gd = control.c2d(msd(), 0.01)
    with pytest.raises(ValueError, match=r"G.dt is 0.01 s; expected the requested dt = 0.001"):
        extender.export_plant(Gd, tmp_path / "g.json", DT)
    assert extender.export_plant(Gd, tmp_path / "g.json", 0.01).dt == 0.01


def test_tf_and_tuple_plants_are_accepted(tmp_path: Path) -> None:
    tf = extender.export_plant(control.tf([1.0], [M, C, K]), tmp_path / "tf.json", DT)
    ss = msd()
    tup = extender.export_plant((ss.A, ss.B, ss.C, ss.D), tmp_path / "tup.json", DT)
    assert (tf.order, tf.inputs, tf.outputs) == (2, 1, 1)
    assert (tup.order, tup.inputs, tup.outputs) == (2, 2, 2)


def test_x0_is_the_initial_state(tmp_path: Path) -> None:
    g = export_msd(tmp_path / "g.json", x0=[0.02, 0.0])
    y = g.step([0.0, 0.0])
    assert y.tolist() == [-0.02, 0.02]


def test_unstable_plant_is_allowed_and_warned(tmp_path: Path) -> None:
    with pytest.warns(UnstableSystemWarning, match="spectral radius"):
        g = export_msd(tmp_path / "g.json", msd(k=-40.0))
    assert len(g.warnings) == 1


GOOD = {
    "format": "extender.plant", "version": 1, "dt": 0.001, "name": "p",
    "A": [[0.9]], "B": [[0.1, 0.0]], "C": [[1.0]], "D": [[0.0, 1.0]],
    "inputs": [{"name": "f", "unit": "N"}, {"name": "r", "unit": "m"}],
    "outputs": [{"name": "e", "unit": "m"}],
}  # fmt: skip


def _text(**change: Any) -> str:
    doc = dict(GOOD)
    doc.update(change)
    return json.dumps(doc)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_text(dtt=1), "field `dtt` is an unknown key; expected one of format, version"),
        (_text().replace("0.9", "NaN"), "not valid JSON at line 1"),
        (_text().replace("0.9", "1e999"), "(in field `A`)"),
        (_text(B=[[0.1, 0.0], [1.0, 1.0]]), "field `B` is a matrix with 2 rows; expected 1"),
        (_text(D=[[0.0]]), "field `D` is a matrix with 1 columns; expected 2"),
        (_text(x0=[1.0, 2.0]), "field `x0` is a list of 2 numbers; expected 1 numbers"),
        (_text(version=2), "field `version` is the number 2; expected one of the supported"),
        (_text(format="extender.controller"), "this is a controller file"),
        (
            _text(inputs=[{"name": "f", "unit": "N"}, {"name": "f", "unit": "m"}]),
            'field `inputs[1].name` is "f", the name of inputs[0] too; expected unique',
        ),
        (
            _text(outputs=[{"name": "e", "unit": "m", "max": 1}]),
            "field `outputs[0].max` is an unknown key",
        ),
        (_text().replace('"dt": 0.001', '"dt": 0.001, "dt": 0.002'), "the key `dt` twice"),
        (_text(dt=-1), "field `dt` is the number -1; expected a finite number > 0 (s)"),
    ],
)
def test_malformed_plant_files_are_refused_by_field(text: str, message: str) -> None:
    with pytest.raises(PlantFileError) as info:
        extender.LtiPlant.from_json(text)
    assert message in str(info.value)


def test_plant_file_paths_raise_os_errors_and_never_panic(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="cannot read plant file"):
        extender.load_plant(tmp_path / "none.json")
    with pytest.raises(IsADirectoryError):
        extender.load_plant(tmp_path)
    # Random edits of a good file: each loads or raises PlantFileError, nothing else (a
    # Rust panic would surface as pyo3's PanicException, a BaseException).
    good = json.dumps(GOOD)
    rnd = random.Random(7)
    alphabet = '{}[],:"0123456789.eE-+ NaIfintruels'
    for _ in range(400):
        chars = list(good)
        for _ in range(rnd.randint(1, 4)):
            i = rnd.randrange(len(chars))
            chars[i] = rnd.choice(alphabet) if rnd.random() < 0.8 else ""
        try:
            g = extender.LtiPlant.from_json("".join(chars))
        except PlantFileError as err:
            assert "expected" in str(err) or "JSON" in str(err), err
        else:
            assert np.all(np.isfinite(g.step(np.ones(g.inputs))))


def test_plant_step_checks_the_input_length(tmp_path: Path) -> None:
    g = export_msd(tmp_path / "g.json")
    with pytest.raises(ValueError, match="u has length 1; expected 2"):
        g.step([1.0])
    with pytest.raises(ValueError, match=r"U.shape is \[3, 3\]; expected \(N, 2\)"):
        g.run(np.zeros((3, 3)))


# --- the closed loop -----------------------------------------------------------------


def _numpy_loop(ctrl: Any, plant: Any, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sampled loop written out from the two files' discrete matrices."""
    Ac, Bc, Cc, Dc = ctrl.discrete
    Ap, Bp, Cp, Dp = plant.discrete
    xc, xp = np.zeros(Ac.shape[0]), np.zeros(Ap.shape[0])
    ys, us = np.empty((r.size, 2)), np.empty(r.size)
    for k, rk in enumerate(r):
        e = Cp[0] @ xp + Dp[0, 1] * rk  # D[e, f] = 0: e does not wait for u
        u = float(Cc[0] @ xc + Dc[0, 0] * e)
        xc = Ac @ xc + Bc[:, 0] * e
        w = np.array([u, rk])
        ys[k] = Cp @ xp + Dp @ w
        us[k] = u
        xp = Ap @ xp + Bp @ w
    return ys, us


def test_simulate_with_a_plant_matches_a_numpy_closed_loop(files: tuple[Path, Path]) -> None:
    kp, gp = files
    ctrl, plant = extender.load_controller(kp), extender.load_plant(gp)
    res = extender.simulate(ctrl, plant=gp, inputs={"r": "step:0.01"}, duration=3.0)
    r = np.full(3000, 0.01)
    ys, us = _numpy_loop(ctrl, plant, r)
    assert res.latched is None and res.events["saturated"] == 0
    assert res.output_names == ("e", "x") and res.input_names == ("f", "r")
    assert res.command_names == ("f",) and res.output_units == ("m", "m")
    np.testing.assert_allclose(res.y, ys, rtol=0, atol=1e-12 * np.abs(ys).max())
    np.testing.assert_allclose(res.input("f"), us, rtol=0, atol=1e-12 * np.abs(us).max())
    np.testing.assert_array_equal(res.input("r"), r)
    np.testing.assert_array_equal(res.u_cmd[:, 0], res.input("f"))
    # the loop tracks: x → r (the PID has an integrator)
    assert abs(res.output("x")[-1] - 0.01) < 1e-5
    assert set(res.compute_us) == {"p50", "p99", "max", "mean"} and res.wall_s > 0


def test_signals_as_spec_array_callable_and_constant_agree(files: tuple[Path, Path]) -> None:
    kp, gp = files
    t = np.arange(1000) * DT
    runs = [
        extender.simulate(kp, plant=gp, inputs={"r": sig}, duration=1.0)
        for sig in ("sine:0.01:3", 0.01 * np.sin(3 * t), lambda tk: 0.01 * math.sin(3 * tk))
    ]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.y, runs[0].y)
    const = extender.simulate(kp, plant=gp, inputs={"r": 0.01}, duration=1.0)
    spec = extender.simulate(kp, plant=gp, inputs={"r": "const:0.01"}, duration=1.0)
    np.testing.assert_array_equal(const.y, spec.y)
    zero = extender.simulate(kp, plant=gp, duration=0.2)
    assert np.all(zero.y == 0.0), "r defaults to 0 and the plant starts at rest"
    with pytest.raises(ValueError, match=r"inputs\['r'\] has shape \(3,\); expected \(1000,\)"):
        extender.simulate(kp, plant=gp, inputs={"r": [1.0, 2.0, 3.0]}, duration=1.0)
    with pytest.raises(ValueError, match="input `f` is driven by the controller"):
        extender.simulate(kp, plant=gp, inputs={"f": 1.0}, duration=0.1)
    with pytest.raises(ValueError, match="input `q` is not an input of plant `msd`"):
        extender.simulate(kp, plant=gp, inputs={"q": 1.0}, duration=0.1)
    with pytest.raises(ValueError, match="inputs is only for plant="):
        extender.simulate(kp, inputs={"r": 1.0}, duration=0.1)


def test_a_python_control_plant_is_exported_on_the_fly(files: tuple[Path, Path]) -> None:
    kp, gp = files
    from_file = extender.simulate(kp, plant=gp, inputs={"r": "step:0.01"}, duration=1.0)
    on_the_fly = extender.simulate(kp, plant=msd(), inputs={"r": "step:0.01"}, duration=1.0)
    np.testing.assert_array_equal(on_the_fly.y, from_file.y)
    assert on_the_fly.output_units == ("m", "")  # taken from the controller where it has one


def test_safety_layer_clamps_and_trips_on_the_generic_plant(tmp_path: Path) -> None:
    """u_max tighter than the file's limits clamps; a destabilising gain trips."""
    pi_controller(tmp_path / "K.json")
    export_msd(tmp_path / "G.json")
    res = extender.simulate(
        tmp_path / "K.json", plant=tmp_path / "G.json", inputs={"r": "step:0.01"},
        duration=1.0, u_max=2.0,
    )  # fmt: skip
    assert np.abs(res.input("f")).max() == 2.0 and res.events["saturated"] > 0
    s = control.tf("s")
    bad = extender.export_controller(
        -500 * (s + 4) / s, tmp_path / "bad.json", inputs=[("e", "m")], outputs=[("f", "N")],
        limits=(-5.0, 5.0),
    )  # fmt: skip
    res = extender.simulate(bad, plant=tmp_path / "G.json", inputs={"r": 0.01}, duration=10.0)
    assert res.latched is not None, res.events
    k0 = int(res.latched_at or 0)
    assert np.all(res.input("f")[k0:] == 0.0) and np.all(res.faults[k0:] != 0)
    assert np.all(res.faults[:k0] == 0)


# --- refusals naming both sides -----------------------------------------------------


@pytest.mark.parametrize(
    ("ctrl_kw", "plant_G", "message"),
    [
        (
            {"inputs": [("e", "mm")]}, None,
            "controller input `e` is in [mm] but plant output `e` is in [m]",
        ),
        (
            {"inputs": [("pos", "m")]}, None,
            "controller input `pos` [m] has no plant output of that name; plant `msd` has "
            "outputs `e` [m], `x` [m]",
        ),
        (
            {"outputs": [("torque", "N m")]}, None,
            "controller output `torque` [N m] has no plant input of that name; plant `msd` "
            "has inputs `f` [N], `r` [m]",
        ),
        (
            {"outputs": [("f", "V")]}, None,
            "controller output `f` is in [V] but plant input `f` is in [N]",
        ),
        (
            {"dt": 2e-3}, None,
            "controller `k` has dt = 0.002 s but plant `msd` has dt = 0.001 s",
        ),
        (
            {}, msd(d_fe=0.5),
            "plant D from input `f` (driven by controller output `f`) to output `e` (read by "
            "controller input `e`) is",
        ),
    ],
)  # fmt: skip
def test_mismatches_are_refused_naming_both_sides(
    tmp_path: Path, rt_bin: Path, ctrl_kw: dict[str, Any], plant_G: Any, message: str
) -> None:
    kp, gp = tmp_path / "K.json", tmp_path / "G.json"
    pi_controller(kp, **ctrl_kw)
    export_msd(gp, plant_G)
    with pytest.raises(LoopMismatchError) as info:
        extender.simulate(kp, plant=gp, duration=0.1)
    assert message in str(info.value)
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{gp}", "--duration", "0.1"],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert res.returncode == 2 and message in res.stderr, res.stderr


def test_a_controller_without_limits_needs_u_max(tmp_path: Path) -> None:
    kp, gp = tmp_path / "K.json", tmp_path / "G.json"
    pi_controller(kp, limits=None)
    export_msd(gp)
    with pytest.raises(ValueError, match=r"controller output `f` \[N\] has no limits"):
        extender.simulate(kp, plant=gp, duration=0.1)
    assert extender.simulate(kp, plant=gp, duration=0.1, u_max=50.0).latched is None


# --- extender-rt --plant lti: --------------------------------------------------------


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    cols = list(zip(*rows[1:], strict=True))
    return {
        name: np.array([float(v) for v in col]) for name, col in zip(rows[0], cols, strict=True)
    }


def test_extender_rt_lti_run_equals_simulate(
    files: tuple[Path, Path], rt_bin: Path, tmp_path: Path
) -> None:
    kp, gp = files
    log = tmp_path / "run.csv"
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{gp}",
         "--input", "r=step:0.01:0.5", "--duration", "2", "--log", str(log), "--json"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    sim = extender.simulate(kp, plant=gp, inputs={"r": "step:0.01:0.5"}, duration=2.0)
    rows = _read_csv(log)
    assert list(rows) == ["t", "e", "x", "f", "r", "cmd:f", "fault"]
    np.testing.assert_array_equal(rows["t"], sim.t)
    for name in ("e", "x"):
        np.testing.assert_array_equal(rows[name], sim.output(name), err_msg=name)
    for name in ("f", "r"):
        np.testing.assert_array_equal(rows[name], sim.input(name), err_msg=name)
    np.testing.assert_array_equal(rows["cmd:f"], sim.u_cmd[:, 0])
    np.testing.assert_array_equal(rows["fault"], sim.faults)
    plant = summary["plant"]
    assert plant["kind"] == "lti" and plant["exogenous"] == ["r"] and plant["estimator"] is None
    assert "force estimator" in plant["estimator_note"]
    assert plant["final_outputs"]["x"] == sim.output("x")[-1]
    assert summary["samples"] == 2000 and summary["faults"]["latched"] is None
    assert {"jitter_us", "compute_us", "overruns", "setup_granted"} <= set(summary)
    # the text report says the same
    txt = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{gp}",
         "--input", "r=step:0.01", "--duration", "0.5"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert txt.returncode == 0, txt.stderr
    assert "plant          lti `msd`" in txt.stdout and "estimator      none" in txt.stdout
    assert "final outputs  e " in txt.stdout


def test_extender_rt_lti_realtime_reports_timing(files: tuple[Path, Path], rt_bin: Path) -> None:
    kp, gp = files
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{gp}",
         "--input", "r=step:0.01", "--duration", "0.3", "--realtime", "--json"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["realtime"] is True and s["samples"] == 300
    assert s["jitter_us"]["max"] >= s["jitter_us"]["p50"] >= 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--input", "r"], "--input is `r`; expected NAME=SPEC"),
        (["--input", "r=ramp:1"], "--input r is `ramp:1`; expected zero | const:VALUE"),
        (["--input", "q=const:1"], "input `q` is not an input of plant `msd`"),
        (["--input", "r=const:1", "--input", "r=zero"], "input `r` is given twice"),
        (["--u-max", "nan"], "--u-max"),
    ],
)
def test_extender_rt_lti_flag_errors(
    files: tuple[Path, Path], rt_bin: Path, args: list[str], message: str
) -> None:
    kp, gp = files
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{gp}", "--duration",
         "0.01", *args],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert res.returncode != 0 and message in res.stderr, res.stderr


def test_extender_rt_refuses_a_bad_plant_file_and_input_without_lti(
    files: tuple[Path, Path], rt_bin: Path, tmp_path: Path
) -> None:
    kp, _ = files
    bad = tmp_path / "bad.json"
    bad.write_text(_text(A=[[0.9, 0.1]]))
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{bad}", "--duration",
         "0.01"],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert res.returncode == 2
    assert "--plant lti: field `A` is 1 × 2; expected a square matrix" in res.stderr
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--input", "r=zero", "--duration", "0.01"],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert res.returncode == 2 and "expected it only with --plant lti:" in res.stderr
    unstable = tmp_path / "u.json"
    with pytest.warns(UnstableSystemWarning):
        export_msd(unstable, msd(k=-40.0))
    res = subprocess.run(
        [str(rt_bin), "run", "--controller", str(kp), "--plant", f"lti:{unstable}",
         "--duration", "0.01"],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    assert res.returncode == 0 and "warning: plant file: A has spectral radius" in res.stderr
