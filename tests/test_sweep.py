"""extender sweep: the TOML, the points' keys, Dask runs (local and external), resuming,
a killed worker, failures recorded, the CLI; the engine with a point function that is
not the paper's (tests/sweep_points.py), and a bad ``point`` refused.

The designs are tiny (H∞ only or one D-K iteration, 12 frequencies, order 6) so that
the file runs in about a minute on a loaded 2-core machine: what is tested is the
sweep's machinery and that its numbers are the design's (compared against
``extender.paper.design`` called directly), not the designs' quality.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from extender.cli import main  # noqa: E402
from extender.export import load_controller  # noqa: E402
from extender.paper.design import design  # noqa: E402
from extender.paper.experiments import linear_error, static_error  # noqa: E402
from extender.paper.models import ExtenderProblem  # noqa: E402
from extender.paper.sweep import mode, performance_bound, scaled_problem  # noqa: E402
from extender.sweeps import DEFAULT_POINT, load_spec, sweep  # noqa: E402
from extender.sweeps.runner import _load_done  # noqa: E402
from extender.sweeps.spec import spec_from_dict  # noqa: E402

TINY = """
[base]
k_real = true
[axes]
alpha = [0.1, 0.2]
noise = [0.01, 1e-200]
[design]
iterations = 0
omega = [0.01, 1e5, 12]
order = 6
disturbance = "human"
"""

#: The D-K quantities compared across workers; the same binary with BLAS pinned to one
#: thread and seeded draws computes them bitwise alike, 1e-9 leaves room for a worker
#: on another CPU's BLAS kernels.
NUMERIC = ("mu_upper", "mu_lower", "mu_reduced_upper", "K0", "spring_error_linear")


def _write(tmp: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _same_numbers(a: dict, b: dict) -> None:
    for k in NUMERIC:
        assert math.isclose(float(a[k]), float(b[k]), rel_tol=1e-9), (k, a[k], b[k])


# ------------------------------------------------------------------------ the TOML


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[axis]\nalpha = [0.1]\n", "['axis']"),
        ("[base]\nalpah = 0.1\n", "['alpah']"),
        ("[axes]\nk_emax = [1e4]\n", "['k_emax']"),
        ("[design]\niteration = 1\n", "['iteration']"),
        ("[frontier]\ntol = 0.1\n", "['tol']"),
        ("[evaluate]\nsim = true\n", "['sim']"),
    ],
)
def test_unknown_tables_and_keys_are_refused_by_name(tmp_path, text, named):
    with pytest.raises(ValueError, match="unknown key") as err:
        load_spec(_write(tmp_path, text))
    assert named in str(err.value) and "sweep.toml" in str(err.value)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"axes": {"alpha": [0.1, -0.2]}}, "ExtenderProblem.alpha = -0.2"),
        ({"axes": {"alpha": 0.1}}, r"\[axes\] alpha = 0.1: expected a non-empty list"),
        ({"axes": {"alpha": []}}, "expected a non-empty list"),
        ({"axes": {"k_e_max": [1e4]}, "base": {"k_n": 5e3}}, "k_e_max and \\['k_n'\\]"),
        ({"axes": {"k_e_max": [0.0]}}, "k_e_max = 0.0: expected a stiffness > 0"),
        ({"base": {"alpha": 0.1}, "axes": {"alpha": [0.2]}}, "also set in \\[base\\]"),
        ({"base": {"k_real": 1}}, "k_real = 1: expected true or false"),
        ({"design": {"omega": [1.0, 0.1, 10]}}, r"omega = \[1.0, 0.1, 10\]"),
        ({"design": {"iterations": -1}}, "iterations = -1: expected an integer >= 0"),
        ({"design": {"disturbance": "arm"}}, "disturbance = 'arm'"),
        ({"frontier": {"s_start": 40.0}}, "s_min <= s_start <= s_max"),
        ({"evaluate": {"duration": 1.0}}, "duration = 1.0: expected more than one"),
    ],
)
def test_bad_values_name_the_field_and_the_value(data, message):
    with pytest.raises(ValueError, match=message):
        spec_from_dict(data, "s.toml")


def test_k_e_max_is_the_papers_range():
    spec = spec_from_dict({"axes": {"k_e_max": [25000]}})
    (pt,) = spec.points()
    assert (pt.params["k_n"], pt.params["k_percent"]) == (12500.0, 100.0)
    assert ExtenderProblem(**pt.params) == ExtenderProblem()  # the paper's 0 … 25 000 N/m


def test_keys_are_stable_and_change_with_what_changes_the_result():
    a = spec_from_dict({"axes": {"alpha": [0.1, 0.2]}}).points()
    b = spec_from_dict({"axes": {"alpha": [0.1, 0.2]}}).points()
    assert [p.key for p in a] == [p.key for p in b] and len({p.key for p in a}) == 2
    # an int and a float of the same value are one point
    assert spec_from_dict({"axes": {"k_e_max": [25000]}}).points()[0].key == (
        spec_from_dict({"axes": {"k_e_max": [25000.0]}}).points()[0].key
    )
    for other in (
        {"axes": {"alpha": [0.1]}, "design": {"iterations": 3}},
        {"axes": {"alpha": [0.1]}, "base": {"k_real": True}},
        {"axes": {"alpha": [0.1]}, "frontier": {}},
        {"axes": {"alpha": [0.1]}, "evaluate": {"intention_omega": 1.0}},
    ):
        assert spec_from_dict(other).points()[0].key != a[0].key


def test_the_example_file_is_valid():
    spec = load_spec(Path(__file__).parents[1] / "examples" / "sweep_small.toml")
    assert mode(spec.options) == "frontier" and len(spec.points()) == 6
    assert spec.point == DEFAULT_POINT == "extender.paper.sweep:evaluate_point"


# ------------------------------------------------------------------- one point


def test_performance_scale_and_its_guarantee():
    p = ExtenderProblem()
    assert scaled_problem(p, 2.0).Wpf_num == (720.0,)
    assert abs(performance_bound(p, 2.0) - 0.05) < 1e-12  # 1/(2 · 10)


# ------------------------------------------------------------------ Dask runs


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The tiny sweep on a 2-worker LocalCluster (what ``extender sweep`` starts)."""
    tmp = tmp_path_factory.mktemp("local")
    cfg = _write(tmp, TINY)
    res = sweep(cfg, tmp / "out", workers=2, progress=False)
    return cfg, tmp / "out", res


