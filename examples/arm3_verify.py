"""Re-check a ``design-arm`` output directory on its own, from the files the runtime loads.

    python examples/arm3_verify.py DIR [--config examples/arm3.toml] [--points 4000] [--cells]
    python examples/arm3_verify.py DIR --switching [--human sine:30:12]

For every controller of DIR/arm_model.json's schedule (its continuous realisation, stored
in the controller file) at its own pose: the μ upper and lower bounds of robust
performance on a grid denser than the design's (``--points`` log-spaced from 1e-4 to
1e5 rad/s, and ω = 0), ``robstab`` of the uncertain loop, and 40 seeded ``usample``
closed loops (actuator Δ and k_e drawn on the disk's diameter): their slowest pole and
their performance H∞ norm (``hinfnorm``, which μ < 1 bounds by 1). With ``--cells``, the
schedule's cells again (:func:`extender.verify_schedule` with the config's ``[workspace]``
and ``[verify]``, from the controller files, on the denser grid and with another seed).

With ``--switching``, instead, the switches: :func:`extender.verify_switching` per pair of
neighbouring cells (the dwell N_min the hysteresis enforces at the URDF's joint velocity
limits, the dwell-time certificate N_d, the classic bound, the worst two-switch cycle
radius), then the Rust runtime's schedule (``extender-rt run --plant arm:DIR/arm_model.json``
without ``--controller``, free space, ``--human`` along x, 10 s): its trip, its switch
count, the shortest back-and-forth dwell per pair against that pair's N_d, and the joint
speeds against the URDF's limits (the assumption N_min rests on).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import replace
from pathlib import Path

import control as ct
import numpy as np

from extender import load_controller, verify_schedule, verify_switching
from extender import uncertain as U
from extender.arm import ArmProblem
from extender.arm_experiments import run_arm
from extender.robust import hinfnorm, mu_sweep, robstab
from extender.robust.generalized import musyn_arguments
from extender.robust.systems import lft
from extender.uncertain_ops import usample

ROOT = Path(__file__).resolve().parents[1]


def check_pose(prob: ArmProblem, pose: int, K: ct.StateSpace, om: np.ndarray) -> str:
    """One line: μ bounds and where, robstab's bounds, the samples' worst pole and gain."""
    usys = prob.generalized_plant(pose)
    P, blk, _, _ = musyn_arguments(usys, 3, 3, None)
    sweep = mu_sweep(lft(P, K, 3, 3), np.abs(blk), om)
    peak = int(np.argmax(sweep.upper))
    rs = robstab(U.lft(usys, K), om)
    samples, _ = usample(U.lft(usys, K), 40, seed=100 + pose)
    pole = max(float(np.linalg.eigvals(s.A).real.max()) for s in samples)
    gain = max(float(hinfnorm(s)[0]) for s in samples)
    return (
        f"pose {pose}: order {K.nstates}, μ upper {sweep.peak_upper:.4f} lower "
        f"{float(np.max(sweep.lower)):.4f} at {om[peak]:.3g} rad/s; robstab lower "
        f"{rs.lower:.3f}; 40 samples: slowest pole {pole:.3g} rad/s, performance H∞ "
        f"{gain:.4f}"
    )


def check_switching(out: Path, config: Path, human: str) -> None:
    """The switches: the frozen pairs' certificate, then the runtime's schedule run."""
    chk = verify_switching(out, config=config)
    print(f"hysteresis {chk.hysteresis} rad, URDF velocity limits {chk.velocity} rad/s: "
          f"N_min = {chk.n_min} samples between a switch and the switch back")  # fmt: skip
    print("pair   points  N_min  N_d   classic N   worst cycle radius (n, m)   verdict")
    n_d = {}
    for p in chk.pairs:
        n_d[(p.i, p.j)] = p.n_dwell
        print(f"{p.i}-{p.j}    {p.points:5d}  {p.n_min:5d}  {p.n_dwell:4.0f}  "
              f"{p.n_dwell_classic:10.3g}  {p.cycle_radius:.7f} {p.cycle_at}          "
              f"{p.verdict}", flush=True)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        model = out / "arm_model.json"
        run = run_arm(model, model, Path(tmp) / "log.csv", env="free", human=human,
                      push="1:0", duration=10.0, schedule=True)  # fmt: skip
    sched, lg = run.summary["schedule"], run.log
    sw = sched["switches"]
    back: dict[tuple[int, int], list[int]] = {}
    for a, b in zip(sw, sw[1:], strict=False):
        if a["to"] == b["from"] and b["to"] == a["from"]:
            key = (min(a["from"], a["to"]), max(a["from"], a["to"]))
            back.setdefault(key, []).append(int(b["sample"] - a["sample"]))
    dq = np.vstack([lg[f"dq_true{i}"] for i in range(3)])
    print(f"extender-rt, free space, --human {human} --push 1:0, 10 s: {run.summary['samples']} "
          f"samples, trip {run.summary['trip']}, {sched['switch_count']} switches, samples per "
          f"pose {sched['active_samples']}; max |dq| {np.abs(dq).max(axis=1).round(2).tolist()} "
          f"rad/s")  # fmt: skip
    for key, dwells in sorted(back.items()):
        print(f"  pair {key[0]}-{key[1]}: {len(dwells)} back-and-forth, shortest dwell "
              f"{min(dwells)} samples (N_d {n_d.get(key, float('nan')):.0f})")  # fmt: skip


def main() -> None:
    """Check every scheduled controller of a design directory."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="a design-arm output directory")
    ap.add_argument("--config", type=Path, default=ROOT / "examples" / "arm3.toml")
    ap.add_argument("--points", type=int, default=4000, help="frequencies (log, 1e-4 … 1e5)")
    ap.add_argument("--cells", action="store_true", help="also verify the schedule's cells")
    ap.add_argument("--switching", action="store_true", help="verify the switches instead")
    ap.add_argument("--human", default="sine:30:12", help="--switching's runtime push")
    args = ap.parse_args()
    if args.switching:
        check_switching(args.out, args.config, args.human)
        return
    schedule = json.loads((args.out / "arm_model.json").read_text())["schedule"]
    # the schedule's poses (a design of a subset holds only those)
    prob = replace(ArmProblem.from_toml(args.config), poses=np.array(schedule["poses"]))
    om = np.concatenate([[0.0], np.logspace(-4, 5, args.points)])
    Ks = [ct.ss(*load_controller(args.out / name).continuous) for name in schedule["controllers"]]
    for i, K in enumerate(Ks):
        print(check_pose(prob, i, K, om), flush=True)
    if args.cells and prob.workspace is not None:
        v = dict(prob.verify, seed=int(prob.verify.get("seed", 25)) + 1)  # other samples
        chk = verify_schedule(prob, Ks, prob.workspace, om, **v)
        for c in chk.cells:
            print(
                f"cell {c.index}: {c.points} points ({c.boundary_points} on the boundary); "
                f"worst {np.round(c.worst_pose, 3).tolist()} rad: 1/μ {c.worst_margin:.4f}, "
                f"robstab {c.worst_robstab:.4f}, radius {c.worst_radius:.7f}; {c.passed}",
                flush=True,
            )


if __name__ == "__main__":
    main()
