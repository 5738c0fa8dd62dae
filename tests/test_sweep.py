"""The sweep engine: the same numbers in any order, chunking, executor and on a real Dask cluster."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest

from graspsim.experiments.store import ResultStore
from graspsim.experiments.sweep import (
    STATUS_DIVERGED,
    ControllerSpec,
    LocalExecutor,
    SweepPlan,
    deterministic,
    execute,
    run_seeds,
    run_task,
    table,
)
from graspsim.presets import Conventions, Scenario
from graspsim.reference import ReferenceSpec

# A 2-s grasp at 1 ms: 2,000 samples a run, so the mechanics are tested in milliseconds.
SHORT = Scenario(
    reference_spec=ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5, corner_width=0.1, t_final=2.0),
    conventions=Conventions(sample_period=1e-3),
)


def _plan(**kw) -> SweepPlan:
    names = ("feedforward", "fldb", "pid")
    base = dict(controllers=tuple(ControllerSpec(n) for n in names), scenario=SHORT,
                cells=((0.0, 0.0), (5.0, 0.0), (5.0, 5.0)), seeds=(0, 1, 2), seeds_per_task=2)
    base.update(kw)
    return SweepPlan(**base)


def _run(plan, tmp_path, name, executor=None):
    with ResultStore(tmp_path / f"{name}.sqlite", plan.config()) as st:
        execute(plan, st, executor, progress=False)
        return [deterministic(r) for r in table(plan, st)]


def test_order_and_chunking_do_not_change_numbers(tmp_path):
    """Shuffled tasks, other chunk sizes: the records must be equal, exactly (noise from each run's seed)."""
    plan = _plan()
    ref = _run(plan, tmp_path, "ref")
    assert len(ref) == plan.n_runs and all(r["status"] == "ok" for r in ref)
    tasks = plan.tasks()
    random.Random(1).shuffle(tasks)
    shuffled = {r["key"]: deterministic(r) for t in tasks for r in run_task(t)}
    assert [shuffled[r["key"]] for r in ref] == ref
    rechunked = _run(replace(plan, seeds_per_task=1), tmp_path, "one")
    assert rechunked == ref
    # different seeds give different noise, so the test above can fail
    j = {(r["controller"], r["input_noise"], r["seed"]): r["J_measured"] for r in ref}
    assert j[("fldb", 5.0, 0)] != j[("fldb", 5.0, 1)]


def test_process_pool_equals_in_process(tmp_path):
    plan = _plan(cells=((0.0, 0.0), (5.0, 5.0)))
    assert _run(plan, tmp_path, "pool", LocalExecutor(2)) == _run(plan, tmp_path, "inproc", LocalExecutor(1))


def test_resume_skips_done_rows(tmp_path):
    plan = _plan()
    with ResultStore(tmp_path / "s.sqlite", plan.config()) as st:
        first = plan.tasks()[:3]
        for t in first:
            st.add(run_task(t))
        left = plan.tasks(st.done_keys())
        assert sum(len(t.seeds) for t in left) == plan.n_runs - sum(len(t.seeds) for t in first)
        rep = execute(plan, st, progress=False)
        assert rep.n_done_before == sum(len(t.seeds) for t in first)
        assert plan.tasks(st.done_keys()) == []


def test_divergence_is_recorded_as_inf(tmp_path):
    """A runaway limit below the hold level (46 mm) makes every run 'diverge': J = inf, never NaN."""
    sc = replace(SHORT, conventions=replace(SHORT.conventions, runaway_position=0.01))
    plan = _plan(scenario=sc, controllers=(ControllerSpec("feedforward"),), cells=((0.0, 0.0),), seeds=(0,))
    (rec,) = run_task(plan.tasks()[0])
    assert rec["status"] == STATUS_DIVERGED
    assert rec["J_measured"] == math.inf and rec["J_true_control"] == math.inf
    assert "diverged" in rec["message"]


def test_dask_local_cluster_equals_local_run(tmp_path):
    """A real dask.distributed LocalCluster on loopback (2 worker processes) gives the local table exactly."""
    import distributed  # in the test extra (and the dask extra): a broken install fails, never skips

    from graspsim.experiments.sweep import DaskExecutor

    plan = _plan(cells=((0.0, 5.0), (5.0, 5.0)))
    local = _run(plan, tmp_path, "local")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        ex = DaskExecutor(cluster.scheduler_address)
        try:
            assert ex.describe()["workers"] == 2
            remote = _run(plan, tmp_path, "dask", ex)
        finally:
            ex.close()
    assert remote == local


def test_bad_scheduler_address_is_a_config_error():
    from graspsim.errors import ConfigError
    from graspsim.experiments.sweep import DaskExecutor

    with pytest.raises(ConfigError) as exc:
        DaskExecutor("tcp://127.0.0.1:1", timeout=1.0)
    assert exc.value.field == "--scheduler"


def test_seeds_on_threads_equal_the_sweep_records():
    """run_seeds (threads, one call) gives each seed's record of the sweep engine, exactly."""
    spec = ControllerSpec("fldb")
    sc = SHORT.with_noise(5.0, 5.0)
    one = run_seeds(spec, sc, range(4), workers=1)
    two = run_seeds(spec, sc, range(4), workers=2)
    assert [deterministic(r) for r in one] == [deterministic(r) for r in two]
    plan = _plan(controllers=(spec,), cells=((5.0, 5.0),), seeds=(0, 1, 2, 3), seeds_per_task=4)
    (task,) = plan.tasks()
    swept = run_task(task)
    strip = lambda r: {k: v for k, v in deterministic(r).items() if k != "key"}  # noqa: E731
    assert [strip(r) for r in one] == [strip(r) for r in swept]
    assert len({r["J_measured"] for r in one}) == 4  # four seeds, four different noises
    from graspsim.errors import ConfigError

    for bad in (0, -1, True, 1.5):
        with pytest.raises(ConfigError, match=r"allowed: an integer >= 1") as exc:
            run_seeds(spec, sc, [0], workers=bad)
        assert exc.value.field == "workers"


def test_task_sizes_follow_the_cost_of_a_run():
    """Tasks aim at ~TARGET_TASK_S of work: a PID task holds many seeds, an mpc-robust task one
    (its runs cost seconds to minutes, so a kill loses one run), and re-planning 10x as often
    makes an MPC task 10x smaller."""
    from graspsim.experiments.sweep import ControllerSpec, SweepPlan
    from graspsim.presets import Scenario

    specs = (ControllerSpec("pid"), ControllerSpec("mpc"), ControllerSpec.of("mpc", applied_horizon=0.1),
             ControllerSpec("mpc-robust"), ControllerSpec("mpc-adaptive"))
    plan = SweepPlan(controllers=specs, scenario=Scenario(), cells=((5.0, 5.0),), seeds=tuple(range(40)))
    size = {s.label: plan.chunk_size(s) for s in specs}
    assert size["mpc-robust"] == 1 and size["pid"] >= 20
    # At the paper's period a 10x-as-costly MPC run exceeds the target alone: one seed per task,
    # while the t_a = 1 s MPC still packs several.
    assert size["mpc@applied_horizon=0.1"] == 1 and size["mpc"] > 1
    assert size["mpc-adaptive"] < size["mpc"]
    # On a grasp a hundred times cheaper (2 s at 1 ms) both pack many seeds, and the 10x costlier
    # re-planning gives tasks a tenth the size
    # (integer seeds: 10 x floor(x / 10) <= floor(x) < 10 x (floor(x / 10) + 1)).
    cheap = SweepPlan(controllers=specs, scenario=SHORT, cells=((5.0, 5.0),), seeds=tuple(range(40)))
    fast, often = cheap.chunk_size(specs[1]), cheap.chunk_size(specs[2])
    assert often >= 10 and 10 * often <= fast < 10 * (often + 1), (fast, often)
    assert cheap.chunk_size(specs[0]) > fast  # PID is cheaper still


def _children(pid: int) -> set[int]:
    """Live processes whose parent is ``pid`` (Linux /proc)."""
    import os

    out = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.add(int(d))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_sigterm_stops_the_pool_workers(tmp_path):
    """SIGTERM to a sweep on 2 workers: the command exits 130 with the resume line and its workers
    stop with it (before, SIGTERM ended the parent alone and its workers computed on for minutes)."""
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "graspsim", "mismatch", "--alpha-scale", "0.5,1,2", "--beta-scale", "1",
           "--seeds", "20", "--controllers", "mpc-adaptive", "--workers", "2", "--no-progress",
           "--out", str(tmp_path / "out")]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        kids: set[int] = set()
        while len(kids) < 2 and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.2)
            kids = _children(p.pid)
        assert len(kids) >= 2, "the pool's workers did not start"
        time.sleep(1.0)  # the workers are in their first task
        p.send_signal(signal.SIGTERM)
        err = p.communicate(timeout=60)[1]
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and "interrupted" in err
    deadline = time.monotonic() + 15
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids)


