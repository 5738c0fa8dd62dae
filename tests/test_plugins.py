"""External controllers: the public protocol, import paths, entry points, and failure isolation.

The protocol is checked against a second method: an external class that forwards to the built-in
feedforward through ``act(t, y)`` must give the built-in's J exactly (the same forces, so the same
plant trajectory bit for bit), on both backends and on both loops. Each way a controller can
misbehave must fail its own run with a recorded reason while the other runs complete.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graspsim.controllers import make
from graspsim.controllers.core.base import available, controller_class, origin
from graspsim.controllers.core.options import parse
from graspsim.errors import ConfigError, ControllerFailure
from graspsim.experiments.grammar import parse_spec
from graspsim.experiments.plan import SweepPlan
from graspsim.experiments.runs import FAILURES, STATUS_CONTROLLER, STATUS_OK, STATUS_TIME_LIMIT, run_one
from graspsim.experiments.specs import ControllerSpec
from graspsim.experiments.store import ResultStore
from graspsim.experiments.sweep import execute, table
from graspsim.runner import run

TESTS = Path(__file__).parent
ROOT = TESTS.parent
EXAMPLE = ROOT / "examples" / "graspsim-example"
MOD = "plugin_controllers"
SHORT = ["--hold-start", "0.5", "--hold-end", "1.0", "--ramp-down-end", "1.5", "--corner-width", "0.1",
         "--t-final", "2"]
"""The command-line form of the ``short`` fixture's 2-s grasp."""


def _env(*paths: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(p) for p in paths] + [env.get("PYTHONPATH", "")]).strip(os.pathsep)
    return env


def _cli(argv, *, env=None, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "graspsim", *argv], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=timeout)


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
@pytest.mark.parametrize("cls", ["Delegate", "Compiled"])
def test_protocol_controller_equals_the_builtin_it_forwards_to(cls, backend, short):
    """Same forces in, same trajectory out: J equal to the last bit, plain loop (act) and fast loop (compiled)."""
    ext = make(f"{MOD}:{cls}")
    got = run(ext, short, backend=backend)
    want = run(make("feedforward"), short, backend=backend, fast=got.path == "fast")
    assert got.path == ("fast" if cls == "Compiled" else "plain")
    np.testing.assert_array_equal(got.u_cmd, want.u_cmd)
    np.testing.assert_array_equal(got.x, want.x)
    assert got.cost.total == want.cost.total
    assert got.controller_info["name"] == f"{MOD}:{cls}"
    if cls == "Delegate":
        assert got.controller_info["calls"] == short.n_samples  # act once per sample, info recorded


def test_options_of_an_external_class_are_typed_like_the_builtins():
    spec = parse_spec(f"{MOD}:Delegate@gain=0.5")
    assert dict(spec.options) == {"gain": 0.5}
    with pytest.raises(ConfigError, match="gain"):
        parse(f"{MOD}:Delegate", {"gain": "soft"}, where="--set", text=True)
    with pytest.raises(ConfigError, match="allowed: gain"):
        parse(f"{MOD}:Delegate", {"kp": "1"}, where="--set", text=True)


@pytest.mark.parametrize("name, why", [
    ("no_such_module_xyz:Thing", "importable"),
    (f"{MOD}:Missing", "has no Missing"),
    (f"{MOD}:NoAct", "has no act"),
    ("numpy:pi", "a float"),
    ("not-a-name", "import path"),
])
def test_a_name_that_is_not_a_controller_is_refused(name, why):
    with pytest.raises(ConfigError, match=why):
        controller_class(name, "--controller")