def test_local_cluster_writes_results_figure_and_controllers(local_run):
    _, out, res = local_run
    assert res.computed == 4 and res.reused == 0
    rows = _csv(out / "results.csv")
    assert [(r["alpha"], r["noise"]) for r in rows] == [
        ("0.1", "0.01"),
        ("0.1", "1e-200"),
        ("0.2", "0.01"),
        ("0.2", "1e-200"),
    ]
    assert [r["status"] for r in rows] == ["ok", "failed", "ok", "failed"]
    assert {r["worker"] for r in rows} <= {"0", "1"}  # LocalCluster names its workers 0, 1
    assert all(float(r["seconds"]) > 0 for r in rows)
    for r in rows:
        pdir = out / "points" / r["key"]
        assert (pdir / "result.json").exists()
        assert (pdir / "controller_reduced.json").exists() == (r["status"] == "ok")
    assert (out / "frontier.png").stat().st_size > 10_000


def test_a_failed_point_is_recorded_with_its_reason(local_run):
    # ε → 0 leaves D21 rank deficient: the H∞ step refuses it, the sweep goes on
    _, _, res = local_run
    assert [r["index"] for r in res.failed] == [1, 3]
    assert all("HinfError" in r["reason"] and "D21" in r["reason"] for r in res.failed)
    assert all("mu_upper" not in r for r in res.failed)


