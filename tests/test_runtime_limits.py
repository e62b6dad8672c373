"""The hostile-user review of ``extender-rt`` and the runtime's bindings: every case is
refused with a message naming the field, the value and what is accepted, or runs and
reports a trip, with nothing lost; never a Rust panic or abort.

1. CSV log: channel names quoted per RFC 4180; duplicate columns refused at setup;
2. dt extremes: samples computed up front and capped; --realtime dt range;
3. long runs: the log is streamed to the file, not held in memory;
4. a trip with non-finite final outputs reports them as null / n/a with the reason;
5. NaN safety limits: ValueError, not PanicException;
6. the 2 GiB record cap in extender-core, for direct ``_core`` callers;
7. ``--plant sim|udp:`` checks the controller's units (the rule of compat.py).
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

import extender
from extender import _core
from extender.simulate import MAX_LOG_BYTES

DT = 1e-3


def _run(rt_bin: Path, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(rt_bin), *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def _plant(
    path: Path,
    *,
    dt: float = DT,
    outputs: tuple[str, str] = ("e", "x"),
    a: float = 0.9,
    x0: float = 0.0,
) -> Path:
    """x+ = a x + 0.1 f, e = r - x, x = x (inputs f [N], r [m]; outputs in m)."""
    doc = {
        "format": "extender.plant", "version": 1, "dt": dt, "name": "p",
        "A": [[a]], "B": [[0.1, 0.0]], "C": [[-1.0], [1.0]], "D": [[0.0, 1.0], [0.0, 0.0]],
        "x0": [x0],
        "inputs": [{"name": "f", "unit": "N"}, {"name": "r", "unit": "m"}],
        "outputs": [{"name": outputs[0], "unit": "m"}, {"name": outputs[1], "unit": "m"}],
    }  # fmt: skip
    path.write_text(json.dumps(doc))
    return path


def _gain(path: Path, *, dt: float = DT, g: float = 2.0) -> Path:
    """u = g e, limited to ±100 N."""
    extender.export_controller(
        control.tf([g], [1.0]), path, dt=dt, inputs=[("e", "m")], outputs=[("f", "N")],
        limits=(-100.0, 100.0),
    )  # fmt: skip
    return path


# --- 1. the CSV log's columns --------------------------------------------------------


def test_channel_names_with_comma_or_newline_are_quoted(rt_bin: Path, tmp_path: Path) -> None:
    g = _plant(tmp_path / "g.json", outputs=("e", "x,pos\nz"))
    log = tmp_path / "run.csv"
    r = _run(rt_bin, "run", "--controller", str(_gain(tmp_path / "k.json")),
             "--plant", f"lti:{g}", "--input", "r=step:0.01", "--duration", "0.05",
             "--log", str(log))  # fmt: skip
    assert r.returncode == 0, r.stderr
    with log.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "e", "x,pos\nz", "f", "r", "cmd:f", "fault"]
    assert len(rows) == 51 and all(len(row) == len(rows[0]) for row in rows)


@pytest.mark.parametrize(
    ("outputs", "want"),
    [
        (("t", "x"), "the time column and plant output `t` would both be column `t`"),
        (("e", "fault"), "plant output `fault` and the fault column would both be column"),
        (("e", "r"), "plant output `r` and plant input `r` would both be column `r`"),
    ],
)
def test_duplicate_log_columns_are_refused_naming_both(
    rt_bin: Path, tmp_path: Path, outputs: tuple[str, str], want: str
) -> None:
    g = _plant(tmp_path / "g.json", outputs=outputs)
    log = tmp_path / "run.csv"
    log.write_text("keep me\n")
    r = _run(rt_bin, "run", "--controller", str(_gain(tmp_path / "k.json")),
             "--plant", f"lti:{g}", "--duration", "0.05", "--log", str(log))  # fmt: skip
    assert r.returncode == 2 and want in r.stderr, r.stderr
    assert "panicked" not in r.stderr
    assert log.read_text() == "keep me\n", "a refused run leaves the file as it was"


# --- 2. dt extremes ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("dt", "flags", "want"),
    [
        (
            1e-300,
            [],
            "--controller dt = 1e-300 s is 9.999999999999999e300 samples; "
            "expected at most 100000000",
        ),
        (1e-300, ["--log", "LOG"], "expected at most 100000000"),
        (1e-9, ["--log", "LOG"], "is 10000000000 samples; expected at most 100000000"),
        (
            1e6,
            ["--realtime"],
            "--realtime with --controller dt = 1000000 s; expected a sample period in [1e-5, 1] s",
        ),
    ],
)
def test_dt_extremes_are_refused_up_front(
    rt_bin: Path, tmp_path: Path, dt: float, flags: list[str], want: str
) -> None:
    g = _plant(tmp_path / "g.json", dt=dt)
    k = _gain(tmp_path / "k.json", dt=dt)
    flags = [str(tmp_path / "run.csv") if f == "LOG" else f for f in flags]
    r = _run(rt_bin, "run", "--controller", str(k), "--plant", f"lti:{g}", "--duration", "10",
             *flags, timeout=30)  # fmt: skip
    assert r.returncode == 2 and want in r.stderr, r.stderr
    assert "panicked" not in r.stderr and "memory allocation" not in r.stderr


def test_a_huge_dt_without_realtime_is_one_sample(rt_bin: Path, tmp_path: Path) -> None:
    g = _plant(tmp_path / "g.json", dt=1e6)
    k = _gain(tmp_path / "k.json", dt=1e6)
    r = _run(rt_bin, "run", "--controller", str(k), "--plant", f"lti:{g}", "--duration", "10",
             "--json", timeout=30)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["samples"] == 1


# --- 3. the log is streamed ----------------------------------------------------------


def _peak_rss_of_child(args: list[str]) -> tuple[subprocess.CompletedProcess[str], int]:
    """Runs ``args`` in a child that reports its own peak RSS (KiB) on stderr's last line."""
    code = (
        "import resource, subprocess, sys\n"
        "r = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
        "sys.stdout.write(r.stdout); sys.stderr.write(r.stderr)\n"
        "rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
        "sys.stderr.write('\\nMAXRSS %d' % rss)\n"
        "sys.exit(r.returncode)\n"
    )
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                       timeout=300, check=False)  # fmt: skip
    rss = int(r.stderr.rsplit("MAXRSS ", 1)[1])
    return r, rss