def test_an_edited_external_controller_is_another_configuration(tmp_path, monkeypatch):
    """The source digest of the class's module is part of the spec's identity (so of every run key)."""
    mod = tmp_path / "editme.py"
    mod.write_text("class C:\n    def reset(self, s): pass\n    def act(self, t, y): return 0.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    first = ControllerSpec("editme:C").identity()
    mod.write_text("class C:\n    def reset(self, s): pass\n    def act(self, t, y): return 1.0\n")
    assert ControllerSpec("editme:C").identity()["source"] != first["source"]
    assert "source" not in ControllerSpec("pid").identity()


@pytest.mark.parametrize("cls, reason", [
    ("ReturnsNaN", "returned nan"),
    ("Raises", "act raised RuntimeError: lost the tissue"),
    ("WrongShape", "shape (2,)"),
])
def test_a_misbehaving_controller_fails_its_run_with_the_reason(cls, reason, short):
    with pytest.raises(ControllerFailure, match=reason.replace("(", r"\(").replace(")", r"\)")):
        run(make(f"{MOD}:{cls}"), short)
    rec = run_one(ControllerSpec(f"{MOD}:{cls}"), short, "ode", {}, "k")
    assert rec["status"] == STATUS_CONTROLLER and reason in rec["message"]
    assert rec["J_measured"] == np.inf


@pytest.mark.parametrize("cls", ["Sleeps", "HangsInReset"])
def test_a_run_over_its_time_limit_is_stopped_and_recorded(cls, short):
    """A slow act is caught by the guard's deadline; a reset that never returns by the alarm. The
    time limit of 0.5 s against a run of at least 2000 x 10 ms = 20 s (Sleeps) or forever."""
    rec = run_one(ControllerSpec(f"{MOD}:{cls}"), short, "ode", {}, "k", time_limit=0.5)
    assert rec["status"] == STATUS_TIME_LIMIT, rec
    assert "time limit of 0.5 s" in rec["message"]
    assert rec["wall_time_s"] < 5.0  # stopped near the limit, not after the run


def test_the_other_runs_of_a_sweep_complete_and_a_failed_run_is_tried_again(tmp_path, short):
    specs = (ControllerSpec("pid"), ControllerSpec(f"{MOD}:ReturnsNaN"), ControllerSpec(f"{MOD}:Delegate"))
    plan = SweepPlan(controllers=specs, scenario=short, cells=((0.0, 0.0), (1.0, 1.0)), seeds=(0, 1))
    with ResultStore(tmp_path / "s.sqlite", {"t": 1}) as store:
        report = execute(plan, store, progress=False)
        rows = table(plan, store)
        assert report.n_ran == 12
        by = {r["controller"]: [] for r in rows}
        for r in rows:
            by[r["controller"]].append(r)
        assert all(r["status"] == STATUS_OK for r in by["pid"] + by[f"{MOD}:Delegate"])
        assert all(r["status"] in FAILURES for r in by[f"{MOD}:ReturnsNaN"])
        assert all(np.isfinite(r["J_measured"]) for r in by["pid"])
        again = execute(plan, store, progress=False)
        assert (again.n_done_before, again.n_ran) == (8, 4)  # only the failed runs again


def test_map_exits_non_zero_naming_the_failures(tmp_path):
    proc = _cli(["map", "--controllers", f"fldb,{MOD}:Raises", "--input-noise", "0", "--output-noise", "0",
                 "--seeds", "1", "--workers", "1", *SHORT, "--out", str(tmp_path / "m"), "--no-progress"],
                env=_env(TESTS))
    assert proc.returncode == 1, proc.stderr
    assert f"{MOD}:Raises" in proc.stderr and "lost the tissue" in proc.stderr
    assert (tmp_path / "m" / "results.json").exists()  # the other runs are written


def test_import_path_runs_in_the_worker_pool(tmp_path, short):
    """Spawned workers import the class by its path (they inherit the parent's sys.path). The
    external class runs on the plain path and the built-in on the compiled loop: the same J to
    1e-12 relative (numpy's SIMD exp on AVX-512 CPUs is 1 ulp from the compiled loop's libm exp on
    some arguments; measured 1.7e-14, bit for bit elsewhere)."""
    from graspsim.experiments.executors import LocalExecutor

    specs = (ControllerSpec(f"{MOD}:Delegate"), ControllerSpec("feedforward"))
    plan = SweepPlan(controllers=specs, scenario=short, cells=((1.0, 1.0),), seeds=(0, 1, 2), seeds_per_task=1)
    with ResultStore(tmp_path / "s.sqlite", {"t": 2}) as store:
        execute(plan, store, LocalExecutor(2), progress=False)
        rows = table(plan, store)
    j = {(r["controller"], r["seed"]): r["J_measured"] for r in rows}
    for s in (0, 1, 2):
        assert j[(f"{MOD}:Delegate", s)] == pytest.approx(j[("feedforward", s)], rel=1e-12)


@pytest.fixture(scope="module")
def installed_example(tmp_path_factory):
    """The example package, installed from a temporary copy into a folder of its own (pip --target),
    which a command reaches through PYTHONPATH: its entry point is then registered."""
    import shutil

    root = tmp_path_factory.mktemp("example")
    src = root / "src"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = root / "site"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                           str(src)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return target


def test_the_example_package_registers_its_entry_point(installed_example):
    env = _env(installed_example)
    proc = _cli(["controllers", "--json"], env=env)
    assert proc.returncode == 0, proc.stderr
    import json

    listing = json.loads(proc.stdout)
    assert listing["example-pd"]["origin"].startswith("entry point examplepkg.controller:PDFeedforward")
    assert listing["pid"]["origin"] == "built-in"
    assert list(listing)[: len(available())] == list(available())


@pytest.mark.parametrize("backend", ["ode", "mujoco"])
def test_the_example_controller_runs_on_both_backends(installed_example, backend, tmp_path):
    env = _env(installed_example)
    for name in ("example-pd", "examplepkg.controller:PDFeedforward"):
        proc = _cli(["run", "--controller", name, "--backend", backend, *SHORT, "--json"], env=env,
                    cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        import json

        rec = json.loads(proc.stdout)
        assert rec["backend"] == backend and 0 < rec["J"] < 1e-3, rec


def test_the_example_controller_is_benchmarked_beside_the_builtins(installed_example, tmp_path):
    out = tmp_path / "bench"
    env = _env(installed_example)
    args = ["benchmark", "--controllers", "pid,fldb", "--tasks", "paper", "--quick", "--workers", "2",
            "--out", str(out), "--no-progress"]
    proc = _cli(args + ["--controller", "example-pd"], env=env)
    assert proc.returncode == 0, proc.stderr
    import json

    card = json.loads((out / "scorecard.json").read_text())
    paper = card["tasks"][0]
    assert card["controllers"] == ["pid", "fldb", "example-pd"]
    assert set(paper["per_controller"]) == {"pid", "fldb", "example-pd"}
    assert paper["n_runs"] == 3 * 4 * 1
    assert "example-pd" in proc.stdout and (out / "scorecard.md").exists() and (out / "scorecard.png").exists()
    # a second controller in the same folder: the built-ins' runs are reused, only its own run
    proc = _cli(args + ["--controller", "examplepkg.controller:PDFeedforward@kp=500"], env=env)
    assert proc.returncode == 0, proc.stderr
    card = json.loads((out / "scorecard.json").read_text())
    assert card["sweep"]["resumed_from"] == 2 * 4 * 1 and card["sweep"]["n_runs"] == 3 * 4 * 1


def test_a_controller_that_fails_on_one_task_leaves_the_scorecard_complete(tmp_path):
    """NaN on soft tissue only (stiffness cells with a hold deeper than 60 mm): the paper task and the
    other controllers are scored in full, the failed cells say so, the command exits 1."""
    out = tmp_path / "bench"
    proc = _cli(["benchmark", "--controllers", "fldb", "--controller", f"{MOD}:NaNOnSoftTissue", "--tasks",
                 "paper,stiffness", "--quick", "--workers", "2", "--out", str(out), "--no-progress"], env=_env(TESTS))
    assert proc.returncode == 1, proc.stderr
    assert "NaNOnSoftTissue" in proc.stderr and "returned nan" in proc.stderr
    import json

    card = json.loads((out / "scorecard.json").read_text())
    paper, stiff = card["tasks"]
    bad = f"{MOD}:NaNOnSoftTissue"
    assert paper["per_controller"][bad]["failed"] == 0 and np.isfinite(paper["per_controller"][bad]["geomean_ratio"])
    assert stiff["per_controller"][bad]["failed"] > 0
    assert stiff["per_controller"]["fldb"]["failed"] == 0
    for cell in stiff["cells"]:
        assert np.isfinite(cell["controllers"]["fldb"]["mean_J"])
    assert all(np.isfinite(c["controllers"]["fldb"]["ratio"]) for c in paper["cells"])


@pytest.mark.parametrize("argv, needle", [
    (["--controller", "no_such_pkg.mod:Cls"], "importable"),
    (["--controller", f"{MOD}:NoAct"], "has no act"),
    (["--tasks", "surgery"], "--tasks"),
    (["--tasks", "paper@9"], "paper@1"),
    (["--patients", "0"], "--patients"),
    (["--damage-threshold", "0"], "--damage-threshold"),
    (["--damage-threshold", "-5"], "--damage-threshold"),
])
def test_benchmark_bad_input_exits_2_with_one_line(argv, needle, tmp_path):
    proc = _cli(["benchmark", "--out", str(tmp_path / "b"), *argv], env=_env(TESTS))
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("graspsim: error: ") and needle in lines[0], proc.stderr
    assert not (tmp_path / "b").exists()  # before any work


def test_run_refuses_an_import_path_that_does_not_import():
    proc = _cli(["run", "--controller", "no_such_pkg.mod:Cls"])
    assert proc.returncode == 2 and "importable" in proc.stderr
    assert origin("pid") == "built-in"


def test_import_path_and_failures_on_dask(tmp_path, short):
    """On a LocalCluster (2 worker processes) the import path resolves in the workers, and a failing
    controller fails its own runs only; the table equals the local one exactly."""
    import distributed

    from graspsim.experiments.sweep import DaskExecutor

    specs = (ControllerSpec(f"{MOD}:Delegate"), ControllerSpec(f"{MOD}:Raises"), ControllerSpec("feedforward"))
    plan = SweepPlan(controllers=specs, scenario=short, cells=((1.0, 1.0),), seeds=(0, 1), seeds_per_task=1)

    def rows(executor, name):
        from graspsim.experiments.runs import deterministic

        with ResultStore(tmp_path / f"{name}.sqlite", {"t": 3}) as store:
            execute(plan, store, executor, progress=False)
            return [deterministic(r) for r in table(plan, store)]

    local = rows(None, "local")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        ex = DaskExecutor(cluster.scheduler_address)
        try:
            remote = rows(ex, "dask")
        finally:
            ex.close()
    assert remote == local
    status = {r["controller"]: r["status"] for r in remote}
    assert status == {f"{MOD}:Delegate": STATUS_OK, f"{MOD}:Raises": STATUS_CONTROLLER, "feedforward": STATUS_OK}


def test_an_external_learner_runs_its_own_twin_at_model_truth():
    """``pkg:Learner@model=truth`` is the plugin's ``known_model_twin()``, behind the same guard;
    a plugin without one is itself on the truth."""
    from graspsim.controllers.core.plugins import GuardedController
    from graspsim.experiments.grammar import parse_spec

    twin = parse_spec(f"{MOD}:Learner@gain=2@model=truth").make()
    assert isinstance(twin, GuardedController) and type(twin.inner).__name__ == "Delegate"
    assert twin.inner.gain == 1.0 and twin.name == f"{MOD}:Learner"
    plain = parse_spec(f"{MOD}:Delegate@gain=2@model=truth").make()
    assert isinstance(plain, GuardedController) and plain.inner.gain == 2.0
