"""Your own plant: model → musyn → balred → robstab/wcgain → export → run.

A mass-spring-damper, m ẍ + c ẋ + k x = u_a, with an uncertain stiffness k = 40 N/m ± 25 %
and a multiplicative input uncertainty u_a = (1 + W_i Δ) u, ‖Δ‖∞ <= 1 (the actuator is
known to 20 % at low frequency and not at all above ~200 rad/s). The controller tracks a
position reference r from the measured error y = r − x − 0.001 n, u = K y.

Run it (about half a minute on a 2-core machine):

    python examples/own_plant.py

Every step uses the same functions as the extender's own design (README). The extender's
simulator refuses this controller (it measures metres and commands newtons, the extender
loop forces and volts); the plant is exported instead, one plant file per stiffness
(``extender.export_plant``, ZOH at 1 kHz), and the exported controller runs against it
through the Rust runtime twice: ``extender.simulate(ctrl, plant=...)`` and the real-time
binary, ``extender-rt run --controller K.json --plant lti:G.json --input r=step:0.01``.
They are wired by channel name: the plant's input ``force`` is the controller's output,
its input ``r`` is exogenous (the reference step), its output ``position_error`` is the
controller's input, and ``position`` is logged.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np

import extender
from extender import uncertain as U
from extender.robust import balred, hsvd, musyn, robstab, wcgain

M, C = 1.0, 2.0  # kg, N s/m
DT = 1e-3  # s: the runtime's period


def model() -> U.UncertainPlant:
    """The generalized plant: inputs [w…, r, n, u], outputs [z…, e_p, e_u, y]."""
    k = U.ureal("k", 40.0, percent=25)  # N/m
    din = U.ultidyn("din", (1, 1))
    W_i = control.tf([0.1 / 50, 0.1], [1 / 500, 1])  # 10 % at DC, 100 % above ~500 rad/s
    W_p = control.tf([0.5, 0.5], [1.0, 0.01])  # tracking to ~0.5 rad/s, |S| <= 2
    parts = [
        control.tf([1.0], [M, 0.0], inputs="f", outputs="v"),  # ẍ = f / m
        control.tf([1.0], [1.0, 0.0], inputs="v", outputs="x"),
        k.block("x", "fk"),
        U.combine("fc", {"v": C}),
        U.named(W_i, "u", "zi"),  # the uncertainty's input, weighted
        din.block("zi", "pi"),
        U.combine("f", {"u": 1.0, "pi": 1.0, "fk": -1.0, "fc": -1.0}),
        U.combine("err", {"r": 1.0, "x": -1.0}),
        U.named(W_p, "err", "e_p"),
        U.combine("e_u", {"u": 0.01}),  # control effort, N → weighted
        U.combine("y", {"err": 1.0, "n": -0.001}),  # measured error, m (1 mm noise)
    ]
    return U.assemble(parts, inputs=["r", "n", "u"], outputs=["e_p", "e_u", "y"])


def plant(k: float) -> control.StateSpace:
    """The plant the controller runs against: inputs force (N) and the reference r (m),
    outputs the position error r − x (m, the controller's input) and the position x (m)."""
    A = [[0.0, 1.0], [-k / M, -C / M]]
    B = [[0.0, 0.0], [1.0 / M, 0.0]]
    return control.ss(A, B, [[-1.0, 0.0], [1.0, 0.0]], [[0.0, 1.0], [0.0, 0.0]])


def rt_command() -> list[str]:
    """``extender-rt``: on PATH after ``pip install``, else the cargo build."""
    found = shutil.which("extender-rt") or shutil.which(
        "extender-rt", path=str(Path(sys.executable).parent)
    )
    if found:
        return [found]
    built = Path(__file__).resolve().parents[1] / "target" / "release" / "extender-rt"
    if built.exists():
        return [str(built)]
    raise SystemExit("extender-rt not found: pip install . or cargo build --release")


def step_metrics(pos: np.ndarray) -> tuple[float, float, float]:
    """Final position (mean of the last second, m), peak position (m) and 2 % settling
    time (s) of a 1 cm step response sampled at DT."""
    final = float(pos[-1000:].mean())
    peak = float(pos.max())
    settle = np.flatnonzero(np.abs(pos - 0.01) > 0.02 * 0.01)
    t_s = float((settle[-1] + 1) * DT) if settle.size else 0.0
    return final, peak, t_s


def main() -> None:
    t0 = time.perf_counter()
    usys = model()
    print(f"model: P has {usys.P.nstates} states; blocks {usys.blk.tolist()}")
    print(f"  inputs  {usys.P.input_labels}\n  outputs {usys.P.output_labels}")

    om = np.logspace(-2, 3, 50)
    res = musyn(usys, 1, 1, iterations=2, omega=om, progress=False)
    print(
        f"musyn: μ upper {res.mu_upper_peak:.3f}, lower {res.mu_lower_peak:.3f} "
        f"(complex μ, robust performance) with a {res.K.nstates}-state controller"
    )

    hsv = hsvd(res.K)
    # the tail (below 1e-9 of the largest) is rounding noise, different on every machine
    print(f"Hankel singular values of K, largest 12: {np.array2string(hsv[:12], precision=3)}")
    tol = 1e-4 * float(hsv[0])
    K_red = balred(res.K, tol=tol)
    print(f"balred(tol={tol:.2g}): {res.K.nstates} → {K_red.nstates} states")

    # the controller that will run: its uncertain closed loop, analysed with k kept real
    ucl = U.lft(usys, K_red)
    rs = robstab(ucl, om)
    wc = wcgain(ucl, om)
    ks = rs.delta.get("k", float("nan"))
    print(
        f"robstab: nominally stable {rs.nominally_stable}; stability margin "
        f"{rs.lower:.3f}-{rs.upper:.3f} × the declared uncertainty ({rs.mu_kind} μ); the "
        f"smallest destabilising perturbation found has k = {ks:.1f} N/m, with a pole at "
        f"{rs.critical_frequency:.3g} rad/s"
    )
    print(
        f"wcgain: worst-case weighted gain {wc.lower:.3f}-{wc.upper:.3f} (nominal "
        f"{wc.nominal:.3f}; below 1: the performance weights hold for every k and Δ)"
    )

    out = Path(tempfile.mkdtemp())
    ctrl = extender.export_controller(
        K_red, out / "K.json", dt=DT, name="msd-position",
        inputs=[("position_error", "m")], outputs=[("force", "N")], limits=(-20.0, 20.0),
    )  # fmt: skip
    print(f"export: {out / 'K.json'} (order {ctrl.order}, dt {ctrl.dt} s)")
    try:
        extender.simulate(ctrl)
    except ValueError as err:
        print(f"extender.simulate refuses it, as it should: {err}")

    rt = rt_command()
    for k in (30.0, 40.0, 50.0):
        g_path = out / f"G_k{k:.0f}.json"
        extender.export_plant(
            plant(k), g_path, DT, name=f"msd-k{k:.0f}",
            inputs=[("force", "N"), ("r", "m")],
            outputs=[("position_error", "m"), ("position", "m")],
        )  # fmt: skip
        res = extender.simulate(ctrl, plant=g_path, inputs={"r": "step:0.01"}, duration=10.0)
        pos = res.output("position")
        final, peak, t_s = step_metrics(pos)
        print(
            f"run at 1 kHz, k = {k:.0f} N/m: final {final * 1000:.3f} mm of 10, peak "
            f"{peak * 1000:.3f} mm, 2 % settling {t_s:.2f} s (safety: {res.latched or 'no trip'}, "
            f"{res.events['saturated']} samples clamped)"
        )
        # the same loop through the real-time binary, from the files alone
        log = out / f"run_k{k:.0f}.csv"
        cmd = [
            *rt, "run", "--controller", str(out / "K.json"), "--plant", f"lti:{g_path}",
            "--input", "r=step:0.01", "--duration", "10", "--log", str(log), "--json",
        ]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        summary = json.loads(done.stdout)
        with log.open() as fh:
            rows = list(csv.DictReader(fh))
        rt_pos = np.array([float(r["position"]) for r in rows])
        print(
            f"  extender-rt --plant lti:{g_path.name}: {summary['samples']} samples, fault "
            f"{summary['faults']['latched'] or 'none'}, max |position − simulate's| = "
            f"{np.abs(rt_pos - pos).max():.1e} m, compute p99 {summary['compute_us']['p99']:.0f} µs"
        )
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