def test_a_point_is_the_design_and_its_closed_forms(local_run):
    """A worker's row against design() called here and the closed forms of experiments."""
    cfg, out, res = local_run
    pt = load_spec(cfg).points()[2]  # alpha 0.2
    problem = ExtenderProblem(**pt.params)
    row = res.rows[2]
    ref = design(
        problem, iterations=0, omega=np.logspace(-2, 5, 12), order=6,
        disturbance="human", progress=False,
    )  # fmt: skip
    assert row["mu_upper"] == ref.mu_full.peak_upper
    assert row["mu_reduced_upper"] == ref.mu_reduced.peak_upper
    assert row["order_reduced"] == ref.K_reduced.nstates == 6
    k0 = complex(np.squeeze(ref.K_reduced(1e-9j)))
    assert row["K0"] == k0.real
    assert row["static_error"] == static_error(k0, alpha=0.2)
    assert row["spring_error_linear"] == linear_error(ref.K_reduced, 0.5, 4000.0, problem=problem)
    assert row["wire_error_linear"] == linear_error(
        ref.K_reduced, 0.5, 20000.0, one_sided=True, problem=problem
    )
    stored = load_controller(out / "points" / row["key"] / "controller_reduced.json")
    assert stored.order == 6


def test_a_rerun_recomputes_nothing(local_run):
    cfg, out, _ = local_run
    before = (out / "results.csv").read_text()
    stamps = {p: p.stat().st_mtime_ns for p in (out / "points").rglob("*.json")}
    t0 = time.perf_counter()
    res = sweep(cfg, out, workers=2, progress=False)
    assert res.computed == 0 and res.reused == 4
    assert time.perf_counter() - t0 < 10  # no cluster was started
    assert (out / "results.csv").read_text() == before
    assert {p: p.stat().st_mtime_ns for p in (out / "points").rglob("*.json")} == stamps


