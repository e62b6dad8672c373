"""The controller file and the Rust Controller, against scipy's own discretisation and dlsim.

Reference: ``scipy.signal.cont2discrete`` (and python-control's ``sample_system`` for the
prewarped Tustin map, an independent implementation) followed by ``scipy.signal.dlsim``.
Tolerance 1e-10 relative to the largest output: both sides evaluate the same
recursion in float64, so they differ only by summation order (~1e-15 per step,
growing at most linearly over the 400 steps for these strictly stable systems).
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

import extender
from extender import ControllerFileError, ExtenderError

RTOL = 1e-10


def _random_stable(rng: np.random.Generator, n: int, p: int, m: int) -> control.StateSpace:
    """A random strictly stable continuous system with poles in [-200, -0.5] rad/s."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    poles = -rng.uniform(0.5, 200.0, n)
    # Mix in a few complex pairs through a block-diagonal real form.
    T = np.diag(poles)
    for i in range(0, n - 1, 3):
        w = rng.uniform(1.0, 300.0)
        T[i, i + 1], T[i + 1, i] = w, -w
        T[i + 1, i + 1] = T[i, i]
    A = Q @ T @ Q.T
    return control.ss(
        A, rng.standard_normal((n, p)), rng.standard_normal((m, n)), rng.standard_normal((m, p))
    )


def _reference(K: control.StateSpace, dt: float, method: str, prewarp: float | None):
    abcd = (K.A, K.B, K.C, K.D)
    if method == "zoh":
        return scipy.signal.cont2discrete(abcd, dt, method="zoh")[:4]
    if method == "tustin":
        return scipy.signal.cont2discrete(abcd, dt, method="bilinear")[:4]
    Kd = control.sample_system(K, dt, method="tustin", prewarp_frequency=prewarp)
    return Kd.A, Kd.B, Kd.C, Kd.D


@pytest.mark.parametrize("method", ["tustin", "tustin-prewarp", "zoh"])
@pytest.mark.parametrize("seed", range(12))
def test_step_and_run_match_dlsim(tmp_path, method, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 61))
    p, m = int(rng.integers(1, 3)), int(rng.integers(1, 3))
    K = _random_stable(rng, n, p, m)
    dt, prewarp = 1e-3, (25.0 if method == "tustin-prewarp" else None)
    ctrl = extender.export_controller(K, tmp_path / "k.json", dt=dt, method=method, prewarp=prewarp)
    assert (ctrl.order, ctrl.inputs, ctrl.outputs, ctrl.dt) == (n, p, m, dt)

    Y = rng.standard_normal((400, p))
    Ad, Bd, Cd, Dd = _reference(K, dt, method, prewarp)
    _, U_ref, _ = scipy.signal.dlsim((Ad, Bd, Cd, Dd, dt), Y)
    scale = np.max(np.abs(U_ref))

    U_run = ctrl.run(Y)
    np.testing.assert_allclose(U_run, U_ref, rtol=0, atol=RTOL * scale)
    ctrl.reset()
    U_step = np.array([ctrl.step(y) for y in Y])
    np.testing.assert_allclose(U_step, U_ref, rtol=0, atol=RTOL * scale)


def test_transfer_function_input_and_metadata(tmp_path):
    K = control.tf([2.0, 1.0], [1.0, 3.0])
    ctrl = extender.export_controller(
        K, tmp_path / "k.json", limits=(-1.0, 1.0), mu_upper_peak=0.97, history=[1, 2]
    )
    assert ctrl.metadata["mu_upper_peak"] == 0.97
    assert ctrl.metadata["history"] == [1, 2]
    assert ctrl.output_channels == [("motor_voltage", "V", -1.0, 1.0)]
    # Saturation: a large step saturates at the file's limit.
    assert ctrl.step(100.0)[0] == 1.0
    # The continuous matrices are stored for analysis.
    A, B, C, D = ctrl.continuous
    np.testing.assert_allclose(control.ss2tf(A, B, C, D).num[0][0], [2.0, 1.0], rtol=1e-12)


