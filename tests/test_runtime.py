"""The runtime pipeline, its safety layer, the UDP bridge and the ``extender-rt`` CLI.

Safety paths are triggered on purpose through ``extender.simulate(inject=...)`` (the
same Rust pipeline as the binary) and checked against what the safety rules say the
output must be; the UDP path is checked against the in-process simulator, run by the
binary itself. No timed asserts: real-time runs only check that they complete and
report their statistics.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import control
import numpy as np
import pytest

import extender
from extender.simulate import FAULT_CODES

#: The loop-behaviour trips switched off (to show what a case does without them).
NO_LOOP_TRIPS = {"sat_fraction": 2.0, "osc_rms_fraction": math.inf, "growth_factor": math.inf}


@pytest.fixture(scope="module")
def k(k_path: Path) -> extender.Controller:
    return extender.load_controller(k_path)


# --- safety paths ------------------------------------------------------------------


def test_nan_frame_gives_zero_volts_and_a_latched_fault_in_that_sample(
    k: extender.Controller,
) -> None:
    r = extender.simulate(k, duration=1.0, inject={"nan_at": 500})
    assert np.all(r.faults[:500] == 0)
    assert r.faults[500] == FAULT_CODES["sensor_invalid"]
    assert np.abs(r.u[400:500]).max() > 1e-3, "the loop was driving before the fault"
    assert np.all(r.u[500:] == 0.0) and np.all(r.faults[500:] == FAULT_CODES["sensor_invalid"])
    assert (r.latched, r.latched_at) == ("sensor_invalid", 500)
    assert np.all(np.isfinite(r.f_h_filt)) and np.all(np.isfinite(r.f_e_hat))


def test_stale_frames_are_held_then_the_watchdog_trips(k: extender.Controller) -> None:
    n = 20
    r = extender.simulate(k, duration=1.0, watchdog_samples=n, inject={"silence_from": 500})
    assert not r.fresh[500:].any() and r.fresh[:500].all()
    # Samples 500 .. 500+n-2 hold the last frame and keep controlling; the n-th stale
    # sample trips the watchdog and outputs 0 V from then on.
    assert np.all(r.faults[: 500 + n - 1] == 0)
    assert np.all(r.q_meas[500 : 500 + n - 1] == r.q_meas[499])
    assert r.latched == "watchdog" and r.latched_at == 500 + n - 1
    assert np.all(r.u[500 + n - 1 :] == 0.0)
    assert r.events["stale"] == 500


def test_over_force_trips(k: extender.Controller) -> None:
    """A 1000 N sensor bias from sample 300: Fs f_h rises towards the bias (the loop
    moves the grip away meanwhile, so the true f_h falls and the crossing takes ~0.1 s);
    the trip happens in the first sample above 800 N, and u is 0 V from then on."""
    r = extender.simulate(
        k, duration=0.6, force_trip=800.0, inject={"bias": 1000.0, "bias_from": 300}
    )
    assert r.latched == "over_force"
    at = r.latched_at
    assert at is not None and 300 < at < 600
    assert np.abs(r.f_h_filt[at]) > 800.0 or np.abs(r.f_e_hat[at]) > 800.0
    assert np.abs(r.f_h_filt[at - 1]) <= 800.0 and np.abs(r.f_e_hat[at - 1]) <= 800.0
    assert np.all(r.u[at:] == 0.0)


def test_saturation_and_slew_rate_limit(tmp_path: Path) -> None:
    """A high-gain controller: the written voltage never leaves ±u_max and never moves
    faster than slew·dt per sample; both are counted; neither is a fault by itself
    (the loop-behaviour trips, which a 400 V command sets off, are off here)."""
    hot = extender.export_controller(control.tf([2.0], [1.0]), tmp_path / "p.json")
    u_max, slew = 2.0, 500.0
    r = extender.simulate(
        hot, duration=1.0, env="spring:4000", human="sine:200:6", alpha=1e-9, u_max=u_max,
        slew=slew, safety=NO_LOOP_TRIPS,
    )  # fmt: skip
    assert np.abs(r.u).max() <= u_max + 1e-12
    assert np.abs(np.diff(r.u)).max() <= slew * 1e-3 + 1e-12
    assert np.isclose(np.abs(r.u).max(), u_max), "the limit was reached"
    assert r.events["saturated"] > 0 and r.events["slew_limited"] > 0
    assert r.latched is None
    # Where neither limit acts (|u_cmd| < u_max and within one slew step of the last
    # output), u is exactly the controller's command.
    prev = np.concatenate([[0.0], r.u[:-1]])
    free = (np.abs(r.u_cmd) < u_max) & (np.abs(r.u_cmd - prev) < slew * 1e-3)
    assert free.sum() > 20
    np.testing.assert_array_equal(r.u[free], r.u_cmd[free])


def test_drops_and_delays_in_process_stay_bounded(k: extender.Controller) -> None:
    r = extender.simulate(k, duration=3.0, inject={"drop_prob": 0.05, "delay": 2})
    assert np.all(np.isfinite(r.u)) and np.abs(r.u).max() <= 10.0
    assert np.abs(r.q).max() < 0.2
    assert 0.03 * 3000 < r.events["stale"] < 0.1 * 3000


# --- the binary --------------------------------------------------------------------


def _sim_args() -> list[str]:
    return ["--env", "spring:4000", "--human", "sine:20:6", "--noise", "0.3", "--seed", "5"]


def _run(rt_bin: Path, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(rt_bin), *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def _csv(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {n: data[n] for n in data.dtype.names or ()}


class _Server:
    """``extender-rt plant-server`` on a free loopback port (our own child process)."""

    def __init__(self, rt_bin: Path, *extra: str) -> None:
        self.proc = subprocess.Popen(
            [str(rt_bin), "plant-server", "--listen", "127.0.0.1:0", *_sim_args(), *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line.startswith("listening on "), line
        self.addr = line.split()[-1]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=10)


def test_udp_loopback_reproduces_the_in_process_run(
    rt_bin: Path, k_path: Path, tmp_path: Path
) -> None:
    """Lock-step UDP on loopback: identical to --plant sim (f64 travels bit-exactly, so
    the tolerance is 0; any protocol slip would shift a whole sample)."""
    common = ["run", "--controller", str(k_path), "--duration", "2", "--json", *_sim_args()]
    sim = _run(rt_bin, *common, "--plant", "sim", "--log", str(tmp_path / "sim.csv"))
    assert sim.returncode == 0, sim.stderr
    server = _Server(rt_bin, "--once")
    try:
        # Lock-step correctness, not timing: wait long enough for a reply even on a
        # loaded CI machine (the 20 ms default once timed out there and held a frame).
        udp = _run(
            rt_bin, *common, "--plant", f"udp:{server.addr}", "--udp-wait-ms", "5000",
            "--log", str(tmp_path / "udp.csv"),
        )  # fmt: skip
    finally:
        server.close()
    assert udp.returncode == 0, udp.stderr
    a, b = _csv(tmp_path / "sim.csv"), _csv(tmp_path / "udp.csv")
    for col in ("q", "f_h", "f_e_hat", "u"):
        np.testing.assert_array_equal(a[col], b[col], err_msg=col)
    assert json.loads(udp.stdout)["faults"]["stale"] == 0


def test_udp_with_drops_and_delay_stays_safe(rt_bin: Path, k_path: Path, tmp_path: Path) -> None:
    """5 % of frames dropped and every frame 2 ms late, in real time: the loop keeps
    running on held frames, nothing runs away, and the output stays within its limit
    (0 V after any latched fault)."""
    server = _Server(rt_bin, "--once", "--drop", "0.05", "--delay-ms", "2")
    try:
        res = _run(
            rt_bin, "run", "--controller", str(k_path), "--plant", f"udp:{server.addr}",
            "--duration", "3", "--realtime", "--json", "--log", str(tmp_path / "d.csv"),
            *_sim_args(),
        )  # fmt: skip
    finally:
        server.close()
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    log = _csv(tmp_path / "d.csv")
    assert out["samples"] == 3000 and len(log["u"]) == 3000
    assert out["faults"]["stale"] > 0.03 * 3000
    assert np.all(np.isfinite(log["u"])) and np.abs(log["u"]).max() <= 10.0
    assert np.abs(log["q"]).max() < 0.2
    faulted = log["fault"] != 0
    assert np.all(log["u"][faulted] == 0.0)


def test_udp_watchdog_when_the_plant_goes_silent(
    rt_bin: Path, k_path: Path, tmp_path: Path
) -> None:
    server = _Server(rt_bin, "--once", "--silence-after", "500")
    try:
        res = _run(
            rt_bin, "run", "--controller", str(k_path), "--plant", f"udp:{server.addr}",
            "--duration", "1", "--json", "--udp-wait-ms", "20", "--watchdog-samples", "20",
            "--log", str(tmp_path / "w.csv"), *_sim_args(),
        )  # fmt: skip
    finally:
        server.close()
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["faults"]["latched"] == "watchdog"
    at = out["faults"]["latched_at_sample"]
    # Frames 0..500 arrive (hello + 500 answers), frame 500 in sample 500; the 20th
    # sample without a new frame (520) trips. A frame later than the 20 ms read wait
    # (a stalled machine) would be read one sample late and shift the trip by one.
    assert 501 + 19 <= at <= 501 + 24
    log = _csv(tmp_path / "w.csv")
    assert np.all(log["u"][at:] == 0.0) and np.abs(log["u"][:at]).max() > 1e-3


def test_realtime_run_reports_statistics_and_the_baseline(rt_bin: Path, k_path: Path) -> None:
    res = _run(
        rt_bin, "run", "--controller", str(k_path), "--duration", "1", "--realtime",
        "--spin-us", "100", "--json", "--baseline-sleep",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["samples"] == 1000 and isinstance(out["overruns"], int)
    assert set(out["jitter_us"]) >= {"p50", "p99", "p999", "max"}
    assert set(out["compute_us"]) >= {"p50", "p99", "max"}
    j = out["jitter_us"]
    assert 0 <= j["p50"] <= j["p99"] <= j["p999"] <= j["max"] + 1
    assert out["baseline_sleep"]["cycles"] == 1000
    # A relative sleep cannot keep the grid: each cycle adds its wake-up latency.
    assert out["baseline_sleep"]["drift_ms"] > 0


def test_stall_probe_attributes_every_overrun(rt_bin: Path, k_path: Path) -> None:
    """``--stall-probe``: each logged overrun gets exactly one class, the classes sum to
    the run's overruns, and without ``--realtime`` the flag is refused by name."""
    res = _run(
        rt_bin, "run", "--controller", str(k_path), "--duration", "1", "--realtime",
        "--spin-us", "100", "--json", "--stall-probe",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    p = out["stall_probe"]
    assert p["nice"] == 19 and p["threshold_us"] == 200.0
    o = p["overruns"]
    assert o["total"] == out["overruns"]
    classes = ("guest_stall", "vcpu_steal", "not_explained", "unobserved", "not_logged")
    assert sum(o[c] for c in classes) == o["total"]
    assert p["steal_samples"] > 0 and 0.0 <= p["watched_fraction"] <= 1.0
    assert all(s["len_us"] > 200.0 for s in p["longest_stalls"])
    bad = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "1", "--stall-probe")
    assert bad.returncode != 0 and "--stall-probe" in bad.stderr and "--realtime" in bad.stderr