def test_retry_failed_selects_only_the_failed_points(local_run):
    _, out, res = local_run
    pdirs = [out / "points" / r["key"] for r in res.rows]
    assert [_load_done(p, retry_failed=False) is None for p in pdirs] == [False] * 4
    assert [_load_done(p, retry_failed=True) is None for p in pdirs] == [False, True, False, True]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, always torn down.

    Each ``dask worker`` runs its worker process under a nanny, which restarts it when
    it dies (the killed-worker test relies on that, as a real cluster would).
    """
    tmp_path = tmp_path_factory.mktemp("external")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    log = open(tmp_path / "cluster.log", "w")  # noqa: SIM115 - closed in the teardown
    procs = [
        subprocess.Popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--dashboard-address", "127.0.0.1:0"],
            stdout=log, stderr=subprocess.STDOUT,
        )
    ]  # fmt: skip
    try:
        for name in ("ext-a", "ext-b"):
            procs.append(
                subprocess.Popen(
                    [*dask, "worker", addr, "--name", name, "--nthreads", "1",
                     "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0",
                     "--local-directory", str(tmp_path / name)],
                    stdout=log, stderr=subprocess.STDOUT,
                )
            )  # fmt: skip
        with distributed.Client(addr, timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
        yield addr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def test_external_scheduler_gives_the_same_results_named_by_its_workers(
    local_run, external_cluster, tmp_path
):
    cfg, _, local = local_run
    res = sweep(cfg, tmp_path / "out", scheduler=external_cluster, progress=False)
    assert res.computed == 4 and [r["index"] for r in res.failed] == [1, 3]
    rows = _csv(tmp_path / "out" / "results.csv")
    assert {r["worker"] for r in rows} <= {"ext-a", "ext-b"}
    assert all(r["worker_address"].startswith("tcp://127.0.0.1:") for r in rows)
    for a, b in zip(local.rows, rows, strict=True):
        assert (a["key"], a["status"]) == (b["key"], b["status"])
        if a["status"] == "ok":
            _same_numbers(a, b)


def test_a_killed_worker_gets_its_point_rescheduled(local_run, external_cluster, tmp_path):
    """SIGKILL the worker process computing a point: its nanny restarts it, the scheduler
    reschedules the point, the sweep finishes with the same numbers."""
    cfg, _, local = local_run
    killed: dict[str, str] = {}
    # a point that runs for a while (the failing ones stop at once)
    slow = {f"extender-point-{r['key']}" for r in local.rows if r["status"] == "ok"}

    def kill_one(info):
        client, keys = info["client"], set(info["keys"]) & slow

        def target():
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not killed:
                for addr, ks in client.processing().items():
                    mine = [k for k in ks if k in keys]
                    if mine:
                        pid = client.run(os.getpid, workers=[addr])[addr]
                        os.kill(pid, signal.SIGKILL)
                        killed.update(address=addr, key=mine[0].removeprefix("extender-point-"))
                        return
                time.sleep(0.02)

        threading.Thread(target=target, daemon=True).start()

    res = sweep(
        cfg, tmp_path / "out", scheduler=external_cluster, progress=False, on_submit=kill_one
    )
    assert killed, "no point was seen running"
    assert res.computed == 4 and [r["index"] for r in res.failed] == [1, 3]
    by_key = {r["key"]: r for r in res.rows}
    # computed again on another worker process (the killed one's address is gone)
    assert by_key[killed["key"]]["worker_address"] != killed["address"]
    for a in local.rows:
        assert by_key[a["key"]]["status"] == a["status"]
        if a["status"] == "ok":
            _same_numbers(a, by_key[a["key"]])


# ---------------------------------------------------------------------- CLI


def test_cli_resumes_and_reports(local_run, capsys):
    cfg, out, _ = local_run
    # exit 1: two points failed; the report says which and why
    assert main(["sweep", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 1
    text = capsys.readouterr().out
    assert "4 points: 0 computed, 4 already done, 2 failed" in text and "results.csv" in text
    assert "(index 1): HinfError" in text


def test_cli_names_the_unknown_key(tmp_path, capsys):
    cfg = _write(tmp_path, "[axes]\nalpah = [0.1]\n")
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 1
    assert "unknown key(s) ['alpah']" in capsys.readouterr().err


def test_parquet_matches_the_csv(local_run):
    pq = pytest.importorskip("pyarrow.parquet")
    _, out, _ = local_run
    table = pq.read_table(out / "results.parquet").to_pylist()
    rows = _csv(out / "results.csv")
    assert [r["key"] for r in table] == [r["key"] for r in rows]
    assert [r["mu_upper"] for r in table] == [
        float(r["mu_upper"]) if r["status"] == "ok" else None for r in rows
    ]  # a failed point's results are null, as its CSV cells are empty


@pytest.mark.slow
def test_frontier_bisection_brackets_mu_one(tmp_path):
    """One D-K iteration: the bracket's ends are designs on either side of μ = 1."""
    text = (
        TINY.replace("alpha = [0.1, 0.2]\nnoise = [0.01, 1e-200]", "alpha = [0.1]").replace(
            "iterations = 0", "iterations = 1\nmixed = true"
        )
        + "[frontier]\ntolerance = 0.2\n"
    )
    res = sweep(_write(tmp_path, text), tmp_path / "out", workers=1, progress=False)
    (row,) = res.rows
    assert row["status"] == "ok", row["reason"]
    assert row["s_fail"] / row["s_best"] <= 1.2 + 1e-12
    import json

    steps = json.loads((tmp_path / "out" / "points" / row["key"] / "result.json").read_text())
    by_s = {st["s"]: st for st in steps["detail"]["steps"]}
    assert by_s[row["s_best"]]["mu_upper"] < 1 <= by_s[row["s_fail"]]["mu_upper"]