# -- the plan line, the size limit, and workers that die with their parent -----------------------------

TINY = ["--t-final", "2", "--hold-start", "0.5", "--hold-end", "1", "--ramp-down-end", "1.5", "--corner-width", "0.1",
        "--sample-period", "1e-3", "--no-progress"]


def _graspsim(argv, cwd, timeout=300):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "graspsim", *argv], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


@pytest.mark.parametrize("argv, n_runs", [
    (["mismatch", "--alpha-scale", "1:3:1000000"], 1_000_000 * 9 * 4 * 10),
    (["map", "--input-noise", "0:10:1000", "--output-noise", "0:10:1000", "--seeds", "1"], 1000 * 1000 * 4),
    (["mpc-study", "--prediction-horizons", "1", "--applied-horizons", "0.001:1:1000", "--seeds", "200",
      "--conditions", "none"], (1000 + 1) * 200),
    (["identify", "--noise", "0:10:1001", "--seeds", "100"], 1001 * 100),
    (["reproduce", "--map-input-noise", "0:10:200", "--map-output-noise", "0:10:200"], 4 * (4 * 10 + 200 * 200 * 6)),
])
def test_a_sweep_too_large_is_refused_before_any_work(argv, n_runs, tmp_path):
    """One line naming the size and --max-runs, exit 2, nothing written; a larger --max-runs lets it pass the check."""
    import time

    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = _graspsim([*argv, "--out", str(out)], tmp_path)
    assert time.monotonic() - t0 < 120  # no run was started (a run of these takes minutes to hours)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert f"sweep size: got '{n_runs} runs'; allowed: at most --max-runs 100000 runs" in lines[0]
    assert f"--max-runs {n_runs}" in lines[0]
    assert proc.stdout == "" and not out.exists()