def test_nonfinite_input_holds_last_output(tmp_path):
    ctrl = extender.export_controller(control.tf([1.0], [1.0, 1.0]), tmp_path / "k.json")
    u1 = ctrl.step(1.0)
    x = ctrl.state
    assert np.array_equal(ctrl.step(math.nan), u1)
    assert np.array_equal(ctrl.state, x)
    assert ctrl.faults == 1
    U = ctrl.run(np.array([1.0, math.inf, 1.0]))
    assert np.all(np.isfinite(U)) and ctrl.faults == 2


def test_integrator_warns_not_rejects(tmp_path):
    ctrl = extender.export_controller(control.tf([1.0], [1.0, 0.0]), tmp_path / "k.json")
    assert any("spectral radius" in w for w in ctrl.warnings)


def test_bad_arguments(tmp_path):
    K = control.tf([1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="dt"):
        extender.export_controller(K, tmp_path / "k.json", dt=0.0)
    with pytest.raises(ValueError, match="method"):
        extender.export_controller(K, tmp_path / "k.json", method="euler")
    with pytest.raises(ValueError, match="prewarp"):
        extender.export_controller(K, tmp_path / "k.json", method="tustin-prewarp")
    with pytest.raises(ValueError, match="continuous"):
        extender.export_controller(control.ss(0.5, 1, 1, 0, 1e-3), tmp_path / "k.json")
    ctrl = extender.export_controller(K, tmp_path / "k.json")
    with pytest.raises(ValueError, match="length 2"):
        ctrl.step([1.0, 2.0])
    with pytest.raises(ValueError, match="shape"):
        ctrl.run(np.zeros((3, 2)))
    with pytest.raises(OSError):
        extender.load_controller(tmp_path / "missing.json")


GOOD = {
    "format": "extender.controller",
    "version": 1,
    "name": "t",
    "dt": 0.001,
    "discretization": "tustin",
    "inputs": [{"name": "force_error", "unit": "N"}],
    "outputs": [{"name": "motor_voltage", "unit": "V", "min": -10.0, "max": 10.0}],
    "A": [[0.5, 0.1], [0.0, 0.2]],
    "B": [[1.0], [0.0]],
    "C": [[1.0, 2.0]],
    "D": [[0.0]],
}


def _with(**changes):
    doc = json.loads(json.dumps(GOOD))
    for key, value in changes.items():
        if value is KeyError:
            del doc[key]
        else:
            doc[key] = value
    return json.dumps(doc)


MALFORMED = [
    ("not json", "this is not json", "JSON"),
    ("truncated", json.dumps(GOOD)[:60], "JSON"),
    ("wrong format", _with(format="other.controller"), "`format`"),
    ("unknown version", _with(version=2), "`version`"),
    ("dt zero", _with(dt=0.0), "`dt`"),
    ("dt negative", _with(dt=-1e-3), "`dt`"),
    ("NaN entry", json.dumps(GOOD).replace("0.5", "NaN"), "`A`"),
    ("1e999 entry", json.dumps(GOOD).replace("0.5", "1e999"), "`A`"),
    ("ragged rows", _with(A=[[0.5, 0.1], [0.0]]), "`A[1]`"),
    ("A not square", _with(A=[[0.5, 0.1, 0.0], [0.0, 0.2, 0.0]]), "`A`"),
    ("B rows", _with(B=[[1.0]]), "`B`"),
    ("C columns", _with(C=[[1.0]]), "`C`"),
    ("D rows", _with(D=[[0.0], [0.0]]), "`D`"),
    ("D columns", _with(D=[[0.0, 0.0]]), "`D`"),
    ("string in matrix", _with(C=[[1.0, "2"]]), "`C[0][1]`"),
    ("missing A", _with(A=KeyError), "`A`"),
    ("missing D", _with(D=KeyError), "`D`"),
    ("matrix not a list", _with(B=3), "`B`"),
    (
        "min > max",
        _with(outputs=[{"name": "v", "unit": "V", "min": 5.0, "max": -5.0}]),
        "`outputs[0].min`",
    ),
    ("outputs count", _with(outputs=[]), "`outputs`"),
    ("absurd order", _with(A=[[]] * 100000), "`A`"),
    ("not an object", "[1, 2, 3]", "(root)"),
    (
        "continuous mismatch",
        _with(continuous={"A": [[1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}),
        "`continuous`",
    ),
]


@pytest.mark.parametrize(("case", "text", "field"), MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_files_name_the_field(tmp_path, case, text, field):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ControllerFileError, match=None) as info:
        extender.load_controller(path)
    assert field in str(info.value), str(info.value)
    assert isinstance(info.value, ExtenderError)
    with pytest.raises(ControllerFileError):
        extender.Controller.from_json(text)


def test_good_file_loads():
    ctrl = extender.Controller.from_json(json.dumps(GOOD))
    assert ctrl.order == 2 and ctrl.warnings == []


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_never_crash(data):
    try:
        extender.Controller.from_json(data.decode("utf-8", errors="replace"))
    except ControllerFileError:
        pass


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=5),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(GOOD)), json_values, max_size=6))
def test_random_json_never_crashes(changes):
    doc = dict(GOOD)
    doc.update(changes)
    try:
        ctrl = extender.Controller.from_json(json.dumps(doc))
    except ControllerFileError:
        return
    # Whatever loads must step without error on finite input.
    u = ctrl.step(np.zeros(ctrl.inputs))
    assert np.all(np.isfinite(u))