@pytest.mark.parametrize("s_star", [0.3, 1.37, 5.0])
def test_frontier_search_brackets_the_threshold(monkeypatch, s_star):
    """The bracket/bisection logic on a known μ(s) = s/s*: μ < 1 exactly for s < s*."""
    import types

    from extender.paper.sweep import point

    def fake_design(problem, opts):
        s = problem.Wpf_num[0] / 360.0
        sweep_ = types.SimpleNamespace(peak_upper=s / s_star, peak_lower=s / s_star)
        return types.SimpleNamespace(mu_full=sweep_, stable_full=True)

    monkeypatch.setattr(point, "_design", fake_design)
    fr = {"s_start": 1.0, "s_min": 1 / 16, "s_max": 16.0, "tolerance": 0.05}
    _, detail = point._frontier(ExtenderProblem(), {}, fr)
    summ = detail["summary"]
    assert summ["s_best"] < s_star <= summ["s_fail"] <= summ["s_best"] * 1.05
    assert summ["designs"] == len(detail["steps"]) <= 2 + 4 + 6  # bracket + bisections
    assert math.isclose(summ["performance_bound"], 1 / (10 * summ["s_best"]))


def test_frontier_search_reports_no_feasible_scale(monkeypatch):
    import types

    from extender.paper.sweep import point

    def never(problem, opts):
        return types.SimpleNamespace(
            mu_full=types.SimpleNamespace(peak_upper=2.0, peak_lower=2.0), stable_full=True
        )

    monkeypatch.setattr(point, "_design", never)
    fr = {"s_start": 1.0, "s_min": 0.25, "s_max": 16.0, "tolerance": 0.05}
    _, detail = point._frontier(ExtenderProblem(), {}, fr)
    assert [round(st["s"], 6) for st in detail["steps"]] == [1.0, 0.5, 0.25]
    assert math.isnan(detail["summary"]["s_best"]) and detail["summary"]["s_fail"] == 0.25


def test_cli_without_dask_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    cfg = _write(tmp_path, TINY)
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 1
    assert "pip install 'extender[sweep]'" in capsys.readouterr().err


def test_simulated_errors_are_the_experiments_on_the_stored_controller(tmp_path):
    """``[evaluate] simulate = true``: the 1 kHz spring and wire runs of the point's own
    reduced controller, the same as run_experiment on the file the point stores."""
    from extender.paper.experiments import run_experiment
    from extender.sweeps.point import run_point
    from extender.sweeps.runner import _task

    spec = spec_from_dict({
        "base": {"k_real": True},
        "design": {"iterations": 0, "omega": [0.01, 1e5, 12], "order": 6,
                   "disturbance": "human"},
        "evaluate": {"simulate": True, "intention_omega": 2.0, "duration": 8.0},
    })  # fmt: skip
    out = run_point(_task(spec, spec.points()[0]))
    row = out["row"]
    assert row["status"] == "ok", row["reason"]
    path = tmp_path / "controller_reduced.json"
    path.write_text(out["files"]["controller_reduced.json"])
    ctrl = load_controller(path)
    for name in ("spring", "wire"):
        r = run_experiment(ctrl, name, alpha=0.1, duration=8.0, omega=2.0, settle=math.pi)
        assert row[f"{name}_error_sim"] == r.error
        assert row[f"{name}_stable_sim"] == r.stable


# ------------------------------------------------- the engine with another point


POWER = """
point = "sweep_points:power"
[base]
label = "a"
[axes]
x = [1.0, 2.0, -1.0]
[power]
p = 3
"""


def test_another_point_function_runs_on_dask_and_resumes(tmp_path):
    """A point function of the tests' own (not the paper's): its rows, files and detail
    go through the engine; a re-run computes nothing, a lost point only that one."""
    import json

    cfg = _write(tmp_path, POWER)
    res = sweep(cfg, tmp_path / "out", workers=1, progress=False)
    assert (res.computed, res.reused) == (3, 0)
    assert [r["y"] for r in res.rows[:2]] == [1.0, 8.0] and res.rows[0]["label"] == "a"
    assert [r["status"] for r in res.rows] == ["ok", "ok", "failed"]
    assert res.rows[2]["reason"] == "ValueError: x = -1.0: expected x >= 0"
    assert "mode" not in res.rows[0] and set(res.files) <= {"results.csv", "results.parquet"}
    rows = _csv(tmp_path / "out" / "results.csv")
    assert list(rows[0])[:6] == ["index", "key", "status", "reason", "x", "y"]
    pdir = tmp_path / "out" / "points" / res.rows[1]["key"]
    assert json.loads((pdir / "y.json").read_text()) == {"y": 8.0}
    assert json.loads((pdir / "result.json").read_text())["detail"] == {"p": 3}
    doc = json.loads((tmp_path / "out" / "spec.json").read_text())
    assert doc["point"] == "sweep_points:power" and doc["options"] == {"power": {"p": 3}}
    # resumed: nothing to compute, so no cluster (a missing Dask would not matter)
    again = sweep(cfg, tmp_path / "out", workers=1, progress=False)
    assert (again.computed, again.reused) == (0, 3) and again.rows == res.rows
    (pdir / "result.json").unlink()  # as if the sweep had been interrupted there
    third = sweep(cfg, tmp_path / "out", workers=1, progress=False)
    assert (third.computed, third.reused) == (1, 2)
    assert [r["y"] for r in third.rows[:2]] == [1.0, 8.0]