def test_sigint_stops_cleanly_and_flushes_the_log(
    rt_bin: Path, k_path: Path, tmp_path: Path
) -> None:
    log = tmp_path / "int.csv"
    proc = subprocess.Popen(
        [str(rt_bin), "run", "--controller", str(k_path), "--duration", "60", "--realtime",
         "--json", "--log", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(0.7)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    summary = json.loads(out)
    assert summary["stopped"] is True and 0 < summary["samples"] < 60_000
    rows = _csv(log)
    assert len(rows["t"]) == summary["samples"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--controller", "/nonexistent/k.json"], "cannot read controller file"),
        (["run", "--controller", "{k}", "--env", "bogus:1"], "--env is `bogus:1`; expected free"),
        (["run", "--controller", "{k}", "--env", "spring:-5"], "env.k is -5"),
        (["run", "--controller", "{k}", "--human", "sine:1"], "--human is `sine:1`"),
        (["run", "--controller", "{k}", "--plant", "serial:0"], "--plant is `serial:0`"),
        (["run", "--controller", "{k}", "--duration=-1"], "--duration is -1"),
        (["run", "--controller", "{k}", "--hm", "9"], "hm is 9; expected a value in [2, 3]"),
        (["plant-server", "--listen", "0.0.0.0:0"], "expected a loopback address"),
    ],
)
def test_cli_errors_are_clear_and_nonzero(
    rt_bin: Path, k_path: Path, args: list[str], message: str
) -> None:
    argv = [a.replace("{k}", str(k_path)) for a in args]
    if argv[0] == "run" and not any(a.startswith("--duration") for a in argv):
        argv += ["--duration", "0.01"]
    res = _run(rt_bin, *argv)
    assert res.returncode != 0
    assert message in res.stderr, res.stderr


def test_bad_controller_file_is_named(rt_bin: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "extender.controller", "version": 7}')
    res = _run(rt_bin, "run", "--controller", str(bad))
    assert res.returncode != 0 and "version" in res.stderr


def test_python_cli_simulate(k_path: Path, tmp_path: Path) -> None:
    from extender.cli import main

    out = tmp_path / "r.npz"
    assert main(["simulate", str(k_path), "--duration", "0.5", "--out", str(out)]) == 0
    data = np.load(out)
    assert data["t"].shape == (500,) and math.isfinite(float(data["u"].max()))
    assert os.path.getsize(out) > 0


def test_unpermitted_rt_setup_warns_and_keeps_running(rt_bin: Path, k_path: Path) -> None:
    """A CPU that does not exist: a clear warning, the loop still runs to the end and
    the JSON says the pin was not granted. An out-of-range priority is a flag error."""
    res = _run(
        rt_bin, "run", "--controller", str(k_path), "--duration", "0.2", "--realtime",
        "--cpu", "999", "--json",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "warning: pinning to CPU 999 failed" in res.stderr
    out = json.loads(res.stdout)
    assert out["samples"] == 200 and out["setup_granted"]["cpu"] is False
    res = _run(rt_bin, "run", "--controller", str(k_path), "--rt-priority", "200")
    assert res.returncode == 2 and "--rt-priority" in res.stderr and "1..=99" in res.stderr


def test_realtime_alone_asks_for_the_good_configuration(rt_bin: Path, k_path: Path) -> None:
    """`--realtime` by itself: spin 400 µs, SCHED_FIFO 50, a CPU pin and mlockall are all
    requested, and the report says item by item what the OS granted (whatever this
    machine permits; the run completes either way)."""
    res = _run(
        rt_bin, "run", "--controller", str(k_path), "--duration", "0.3", "--realtime", "--json"
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out["setup_granted"]) == {"mlock", "cpu", "sched_fifo", "spin"}
    assert all(isinstance(v, bool) for v in out["setup_granted"].values())
    text = " | ".join(out["setup"])
    assert "spin 400 µs" in text and "SCHED_FIFO priority 50" in text
    assert "mlock" in text and "CPU" in text
    for item, ok in out["setup_granted"].items():
        if not ok:
            assert "warning" in res.stderr, item
    res = _run(rt_bin, "run", "--controller", str(k_path), "--duration", "0.2", "--realtime")
    assert res.returncode == 0 and "setup sched_fifo" in res.stdout


def test_two_measurement_controller_sees_fs_fh_and_fe_hat(tmp_path: Path) -> None:
    """A 2-input controller [g, −α g] acting on [Fs f_h, f̂_e] is the 1-input controller
    g acting on y = Fs f_h − α f̂_e: identical runs (up to float association, 1e-12)."""
    g, alpha = 0.02, 0.1
    one = extender.export_controller(control.tf([g], [1.0]), tmp_path / "one.json")
    two = extender.export_controller(
        control.ss([], [], [], [[g, -alpha * g]]), tmp_path / "two.json",
        inputs=[("f_h", "N"), ("f_e_hat", "N")],
    )  # fmt: skip
    assert two.inputs == 2
    a = extender.simulate(one, alpha=alpha, duration=1.0)
    b = extender.simulate(two, alpha=alpha, duration=1.0)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-12)
    assert np.abs(a.u).max() > 1e-2


# --- loop-behaviour trips and anti-windup (issue 16 item 1) -----------------------


def _export(tmp_path: Path, K: control.TransferFunction, name: str) -> extender.Controller:
    return extender.export_controller(K, tmp_path / f"{name}.json", limits=(-10, 10))


def _oscillating(tmp_path: Path) -> extender.Controller:
    """Poles at +1 ± 50j (a band-pass at 8 Hz, unstable as a controller)."""
    s = control.tf("s")
    return _export(tmp_path, 1e-3 * 2501 * s / ((s - 1) ** 2 + 2500), "osc")


def test_limit_cycle_against_the_spring_trips_oscillation(tmp_path: Path) -> None:
    """The issue's case: poles at +1 ± 50j against the spring. Without the loop trips
    (and without anti-windup, as before) it is a ±10 V limit cycle at ~8 Hz, saturated
    most of the run, several hundred N on the human, and no fault. Now the oscillation
    trip latches within 1 s (measured 0.66 s) and the output is 0 V from then on."""
    k = _oscillating(tmp_path)
    before = extender.simulate(
        k, env="spring:4000", duration=5.0, safety={**NO_LOOP_TRIPS, "anti_windup": False}
    )
    sat = np.mean(np.abs(before.u) >= 10 - 1e-9)
    cycles = np.count_nonzero(np.diff(np.sign(before.u)) != 0) / 2 / 5.0
    assert before.latched is None and sat > 0.7 and 6 < cycles < 12
    assert np.abs(before.f_h).max() > 400
    r = extender.simulate(k, env="spring:4000", duration=5.0)
    assert r.latched == "oscillation" and r.latched_at is not None
    assert r.latched_at < 1000, r.latched_at
    assert np.all(r.u[r.latched_at :] == 0.0)
    assert r.events["oscillation"] == 1


def test_unstable_pole_in_free_space_trips(tmp_path: Path) -> None:
    """K = 5/(s − 5) (a pole at +5 rad/s) in free space: without the trips a limit cycle
    saturated most of the run and no fault; now a loop trip within 1 s."""
    s = control.tf("s")
    k = _export(tmp_path, 5 / (s - 5), "p5")
    before = extender.simulate(
        k, env="free", duration=5.0, safety={**NO_LOOP_TRIPS, "anti_windup": False}
    )
    assert before.latched is None and np.mean(np.abs(before.u) >= 10 - 1e-9) > 0.5
    r = extender.simulate(k, env="free", duration=5.0)
    assert r.latched in {"oscillation", "sustained_saturation", "controller_growth"}
    assert r.latched_at is not None and r.latched_at < 1000, (r.latched, r.latched_at)
    assert np.all(r.u[r.latched_at :] == 0.0)


def test_sustained_saturation_trips_at_the_documented_time(tmp_path: Path) -> None:
    """A static gain (0.1 V/N) pushed into a 1 V limit by a steady 60 N push into the
    spring and held there (no oscillation, the command ~4 V stays below 10 x u_max):
    the trip comes in the sample where d_k = d_{k−1} + (s_k − d_{k−1}) dt/τ (τ = 1 s)
    first exceeds 0.9; saturated throughout, that is k = ceil(ln 0.1 / ln(1 − 1e-3))
    = 2302 samples after the first saturated one."""
    k = _export(tmp_path, control.tf([0.1], [1.0]), "gain")
    human = ([0.0, 10.0], [60.0, 60.0])
    r = extender.simulate(k, env="spring:4000", human=human, duration=4.0, noise_std=0.0, u_max=1.0)
    assert r.latched == "sustained_saturation", r.latched
    # The documented average, recomputed here from the logged commands.
    sat = np.abs(r.u_cmd) > 1.0
    d, crossed = 0.0, None
    for i, s_i in enumerate(sat):
        d += (float(s_i) - d) * 1e-3
        if d > 0.9:
            crossed = i
            break
    assert crossed == r.latched_at, (crossed, r.latched_at)
    # Mostly saturated from the first saturated sample: close to the closed form.
    first = int(np.argmax(sat))
    k_cross = math.ceil(math.log(0.1) / math.log(1 - 1e-3))
    assert k_cross <= r.latched_at - first + 1 <= k_cross + 100, (first, r.latched_at)


def test_runaway_command_trips_controller_growth(tmp_path: Path) -> None:
    """An unclamped command beyond 10 x u_max for 50 samples in a row (5 V/N against a
    1 V limit and a 30 N push: ~100 V asked of a 1 V actuator) trips
    `controller_growth` in the 50th such sample, long before the saturation average."""
    # No file limits: the logged command is the unclamped one the trip watches.
    k = extender.export_controller(control.tf([5.0], [1.0]), tmp_path / "hot.json")
    human = ([0.0, 10.0], [30.0, 30.0])
    # The high-gain loop also chatters at the 1 V limit; the oscillation trip is off
    # here to isolate the growth trip.
    r = extender.simulate(
        k, env="spring:4000", human=human, duration=2.0, noise_std=0.0, u_max=1.0,
        safety={"osc_rms_fraction": math.inf},
    )  # fmt: skip
    assert r.latched == "controller_growth", r.latched
    beyond = np.abs(r.u_cmd) > 10 * 1.0
    at = r.latched_at
    assert at is not None and at >= 50
    # The trip sample ends the first run of 50 consecutive runaway samples.
    assert beyond[at - 49 : at + 1].all() and not beyond[at - 50]
    runs = np.convolve(beyond[:at].astype(int), np.ones(50, dtype=int), "valid")
    assert runs.max() < 50, "no earlier run of 50"


def test_windup_after_the_human_lets_go(tmp_path: Path) -> None:
    """u_max 2 V (tighter than the file's ±10 V), the human pushes 100 N into the spring
    for 2.5 s and lets go. Without anti-windup the integrator has wound up and the
    output stays saturated for seconds; with it (the default) it leaves saturation
    within 0.05 s of the release."""
    from extender.simulate import demo_controller

    k = demo_controller(tmp_path / "pi.json")
    human = ([0.0, 0.5, 0.51, 3.0, 3.01, 15.0], [0.0, 0.0, 100.0, 100.0, 0.0, 0.0])

    def release_time(anti_windup: bool) -> float:
        r = extender.simulate(
            k, env="spring:4000", human=human, duration=15.0, u_max=2.0,
            safety={**NO_LOOP_TRIPS, "anti_windup": anti_windup},
        )  # fmt: skip
        assert r.latched is None
        sat = np.abs(r.u) >= 2.0 - 1e-9
        assert sat[(r.t > 1.0) & (r.t < 3.0)].mean() > 0.8, "saturated while pushing"
        after = np.where(sat & (r.t > 3.01))[0]
        return float(r.t[after[-1]] - 3.01) if len(after) else 0.0

    assert release_time(False) > 1.0
    assert release_time(True) < 0.05


@pytest.mark.parametrize("name", ["spring", "wire"])
def test_a_stabilising_design_does_not_trip_in_the_experiments(
    k: extender.Controller, name: str
) -> None:
    """The paper's experiments (20 N intention at 0.5 rad/s, spring and wire) with a
    stabilising controller run to the end without a loop trip; the largest of each
    detector stays far from its threshold. (The μ designs' experiments run the same
    pipeline in tests/test_reproduce.py.)"""
    from extender.paper.experiments import run_experiment

    r = run_experiment(k, name, duration=20.0)
    assert r.sim.latched is None and r.stable
    assert r.sim.events["sustained_saturation"] == 0 and r.sim.events["oscillation"] == 0


def test_alpha_has_one_rule(tmp_path: Path, k: extender.Controller, rt_bin: Path) -> None:
    """0 < α ≤ 1 everywhere (the paper's "scaled down ratio"): simulate and extender-rt
    refuse 0, −0.1, 1.5 and NaN, naming alpha / --alpha, and accept 1."""
    for bad in (0.0, -0.1, 1.5, math.nan, math.inf):
        with pytest.raises(
            ValueError, match=r"alpha is .*; expected a force feedback ratio in \(0, 1\]"
        ):
            extender.simulate(k, alpha=bad, duration=0.01)
    assert extender.simulate(k, alpha=1.0, duration=0.01).latched is None
    kp = tmp_path / "k.json"
    extender.export_controller(control.tf([0.01], [1.0]), kp)
    for bad in ("-0.1", "nan", "0", "1.5"):
        res = _run(rt_bin, "run", "--controller", str(kp), "--alpha", bad, "--duration", "0.01")
        assert res.returncode == 2, bad
        assert f"'{bad}' for '--alpha" in res.stderr and "(0, 1]" in res.stderr, res.stderr
        assert "--controller" not in res.stderr


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        ("--watchdog-samples", "4294967295", "1..=1000"),
        ("--watchdog-samples", "0", "1..=1000"),
        ("--force-trip", "inf", "(0, 2000] N"),
        ("--force-trip", "-5", "(0, 2000] N"),
        ("--u-max", "1e9", "(0, 10] V"),
        ("--u-max", "nan", "(0, 10] V"),
        ("--slew", "nan", "> 0 V/s"),
        ("--sat-fraction", "0", "--sat-fraction is 0"),
        ("--osc-cutoff", "nan", "--osc-cutoff is NaN"),
    ],
)
def test_flags_have_bounds(
    rt_bin: Path, k_path: Path, flag: str, value: str, expected: str
) -> None:
    res = _run(rt_bin, "run", "--controller", str(k_path), flag, value, "--duration", "0.01")
    assert res.returncode == 2, res.stdout
    assert flag in res.stderr and expected in res.stderr, res.stderr


