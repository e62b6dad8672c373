"""What a MATLAB user expects of robust-control results besides their numbers: they
pickle (round trip: equal matrices and fields), they plot (``result.plot(path, ax)``:
a valid PNG, the plotted data equal to the result's arrays, matplotlib imported only on
use), and musyn refuses a discrete plant by naming its timebase."""

from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from extender import uncertain as U
from extender.robust import MusynResult, mu_sweep, musyn, robstab, wcgain

sys.path.insert(0, str(Path(__file__).parent))
from test_dk import BLK, _small_plant  # noqa: E402

OMEGA = np.logspace(-3, 3, 20)
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run() -> MusynResult:
    """One D-K iteration of test_dk's small problem (20 frequencies: ~1 s)."""
    P = _small_plant()
    return musyn(P, BLK, 1, 1, iterations=1, dscale_order=2, omega=OMEGA, progress=False)


@pytest.fixture(scope="module")
def loop() -> U.UncertainPlant:
    """k/(s+1) in unit negative feedback, k in 0.5 ... 1.5, and a complex input gain."""
    k = U.ureal("k", 1.0, percent=50)
    c = U.ucomplex("c", 1.0, radius=0.2)
    d = U.ultidyn("d", (1, 1), bound=0.1)
    return U.feedback(k * c * (1 + d) * control.tf([1.0], [1.0, 1.0]))


def _same_ss(a: control.StateSpace, b: control.StateSpace) -> None:
    for m in "ABCD":
        np.testing.assert_array_equal(getattr(a, m), getattr(b, m))
    assert a.dt == b.dt and a.input_labels == b.input_labels
    assert a.output_labels == b.output_labels


def _same(a: object, b: object) -> None:
    """Field by field: systems by matrices, arrays exactly, the rest by ==."""
    if isinstance(a, control.StateSpace):
        _same_ss(a, b)  # type: ignore[arg-type]
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)  # type: ignore[arg-type]
    elif dataclasses.is_dataclass(a) and not isinstance(a, type):
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            _same(a[key], b[key])
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b)
    else:
        assert a == b


def test_a_real_musyn_result_pickles(run: MusynResult) -> None:
    back = pickle.loads(pickle.dumps(run))
    _same(run, back)
    assert back.mu_upper_peak == run.mu_upper_peak
    _same(run.history[0], pickle.loads(pickle.dumps(run.history[0])))  # DKIteration


def test_sweeps_robstab_wcgain_and_plants_pickle(loop: U.UncertainPlant) -> None:
    sw = mu_sweep(control.ss([[-1.0]], [[1.0]], [[2.0]], [[0.0]]), [[1, 1]], OMEGA)
    rs, wc = robstab(loop, OMEGA), wcgain(loop, OMEGA)
    assert any(isinstance(v, control.StateSpace) for v in rs.delta.values())  # the ultidyn
    for obj in (sw, rs, wc, loop):
        _same(obj, pickle.loads(pickle.dumps(obj)))


def _png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG and b"IHDR" in data[:16] and data.rstrip().endswith(b"IEND\xaeB`\x82")


def test_plots_write_pngs_of_the_results_arrays(
    run: MusynResult, loop: U.UncertainPlant, tmp_path: Path
) -> None:
    sw = mu_sweep(control.ss([[-1.0]], [[1.0]], [[2.0]], [[0.0]]), [[1, 1]], OMEGA)
    rs, wc = robstab(loop, OMEGA), wcgain(loop, OMEGA)
    ax = sw.plot(tmp_path / "sweep.png")
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), sw.omega)
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), sw.upper)
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), sw.lower)
    ax = rs.plot(tmp_path / "robstab.png")
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), rs.mu_upper)
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), rs.mu_lower)
    ax = wc.plot(tmp_path / "wcgain.png")
    assert set(ax.lines[0].get_ydata()) == {wc.upper} and set(ax.lines[1].get_ydata()) == {wc.lower}
    assert set(ax.lines[2].get_ydata()) == {wc.nominal}
    ax = run.plot(tmp_path / "musyn.png")
    for i, up in enumerate(run.upper):
        np.testing.assert_array_equal(ax.lines[i].get_ydata(), up)
    np.testing.assert_array_equal(ax.lines[len(run.upper)].get_ydata(), run.lower[run.best])
    for name in ("sweep", "robstab", "wcgain", "musyn"):
        _png(tmp_path / f"{name}.png")
    # on a caller's axes: drawn there, the same Axes returned, no file without a path
    from matplotlib.figure import Figure

    fig = Figure()
    mine = fig.add_subplot()
    assert sw.plot(ax=mine) is mine and mine.figure is fig
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "musyn.png", "robstab.png", "sweep.png", "wcgain.png",
    ]  # fmt: skip