def test_the_key_hashes_the_function_its_parameters_and_options():
    def key(text: str) -> str:
        import tomllib

        return spec_from_dict(tomllib.loads(text), "s.toml").points()[0].key

    one = 'point = "sweep_points:power"\n[base]\nx = 2.0\n'
    assert key(one) == key(one)
    assert key(one) != key(one.replace(":power", ":copy"))
    assert key(one) != key(one.replace("2.0", "3.0"))
    assert key(one) != key(one + "[power]\np = 3\n")
    assert key(one) == key(one + "[power]\np = 2\n")  # the default, as validated


@pytest.mark.parametrize(
    ("point", "message"),
    [
        ('"no_such_module_xyz:power"', "point = 'no_such_module_xyz:power': cannot import"),
        ('"sweep_points:nope"', "point = 'sweep_points:nope': module sweep_points has no"),
        ('"sweep_points:NOT_CALLABLE"', "NOT_CALLABLE is a int, not callable"),
        ('"sweep_points.power"', "point = 'sweep_points.power': expected 'module:function'"),
        ("3", "point = 3: expected 'module:function'"),
    ],
)
def test_a_bad_point_function_is_refused_naming_the_field(tmp_path, point, message):
    with pytest.raises(ValueError, match=message) as err:
        load_spec(_write(tmp_path, f"point = {point}\n[base]\nx = 1.0\n"))
    assert "sweep.toml: point = " in str(err.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # the paper's tables belong to the paper's point function only
        ("[design]\norder = 6\n", r"unknown key\(s\) \['design'\]"),
        ("[power]\nq = 1\n", r"\[power\]: unknown key\(s\) \['q'\]"),
        ("[power]\np = 0\n", r"\[power\] p = 0: expected an integer >= 1"),
        ("power = 3\n", r"power = 3: expected a \[power\] table"),
        ("[axes]\nx = [1.0, 1.0]\n", r"\[axes\] x = \[1.0, 1.0\]: expected distinct"),
        ("[axes]\ny = [1.0]\n", r"point \{'y': 1.0\}: x is not set"),
    ],
)
def test_the_point_module_checks_its_own_tables(tmp_path, text, message):
    body = 'point = "sweep_points:power"\n' + text
    with pytest.raises(ValueError, match=message):
        load_spec(_write(tmp_path, body))


def test_the_engine_imports_no_paper_module():
    """Parsing and running a non-paper sweep in-process loads no ``extender.paper``."""
    code = "\n".join([
        "import sys",
        "from extender.sweeps.spec import spec_from_dict",
        "from extender.sweeps.point import run_point",
        "from extender.sweeps.runner import _task",
        "spec = spec_from_dict({'point': 'sweep_points:power', 'axes': {'x': [2.0]}})",
        "out = run_point(_task(spec, spec.points()[0]))",
        "assert out['row']['y'] == 4.0, out",
        "print(sorted(m for m in sys.modules if m.startswith('extender.paper')))",
    ])  # fmt: skip
    env = os.environ | {
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), *sys.path]),
    }
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "[]"
