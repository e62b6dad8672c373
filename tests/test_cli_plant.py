"""The command line for any user's plant: ``extender musyn PLANT.json`` and ``extender analyze
K.json --plant PLANT.json``, end to end through the 1 kHz runtime binary."""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
from example_models import own_plant

import extender
from extender import uncertain as U
from extender.cli import main

ROOT = Path(__file__).resolve().parents[1]
OMEGA = ["--omega", "0.01", "1000", "40"]
UNITS = {"u": "N", "y": "m", "r": "m"}


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def designed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """examples/own_plant.py's uncertain plant saved, and ``extender musyn`` run on it:
    1 D-K iteration from D = I, 40 frequencies, reduced with balred (tol 0.3)."""
    d = tmp_path_factory.mktemp("musyn")
    usys = own_plant()
    usys.units = dict(UNITS)
    plant = usys.save(d / "plant.json", name="msd")
    k_path = d / "K.json"
    argv = ["musyn", str(plant), "--nmeas", "1", "--ncon", "1", "--out", str(k_path)]
    argv += ["--iterations", "1", "--starts", "1", *OMEGA, "--tol", "0.3", "--limits", "-20", "20"]
    rc, out, err = _main([*argv, "--no-progress"])
    return {"dir": d, "plant": plant, "K": k_path, "rc": rc, "out": out, "err": err, "usys": usys}


def test_musyn_writes_a_controller_with_the_plants_channels(designed: dict[str, Any]) -> None:
    assert designed["rc"] == 0, designed["err"]
    ctrl = extender.load_controller(designed["K"])
    assert ctrl.input_channels == [("y", "m")]
    assert [c[:2] for c in ctrl.output_channels] == [("u", "N")]
    assert ctrl.dt == 1e-3
    meta = ctrl.metadata
    # measured on this grid: H∞ alone 2.889, one D-K step 0.955 (28 states), balred 10 states 0.955
    assert float(meta["mu_upper_peak"]) < float(meta["mu_upper_hinf"])  # type: ignore[arg-type]
    assert float(meta["mu_upper_peak"]) < 1.0  # type: ignore[arg-type]
    assert float(meta["mu_upper_reduced"]) < 1.0  # type: ignore[arg-type]
    assert ctrl.order < int(meta["order_full"])  # type: ignore[call-overload]
    out = designed["out"]
    assert out.count("\n") == 1  # one paragraph
    assert f"wrote {designed['K']} (order {ctrl.order}" in out
    assert re.search(r"μ upper \d\.\d{4}, lower \d\.\d{4} \(complex μ", out)