def test_importing_the_toolbox_adds_no_matplotlib_module() -> None:
    """python-control 0.10 imports matplotlib.pyplot itself (``import control``), so the
    check is what extender adds on top: no further matplotlib module, and the plotting
    module not loaded, until a plot is drawn."""
    code = (
        "import sys, control\n"
        "before = {m for m in sys.modules if m.startswith('matplotlib')}\n"
        "import extender, extender.robust, extender.uncertain, extender.uncertain_ops\n"
        "after = {m for m in sys.modules if m.startswith('matplotlib')}\n"
        "print(sorted(after - before), 'extender.robust.plotting' in sys.modules)\n"
        "import numpy as np\n"
        "sw = extender.robust.mu_sweep(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]),\n"
        "                              [[1, 1]], np.logspace(-1, 1, 3))\n"
        "sw.plot()\n"
        "print('extender.robust.plotting' in sys.modules,\n"
        "      'matplotlib.backends.backend_agg' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[] False", "True True"]


def test_musyn_on_a_discrete_plant_is_dk_on_the_unit_circle() -> None:
    """D-K on test_dk's small plant sampled by ZOH at 100 Hz. Checked independently of
    the bilinear twin the design runs on: μ of the returned discrete closed loop,
    recomputed by mu_sweep on z = e^{jωT}, equals the result's bounds (measured 2.6e-10
    relative; 1e-6 leaves room for the μ optimiser's stopping on other matrices), its
    poles are inside the unit circle, and D-K lowers μ (measured 1.173 -> 0.841)."""
    T = 0.01
    Pd = control.c2d(_small_plant(), T, method="zoh")
    om = np.logspace(-3, np.log10(0.9 * np.pi / T), 30)
    seen: list[object] = []

    def score(K: control.StateSpace) -> float:
        seen.append(K.dt)
        return 1.0  # every iterate ranks the same: only what score is given matters

    r = musyn(Pd, BLK, 1, 1, iterations=1, dscale_order=3, omega=om, progress=False)
    assert r.K.dt == T and r.CL.dt == T
    np.testing.assert_array_equal(r.omega, om)
    assert np.max(np.abs(np.linalg.eigvals(r.CL.A))) < 1.0
    sw = mu_sweep(r.CL, BLK, om)
    np.testing.assert_allclose(sw.upper, r.upper[r.best], rtol=1e-6)
    np.testing.assert_allclose(sw.lower, r.lower[r.best], rtol=1e-6, atol=1e-9)
    assert r.history[1].mu_upper_peak < 0.8 * r.history[0].mu_upper_peak
    assert all(0 < h.omega_peak < np.pi / T for h in r.history)
    assert r.history[r.best].omega_peak in set(om)  # mapped back onto the user's grid
    # the final polish's chain record too (final_gamma_tol, tests/test_dk_polish.py)
    assert r.unpolished is not None and r.unpolished.omega_peak in set(om)
    _same(r, pickle.loads(pickle.dumps(r)))
    musyn(Pd, BLK, 1, 1, iterations=0, omega=om, progress=False, score=score)
    assert seen and set(seen) == {T}  # score sees the discrete controller


def test_musyn_refuses_bad_discrete_arguments_by_name() -> None:
    P = _small_plant()
    Pd = control.c2d(P, 0.01)
    with pytest.raises(ValueError, match=r"omega spans .* expected frequencies in \(0, π/dt"):
        musyn(Pd, BLK, 1, 1, iterations=0, omega=np.logspace(-1, 3, 5), progress=False)
    with pytest.raises(ValueError, match="musyn: P.dt is True"):
        musyn(control.ss(P.A, P.B, P.C, P.D, True), BLK, 1, 1, iterations=0, progress=False)