def test_loop_trip_is_reported_with_its_reason(rt_bin: Path, tmp_path: Path) -> None:
    """extender-rt names the trip and says why, in text and JSON."""
    _oscillating(tmp_path)
    kp = tmp_path / "osc.json"
    res = _run(rt_bin, "run", "--controller", str(kp), "--duration", "3", "--json")
    assert res.returncode == 0, res.stderr
    f = json.loads(res.stdout)["faults"]
    assert f["latched"] == "oscillation" and f["oscillation"] == 1
    assert "faster than a human moves" in f["reason"]
    res = _run(rt_bin, "run", "--controller", str(kp), "--duration", "3")
    assert "fault latched  oscillation at sample" in res.stdout


def test_controller_nonfinite_output_counts_and_holds(tmp_path: Path) -> None:
    """A controller whose state overflows (x+ = 1e200 x + y): step/run count the fault
    and hold the last good output, as the runtime does; nothing non-finite comes out."""
    text = json.dumps(
        {
            "format": "extender.controller", "version": 1, "name": "blowup", "dt": 0.001,
            "discretization": "zoh",
            "inputs": [{"name": "force_error", "unit": "N"}],
            "outputs": [{"name": "motor_voltage", "unit": "V"}],
            "A": [[1e200]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]],
        }
    )  # fmt: skip
    ctrl = extender.Controller.from_json(text)
    U = ctrl.run(np.full(10, 1e200))
    assert np.all(np.isfinite(U)) and ctrl.faults > 0
    ctrl.reset()
    outs = [ctrl.step(1e200)[0] for _ in range(10)]
    assert all(math.isfinite(u) for u in outs) and ctrl.faults > 0