def test_anti_windup_choice_and_hanus_conditioning(tmp_path):
    """Hanus for a minimum-phase controller with D != 0: after conditioning on the
    applied u, the state is A x + B y_r with y_r = y + (u_applied - u)/D (by hand);
    a strictly proper ZOH controller (D = 0) falls back to conditional integration;
    a static gain has nothing to condition."""
    K = control.tf([2.0, 1.0], [1.0, 3.0])  # zero at -0.5: minimum phase, D = 2 (Tustin)
    ctrl = extender.export_controller(K, tmp_path / "k.json")
    assert ctrl.anti_windup == "hanus"
    A, B, C, D = ctrl.discrete
    u = ctrl.step(5.0)[0]
    x_prev = np.zeros(A.shape[0])
    ctrl.condition(1.0)
    y_r = 5.0 + (1.0 - u) / D[0, 0]
    np.testing.assert_allclose(ctrl.state, A @ x_prev + B[:, 0] * y_r, rtol=1e-12, atol=1e-15)
    zoh = extender.export_controller(
        control.tf([1.0], [1.0, 1.0]), tmp_path / "z.json", method="zoh"
    )
    assert zoh.anti_windup == "freeze"
    gain = extender.export_controller(control.tf([2.0], [1.0]), tmp_path / "g.json")
    assert gain.anti_windup == "none"
    with pytest.raises(ValueError, match="u_applied"):
        ctrl.condition([1.0, 2.0])


def test_loading_a_controller_whose_schur_iteration_does_not_converge_terminates() -> None:
    """Regression: a 69-state D-K controller (real k_e, α 0.2, 0-100 kN/m) on which
    nalgebra's unbounded Schur iteration never converged, so Controller construction
    (the Hanus anti-windup check) hung the loader and every sweep worker. Bounded
    iterations: it loads, and falls back to conditional integration. In a subprocess
    with a timeout, so a regression fails instead of hanging the suite."""
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).parent / "data" / "controller_schur_nonconvergent.json"
    code = (
        "import extender, sys; k = extender.load_controller(sys.argv[1]); "
        "print(k.order, k.anti_windup)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    order, mode = res.stdout.split()
    assert int(order) == 69 and mode != "hanus"