def test_the_controller_runs_against_the_nominal_plant_in_extender_rt(
    designed: dict[str, Any], rt_bin: Path
) -> None:
    G = designed["usys"].nominal()

    def chans(labels: list[str]) -> list[tuple[str, str]]:
        return [(lab, UNITS.get(lab, "")) for lab in labels]

    g_path = designed["dir"] / "G.json"
    extender.export_plant(
        G, g_path, 1e-3, inputs=chans(G.input_labels), outputs=chans(G.output_labels)
    )
    cmd = [str(rt_bin), "run", "--controller", str(designed["K"]), "--plant", f"lti:{g_path}"]
    cmd += ["--input", "r=step:0.01", "--duration", "1", "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["samples"] == 1000
    assert summary["faults"]["latched"] is None
    assert all(np.isfinite(v) for v in summary["plant"]["final_outputs"].values())


def test_analyze_with_plant_matches_musyns_mu(designed: dict[str, Any]) -> None:
    argv = ["analyze", str(designed["K"]), "--plant", str(designed["plant"]), *OMEGA]
    rc, out, _ = _main(argv)
    assert rc == 0
    assert "nominal closed loop stable: True" in out
    m = re.search(r"mu \(complex, robust performance.*upper peak (\d\.\d+)", out)
    assert m, out
    meta = extender.load_controller(designed["K"]).metadata
    assert abs(float(m.group(1)) - float(meta["mu_upper_reduced"])) < 1e-3  # type: ignore[arg-type]
    assert "robstab (mixed μ): stability margin" in out


def _controller(path: Path, inputs: list[tuple[str, str]], outputs: list[tuple[str, str]]) -> Path:
    K = control.ss(
        [[-1.0]],
        [[1.0] * len(inputs)],
        [[1.0]] * len(outputs),
        np.zeros((len(outputs), len(inputs))),
    )
    extender.export_controller(K, path, inputs=inputs, outputs=outputs, limits=(-1, 1))
    return path


def test_analyze_refuses_a_channel_mismatch_naming_both_sides(
    designed: dict[str, Any], tmp_path: Path
) -> None:
    k = _controller(tmp_path / "k.json", [("position", "m")], [("u", "N")])
    rc, out, err = _main(["analyze", str(k), "--plant", str(designed["plant"])])
    assert rc == 1 and not out
    assert err.count("\n") == 1 and err.startswith("extender analyze: error: ")
    assert "input `position` [m] has no plant output of that name" in err
    assert "external outputs `e_p`, `e_u`, `y` [m]" in err
    k = _controller(tmp_path / "k2.json", [("y", "m")], [("force", "N")])
    rc, _, err = _main(["analyze", str(k), "--plant", str(designed["plant"])])
    assert rc == 1
    assert "output `force` [N] has no plant input of that name" in err
    assert "external inputs `r` [m], `n`, `u` [N]" in err
    k = _controller(tmp_path / "k3.json", [("y", "mm")], [("u", "N")])
    rc, _, err = _main(["analyze", str(k), "--plant", str(designed["plant"])])
    assert rc == 1
    assert "input `y` is in [mm] but plant" in err and "is in [m]" in err


def test_analyze_without_plant_refuses_a_controller_for_another_loop(tmp_path: Path) -> None:
    k = _controller(tmp_path / "k.json", [("a", "N"), ("b", "N")], [("motor_voltage", "V")])
    rc, out, err = _main(["analyze", str(k), "--omega", "0.1", "10", "5"])
    assert rc == 1 and not out
    assert "reshape" not in err
    assert "has 2 input(s) (`a` [N], `b` [N]) and 1 output(s)" in err
    assert "--measurement one measures 1 channel(s) and commands 1" in err


def test_analyze_exit_code_through_a_subprocess(tmp_path: Path) -> None:
    import os
    import sys

    k = _controller(tmp_path / "k.json", [("a", "N"), ("b", "N")], [("motor_voltage", "V")])
    env = {**os.environ, "PYTHONPATH": str(Path(extender.__file__).parents[1])}
    done = subprocess.run(
        [sys.executable, "-m", "extender", "analyze", str(k)],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.startswith("extender analyze: error: ") and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda d: d.update(version=3), "field `version` is 3; expected one of"),
        (lambda d: d["A"][0].__setitem__(0, True), "field `A[0][0]` is true; expected a finite"),
        (lambda d: d.pop("blk"), "field `blk` is missing"),
        (lambda d: d.update(extra=1), "unknown key(s) ['extra']"),
    ],
    ids=["version", "bool", "missing", "unknown"],
)
def test_musyn_refuses_a_malformed_plant_file_in_one_line(
    designed: dict[str, Any], tmp_path: Path, edit: Any, expected: str
) -> None:
    doc = json.loads(designed["plant"].read_text())
    edit(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    out = tmp_path / "K.json"
    rc, _, err = _main(["musyn", str(bad), "--nmeas", "1", "--ncon", "1", "--out", str(out)])
    assert rc == 1
    assert err == f"extender musyn: error: {bad}: {err.split(f'{bad}: ', 1)[1]}"
    assert err.count("\n") == 1 and expected in err
    assert not out.exists()


def test_musyn_refuses_bad_arguments_before_any_work(
    designed: dict[str, Any], tmp_path: Path
) -> None:
    plant = str(designed["plant"])
    missing = tmp_path / "nope" / "K.json"
    rc, _, err = _main(["musyn", plant, "--nmeas", "1", "--ncon", "1", "--out", str(missing)])
    assert rc == 1 and "expected a file path in an existing directory" in err
    out = str(tmp_path / "K.json")
    rc, _, err = _main(["musyn", plant, "--nmeas", "3", "--ncon", "1", "--out", out])
    assert rc == 1 and "no performance channel is left" in err
    rc, _, err = _main(
        ["musyn", str(tmp_path / "absent.json"), "--nmeas", "1", "--ncon", "1", "--out", out]
    )
    assert rc == 1 and "absent.json" in err
    discrete = U.UncertainPlant(
        control.sample_system(designed["usys"].P, 1e-3), designed["usys"].blk,
        designed["usys"].elements, designed["usys"].sizes,
    )  # fmt: skip
    d_path = discrete.save(tmp_path / "d.json")
    rc, _, err = _main(["musyn", str(d_path), "--nmeas", "1", "--ncon", "1", "--out", out])
    assert rc == 1 and "musyn designs from a continuous plant" in err


def test_analyze_wires_by_name_not_by_position(tmp_path: Path) -> None:
    """Two measurements listed in the other order in the controller file: the same loop."""
    k = U.ureal("k", 1.0, percent=20)
    parts = [
        U.named(control.tf([1.0], [1.0, 1.0]), "f", "x"),
        k.block("u", "ua"),
        U.combine("f", {"ua": 1.0, "d": 1.0}),
        U.combine("e", {"x": 1.0}),
        U.combine("y1", {"x": 1.0}),
        U.combine("y2", {"x": 2.0}),
    ]
    plant = U.assemble(parts, inputs=["d", "u"], outputs=["e", "y1", "y2"]).save(
        tmp_path / "p.json"
    )

    def analyze(name: str, inputs: list[str], gains: list[float]) -> str:
        K = control.ss([], [], [], [gains])  # u = −0.5 y1 − 0.25 y2: a pole at −2 rad/s
        path = tmp_path / name
        extender.export_controller(
            K, path, name="k", inputs=[(n, "") for n in inputs], outputs=[("u", "")]
        )
        argv = ["analyze", str(path), "--plant", str(plant), "--omega", "0.1", "100", "20"]
        rc, out, err = _main([*argv, "--no-worst-case"])
        assert rc == 0, err
        return out.replace(str(path), "K")

    same = analyze("a.json", ["y1", "y2"], [-0.5, -0.25])
    assert analyze("b.json", ["y2", "y1"], [-0.25, -0.5]) == same
    assert analyze("c.json", ["y2", "y1"], [-0.5, -0.25]) != same  # the gains swapped: another loop


def test_musyn_resumes_from_its_checkpoint(designed: dict[str, Any], tmp_path: Path) -> None:
    ckpt = tmp_path / "dk.json"
    argv = ["musyn", str(designed["plant"]), "--nmeas", "1", "--ncon", "1", "--iterations", "1"]
    argv += ["--starts", "1", *OMEGA, "--checkpoint", str(ckpt), "--no-progress"]
    rc, first, _ = _main([*argv, "--out", str(tmp_path / "K1.json")])
    assert rc == 0 and ckpt.exists()
    rc, again, _ = _main([*argv, "--out", str(tmp_path / "K2.json")])  # nothing left to run
    assert rc == 0
    assert again.split("; controller")[0] == first.split("; controller")[0]
    K1 = extender.load_controller(tmp_path / "K1.json").continuous
    K2 = extender.load_controller(tmp_path / "K2.json").continuous
    assert K1 is not None and K2 is not None
    assert all(np.array_equal(a, b) for a, b in zip(K1, K2, strict=True))
