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
    import distributed  # a hard dependency (dask[distributed]): a broken install fails, never skips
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
    with pytest.raises(Exception, match="workers"):
        run_seeds(spec, sc, [0], workers=0)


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
    assert size["mpc"] == 10 * size["mpc@applied_horizon=0.1"] or size["mpc@applied_horizon=0.1"] == 1
    assert size["mpc-adaptive"] < size["mpc"]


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
