"""The authenticated UDP bridge through the ``extender-rt`` binary, on 127.0.0.1 only.

The protocol's hostile-client cases (spoofed source, wrong session, bad HMAC, replay,
seq 2^64−1, garbage, a second hello, replayed hellos and a hello flood) are in
``crates/extender-core/tests/udp_hostile.rs``;
here the CLI wiring: keys, the off-loopback rule, the plant fault bit, the dead-plant
bound and the counters in the JSON summary. Each run is 0.2-1 s of simulated time.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import control
import numpy as np
import pytest

import extender

SIM = ["--env", "spring:4000", "--human", "sine:20:6", "--noise", "0.3", "--seed", "5"]


@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("key") / "plant.key"
    path.write_text("ab" * 32 + "\n")
    path.chmod(0o600)
    return path


def _run(rt_bin: Path, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(rt_bin), *args], capture_output=True, text=True, timeout=timeout, check=False
    )


class _Server:
    """``extender-rt plant-server`` on a free loopback port (our own child process)."""

    def __init__(self, rt_bin: Path, *extra: str) -> None:
        self.proc = subprocess.Popen(
            [str(rt_bin), "plant-server", "--listen", "127.0.0.1:0", *SIM, *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line.startswith("listening on "), line + self.proc.stderr.read()  # type: ignore[union-attr]
        self.addr = line.split()[-1]

    def close(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=10)
        return out


def _udp_run(
    rt_bin: Path, k_path: Path, addr: str, *extra: str
) -> subprocess.CompletedProcess[str]:
    return _run(
        rt_bin, "run", "--controller", str(k_path), "--plant", f"udp:{addr}", "--json",
        "--udp-wait-ms", "2000", *SIM, *extra,
    )  # fmt: skip


def test_keyed_session_reports_its_counters(rt_bin: Path, k_path: Path, key: Path) -> None:
    server = _Server(rt_bin, "--once", "--key", str(key))
    try:
        res = _udp_run(rt_bin, k_path, server.addr, "--duration", "0.5", "--key", str(key))
    finally:
        served = server.close()
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    udp = out["udp"]
    assert udp["frames"] == 500 and udp["hellos"] == 1
    for counter in ("bad_datagrams", "bad_auth", "wrong_session", "stale", "out_of_window"):
        assert udp[counter] == 0, counter
    assert udp["plant_failure"] is None and out["faults"]["latched"] is None
    # 500 samples, then the loop's last 0 V command.
    assert "served 1 session(s): 501 commands" in served, served


def test_key_mismatch_fails_the_hello_with_a_clear_error(
    rt_bin: Path, k_path: Path, key: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other.key"
    other.write_text("cd" * 32)
    server = _Server(rt_bin, "--key", str(key))
    try:
        t0 = time.monotonic()
        res = _udp_run(rt_bin, k_path, server.addr, "--duration", "0.5", "--key", str(other))
        took = time.monotonic() - t0
    finally:
        served = server.close()
    assert res.returncode != 0
    assert "did not answer 20 hello(s)" in res.stderr and "same --key" in res.stderr, res.stderr
    assert took < 15.0  # 20 hellos 100 ms apart, not a hang
    assert "21 bad tags" in served, served  # 20 hellos and the bye, all refused


def test_unkeyed_host_against_a_keyed_plant_is_refused(
    rt_bin: Path, k_path: Path, key: Path
) -> None:
    server = _Server(rt_bin, "--key", str(key))
    try:
        res = _udp_run(rt_bin, k_path, server.addr, "--duration", "0.5")
    finally:
        server.close()
    assert res.returncode != 0 and "did not answer" in res.stderr, res.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--plant", "udp:192.0.2.1:9000"], "expected --key FILE"),
        (["plant-server", "--listen", "0.0.0.0:0"], "or --key FILE to serve off loopback"),
        (["run", "--plant", "udp:127.0.0.1:9", "--key", "{short}"], "expected at least 32"),
        (["run", "--plant", "udp:127.0.0.1:9", "--key", "/nonexistent.key"], "--key: cannot read"),
        (["run", "--plant", "udp:127.0.0.1:9", "--key", "/dev/zero"], "a character device"),
        (["run", "--plant", "udp:127.0.0.1:9", "--udp-dead-ms", "0"], "--udp-dead-ms is 0"),
        (["plant-server", "--listen", "127.0.0.1:0", "--session-timeout-ms", "-1"], "-1"),
        # Refused at argument parsing, naming the flag, the value and what is expected.
        (
            ["run", "--plant", "udp:127.0.0.1:0"],
            "invalid value 'udp:127.0.0.1:0' for '--plant <PLANT>': port 0 is not a plant's "
            "port; expected udp:HOST:PORT with PORT in 1..=65535",
        ),
        (["run", "--plant", "udp:127.0.0.1"], "has no port in 1..=65535"),
    ],
)
def test_key_and_address_errors(
    rt_bin: Path, k_path: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    short = tmp_path / "short.key"
    short.write_text("tooshort")
    argv = [a.replace("{short}", str(short)) for a in args]
    if argv[0] == "run":
        argv += ["--controller", str(k_path), "--duration", "0.1"]
    t0 = time.monotonic()
    res = _run(rt_bin, *argv, timeout=20)
    if "udp:127.0.0.1:0" in argv or "udp:127.0.0.1" in argv:
        assert time.monotonic() - t0 < 1.0  # refused at once, no 2 s of hellos
    assert res.returncode != 0
    assert message in res.stderr, res.stderr


def test_plant_status_fault_bit_trips_the_run(rt_bin: Path, k_path: Path) -> None:
    server = _Server(rt_bin, "--once", "--fault-after", "100")
    try:
        res = _udp_run(rt_bin, k_path, server.addr, "--duration", "0.3")
    finally:
        server.close()
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["faults"]["latched"] == "io" and out["faults"]["latched_at_sample"] == 100
    assert out["udp"]["plant_failure"].startswith("the plant reported a fault (status 0x00000001)")


def test_lockstep_against_a_dead_plant_ends_in_bounded_time(rt_bin: Path, k_path: Path) -> None:
    """20 ms waits over 9,900 silent samples would take ~200 s; the 600 ms dead-plant
    bound ends the waiting (the watchdog has latched 0 V well before)."""
    server = _Server(rt_bin, "--once", "--silence-after", "100")
    try:
        t0 = time.monotonic()
        res = _run(
            rt_bin, "run", "--controller", str(k_path), "--plant", f"udp:{server.addr}",
            "--json", "--duration", "10", "--udp-wait-ms", "20", "--udp-dead-ms", "600", *SIM,
        )  # fmt: skip
        took = time.monotonic() - t0
    finally:
        server.close()
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["samples"] == 10_000 and out["faults"]["latched"] == "watchdog"
    assert "no valid frame for" in out["udp"]["plant_failure"]
    assert took < 8.0, took


def test_a_plant_of_another_joint_count_is_refused_both_ways(
    rt_bin: Path, k_path: Path, tmp_path: Path
) -> None:
    # Protocol 4: the hello names the host's joint count, the challenge the plant's.
    # A one-joint run against the served three-joint arm, and the arm's run against the
    # one-joint plant, each fail at the handshake naming both (no session is bound).
    root = Path(__file__).resolve().parents[1]
    model = tmp_path / "arm.json"
    model.write_text(json.dumps({
        "format": "extender-arm", "version": 1,
        "urdf": (root / "examples" / "arm3.urdf").read_text(),
        "gravity": [0, 0, -9.81], "q0": [0.3, -0.6, 0.3]}))  # fmt: skip
    arm = _Server(rt_bin, "--plant", f"arm:{model}")
    try:
        p = _udp_run(rt_bin, k_path, arm.addr, "--duration", "0.2")
    finally:
        out = arm.close()
    assert p.returncode == 2
    assert (
        f"the plant at {arm.addr} carries 3 joint(s), 3 force channel(s); "
        "this run carries 1 joint(s), 1 force channel(s)"
    ) in p.stderr, p.stderr
    assert "served 0 session(s)" in out and "1 hellos of another joint count" in out, out
    k3 = tmp_path / "K3.json"
    extender.export_controller(control.ss([], [], [], np.zeros((3, 3))), k3, dt=1e-3)
    one = _Server(rt_bin)
    try:
        p = _run(rt_bin, "run", "--controller", str(k3), "--plant", f"arm:{model}",
                 "--io", f"udp:{one.addr}", "--duration", "0.2")  # fmt: skip
    finally:
        one.close()
    assert p.returncode == 2
    want = f"--io: the plant at {one.addr} carries 1 joint(s), 1 force channel(s); this run"
    assert want + " carries 3 joint(s)" in p.stderr, p.stderr