def test_max_runs_is_settable(tmp_path):
    out = tmp_path / "out"
    argv = ["map", "--input-noise", "0,5", "--output-noise", "0", "--seeds", "2", "--controllers", "feedforward",
            "--workers", "1", *TINY, "--out", str(out)]
    proc = _graspsim([*argv, "--max-runs", "3"], tmp_path)
    assert proc.returncode == 2 and "sweep size: got '4 runs'" in proc.stderr and not out.exists()
    proc = _graspsim([*argv, "--max-runs", "4"], tmp_path)
    assert proc.returncode == 0, proc.stderr


def test_a_sweep_prints_its_plan_first(tmp_path):
    """One line before the work: the runs, the store's share on a resume, a rough time and the workers."""
    out = tmp_path / "out"
    argv = ["map", "--input-noise", "0,5", "--output-noise", "0", "--seeds", "3", "--controllers", "feedforward,pid",
            "--workers", "1", *TINY, "--out", str(out)]
    proc = _graspsim(argv, tmp_path)
    assert proc.returncode == 0, proc.stderr
    plan = [ln for ln in proc.stderr.splitlines() if ln.startswith("map: ")]
    assert plan == ["map: 12 runs; estimated under a minute of CPU, under a minute on 1 worker (rough)"]
    again = _graspsim(argv, tmp_path)
    assert [ln for ln in again.stderr.splitlines() if ln.startswith("map: ")] == [
        "map: 12 runs, 12 in the store, 0 to run"]