def test_a_long_logged_run_streams_instead_of_preallocating(rt_bin: Path, tmp_path: Path) -> None:
    """An hour at 1 kHz to /dev/null: 3.6 M samples, which the preallocated log held as
    3.6e6 x 49 bytes = 176 MB before the run started; streamed, the process stays small."""
    g = _plant(tmp_path / "g.json")
    k = _gain(tmp_path / "k.json")
    r, rss_kib = _peak_rss_of_child([str(rt_bin), "run", "--controller", str(k), "--plant",
                                     f"lti:{g}", "--duration", "3600", "--log", "/dev/null",
                                     "--json"])  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["samples"] == 3_600_000
    assert rss_kib < 64 * 1024, f"peak RSS {rss_kib} KiB"


def test_a_streamed_log_keeps_every_row_through_a_trip(rt_bin: Path, k_path: Path,
                                                       tmp_path: Path) -> None:  # fmt: skip
    log = tmp_path / "run.csv"
    r = _run(rt_bin, "run", "--controller", str(k_path), "--plant", "sim", "--duration", "2",
             "--force-trip", "5", "--log", str(log), "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["faults"]["latched"] is not None
    data = np.genfromtxt(log, delimiter=",", names=True)
    assert data.size == out["samples"] == 2000
    assert np.all(np.diff(data["t"]) > 0)


# --- 4. a trip with non-finite final outputs -----------------------------------------


def test_non_finite_final_outputs_are_null_with_the_reason(rt_bin: Path, tmp_path: Path) -> None:
    g = _plant(tmp_path / "g.json", a=1e10, x0=1.0)  # overflows in ~31 samples
    k = _gain(tmp_path / "k.json")
    args = ["run", "--controller", str(k), "--plant", f"lti:{g}", "--duration", "0.1"]
    r = _run(rt_bin, *args, "--json")
    assert r.returncode == 0, r.stderr
    plant = json.loads(r.stdout)["plant"]
    assert plant["final_outputs"] == {"e": None, "x": None}
    note = plant["final_outputs_note"]
    assert "not finite, so not reported: `e`" in note and "tripped sensor_invalid" in note
    t = _run(rt_bin, *args)
    assert t.returncode == 0, t.stderr
    assert "final outputs  e n/a m, x n/a m" in t.stdout
    assert note in t.stdout and "inf" not in t.stdout.split("final outputs")[1].split("\n")[0]
    fine = _plant(tmp_path / "f.json")
    ok = _run(rt_bin, "run", "--controller", str(k), "--plant", f"lti:{fine}",
              "--duration", "0.1", "--json")  # fmt: skip
    assert json.loads(ok.stdout)["plant"]["final_outputs_note"] is None


# --- 5. NaN safety limits ------------------------------------------------------------


def test_nan_limits_are_a_value_error_not_a_panic(k_path: Path) -> None:
    k = extender.load_controller(k_path)
    A, B, C, D = k.discrete
    for limits, want in [
        ([(None, math.nan)], "limits is `NaN for the max of output 0`; expected finite bounds"),
        ([(math.nan, None)], "limits is `NaN for the min of output 0`"),
        ([(math.inf, None)], "limits is `inf for the min of output 0`"),
        ([(1.0, -1.0)], "min 1 > max -1 for output 0"),
    ]:
        with pytest.raises(ValueError) as e:
            _core.simulate_closed_loop(A, B, C, D, k.dt, limits, samples=10)
        assert want in str(e.value)
    with pytest.raises(ValueError, match="u_max is NaN"):
        extender.simulate(k, duration=0.1, u_max=math.nan)
    with pytest.raises(ValueError, match="sat_window_s is NaN"):
        extender.simulate(k, duration=0.1, safety={"sat_window_s": math.nan})


# --- 6. the record cap in extender-core ----------------------------------------------


def test_the_core_caps_the_record_for_direct_callers(k_path: Path, tmp_path: Path) -> None:
    k = extender.load_controller(k_path)
    A, B, C, D = k.discrete
    with pytest.raises(ValueError, match=r"samples is 10000000000: .* 2 GiB"):
        _core.simulate_closed_loop(A, B, C, D, k.dt, [(-10.0, 10.0)], samples=10**10)
    kc = extender.load_controller(_gain(tmp_path / "k.json"))
    g = _core.LtiPlant.from_file(_plant(tmp_path / "g.json"))
    with pytest.raises(
        ValueError, match=r"samples is 10000000000: 10000000000 samples x 7 channels"
    ):
        _core.simulate_lti(kc, g, samples=10**10)
    # the same cap as the Python guard: 2 GiB
    assert MAX_LOG_BYTES == 2 * 1024**3
    ok = _core.simulate_lti(kc, g, samples=100)
    assert ok["t"].shape == (100,)


# --- 7. the extender's channels ------------------------------------------------------


def test_sim_and_udp_refuse_a_controller_in_other_units(rt_bin: Path, tmp_path: Path) -> None:
    path = tmp_path / "k.json"
    extender.export_controller(
        control.tf([1e-3], [1.0]), path, inputs=[("f", "kN")],
        outputs=[("valve_position", "mV")], limits=(-10, 10),
    )  # fmt: skip
    for plant in ("sim", "udp:127.0.0.1:9"):
        r = _run(rt_bin, "run", "--controller", str(path), "--plant", plant, "--duration", "0.1")
        assert r.returncode == 2, r.stderr
        assert "maps f [kN] to valve_position [mV]" in r.stderr, r.stderr
        assert "force measurement [N]" in r.stderr and "motor voltage [V]" in r.stderr
    # the same controller is refused by Python's rule (compat.py) too
    with pytest.raises(ValueError, match=r"maps f \[kN\] to valve_position \[mV\]"):
        extender.simulate(extender.load_controller(path), duration=0.1)
    # no unit: accepted, as compat.py accepts it
    free = tmp_path / "free.json"
    extender.export_controller(control.tf([1e-3], [1.0]), free, inputs=[("y", "")],
                               outputs=[("u", "")], limits=(-10, 10))  # fmt: skip
    r = _run(rt_bin, "run", "--controller", str(free), "--plant", "sim", "--duration", "0.1")
    assert r.returncode == 0, r.stderr