def test_plan_line_and_estimate():
    from graspsim.commands.sweeping import duration, plan_line
    from graspsim.experiments.plan import _CONTROLLER_FACTOR, estimated_seconds, run_seconds

    plan = SweepPlan(controllers=(ControllerSpec("pid"), ControllerSpec("mpc-robust")), scenario=Scenario(),
                     cells=((5.0, 5.0), (0.0, 0.0)), seeds=tuple(range(10)))
    pid, robust = (run_seconds(s, plan.scenario, "ode") for s in plan.controllers)
    assert robust == pytest.approx(_CONTROLLER_FACTOR["mpc-robust"] * pid, rel=1e-12)  # the cost model of task sizing
    assert estimated_seconds([plan]) == pytest.approx(20 * (pid + robust), rel=1e-12)
    assert duration(30) == "under a minute" and duration(720) == "about 12 min" and duration(5400) == "about 1.5 h"
    assert plan_line("map", 40, 10, 720.0, 2) == \
        "map: 40 runs, 10 in the store, 30 to run; estimated about 12 min of CPU, about 6 min on 2 workers (rough)"


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_the_parent_ends_its_workers(tmp_path):
    """SIGKILL of a sweep on 2 workers (no handler, no finally runs): its workers exit within 5 s."""
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "graspsim", "mismatch", "--alpha-scale", "0.5,1,2", "--beta-scale", "1",
           "--seeds", "20", "--controllers", "mpc-adaptive", "--workers", "2", "--no-progress",
           "--out", str(tmp_path / "out")]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while len(kids) < 2 and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.2)
            kids = _children(p.pid)
        assert len(kids) >= 2, "the pool's workers did not start"
        time.sleep(1.0)  # the workers are in their first task
        kids = _children(p.pid)  # every worker, and the resource tracker of the spawn context
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while any(_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(k) for k in kids), [k for k in kids if _alive(k)]
    finally:
        if p.poll() is None:
            p.kill()
        for k in kids:  # never leave a worker behind, whatever the test found
            if _alive(k):
                __import__("os").kill(k, signal.SIGKILL)


def test_a_worker_whose_parent_is_gone_exits(tmp_path):
    """The portable watch: a process whose recorded parent is not its parent exits by itself (no signal)."""
    import subprocess
    import sys
    import time

    code = ("import os, time; from graspsim.experiments import signals; "
            "signals.watch_parent(os.getppid(), poll_s=0.1); print('watching', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "watching"
        assert p.poll() is None  # its parent (this test) lives: it keeps running
    finally:
        p.kill()
        p.wait()
    # a recorded parent that is not the process's parent: exit 1 at once
    t0 = time.monotonic()
    gone = subprocess.run([sys.executable, "-c", "from graspsim.experiments import signals; "
                           "signals.watch_parent(2 ** 22 + 1); import time; time.sleep(60)"], timeout=60)
    assert gone.returncode == 1 and time.monotonic() - t0 < 60


def test_the_scheduler_without_the_dask_extra_names_it(monkeypatch):
    import sys

    from graspsim.errors import ConfigError
    from graspsim.experiments.executors import DaskExecutor

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed: import raises ImportError
    with pytest.raises(ConfigError) as exc:
        DaskExecutor("tcp://127.0.0.1:8786")
    assert exc.value.field == "--scheduler" and 'pip install "graspsim[dask]"' in exc.value.allowed


def test_workers_get_their_share_of_blas_threads_and_a_users_setting_is_kept(monkeypatch):
    """Worker processes start with cpu_count // workers BLAS threads (as loky's do); a variable the
    user set stays as set, and the parent's environment is as it was after the pool."""
    import os

    from graspsim.experiments import executors

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.setattr(executors.os, "cpu_count", lambda: 4)
    with executors.worker_threads(2):
        assert (os.environ["OPENBLAS_NUM_THREADS"], os.environ["MKL_NUM_THREADS"]) == ("2", "2")
        assert os.environ["OMP_NUM_THREADS"] == "3"
    with executors.worker_threads(8):
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"
