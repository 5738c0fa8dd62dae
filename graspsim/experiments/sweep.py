"""The sweep engine: a task graph of closed-loop runs, executed locally or on Dask.

A :class:`~graspsim.experiments.plan.SweepPlan` is controllers x noise cells x seeds on one
scenario and backend, cut into tasks of a few seconds (:mod:`graspsim.experiments.plan`); a
task runs its seeds and returns their cost records (:mod:`graspsim.experiments.runs`); an
executor runs tasks in this process, a process pool or on Dask
(:mod:`graspsim.experiments.executors`). A sweep gives the same table on one process, on a
pool, or on a Dask cluster, in any order of completion (``tests/test_sweep.py`` checks all
three, exactly).

:func:`execute` sends the tasks not yet in the store, and commits each task's rows as it
finishes; killed at any moment and run again, it redoes only the unfinished tasks.

The names of the parts are importable from here too.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from graspsim.errors import SolverError
from graspsim.experiments.executors import DaskExecutor, LocalExecutor, make_executor
from graspsim.experiments.grammar import parse_controllers, parse_spec, split_specs
from graspsim.experiments.plan import TARGET_TASK_S, SweepPlan, Task, code_version, estimated_seconds, run_seconds
from graspsim.experiments.runs import (
    FAILURES,
    STATUS_DIVERGED,
    STATUS_OK,
    STATUS_SOLVER,
    TIMING_FIELDS,
    deterministic,
    run_one,
    run_seeds,
    run_task,
)
from graspsim.experiments.specs import MODEL, MODEL_BELIEF, MODEL_TRUTH, MODELS, ControllerSpec, check_controllers
from graspsim.experiments.store import ResultStore
from graspsim.presets import Scenario

__all__ = [
    "ControllerSpec", "DaskExecutor", "LocalExecutor", "MODEL", "MODELS", "MODEL_BELIEF", "MODEL_TRUTH",
    "STATUS_DIVERGED", "STATUS_OK", "STATUS_SOLVER", "SweepPlan", "SweepReport", "TARGET_TASK_S", "TIMING_FIELDS",
    "Task", "check_controllers", "code_version", "deterministic", "estimated_seconds", "execute", "make_executor",
    "open_loop_solutions", "parse_controllers", "parse_spec", "run_one", "run_seconds", "run_seeds", "run_task",
    "split_specs", "table",
]


def _solve_open_loop(problem: tuple["ControllerSpec", Scenario]) -> dict[str, dict]:
    """Solve one open-loop problem of :func:`open_loop_solutions` in this process; its cache entries."""
    from graspsim.controllers.optimal import olopt

    spec, scenario = problem
    before = set(olopt.cached_solutions())
    try:
        spec.make().reset(spec.scenario_for(scenario))
    except SolverError:
        pass  # left to the workers, which record the failure
    return {k: v for k, v in olopt.cached_solutions().items() if k not in before}


def open_loop_solutions(tasks: Sequence[Task], executor=None) -> tuple[Callable, tuple] | None:
    """Solve, once, each open-loop problem (OLOPT, Eq. 12-18) that ``tasks`` need; the
    ``(initializer, args)`` that gives the solutions to every worker, or None if none is needed.

    The open-loop plan depends on the tissue, the reference and the transcription, never on the
    noise or the seed, so every run of a sweep shares it. Left to the workers, each would build
    the same NLP at the same time (about 140 MiB per process while it is built, and seconds of
    CPU). A problem whose solver fails here is left to the workers, which record the failure.

    A sweep over the tissue (``graspsim mismatch``) has one problem per cell: with several
    problems and an ``executor`` of several workers, the problems are solved in its pool, one per
    worker at a time, and their solutions gathered here.
    """
    from graspsim.controllers.optimal import olopt

    wanted = list(dict.fromkeys((t.controller, t.scenario) for t in tasks if t.controller.name == "olopt"))
    if not wanted:
        return None
    if executor is not None and len(wanted) > 1 and getattr(executor, "workers", 1) > 1:
        for entries in executor.imap_unordered(_solve_open_loop, wanted):
            olopt.add_solutions(entries)
    else:
        for problem in wanted:
            _solve_open_loop(problem)
    return olopt.add_solutions, (olopt.cached_solutions(),)


@dataclass(frozen=True)
class SweepReport:
    """What :func:`execute` did."""

    n_runs: int
    n_done_before: int
    n_ran: int
    wall_time_s: float
    executor: dict[str, Any]


def execute(
    plans: SweepPlan | Sequence[SweepPlan],
    store: ResultStore,
    executor=None,
    *,
    progress: bool = True,
    description: str = "runs",
) -> SweepReport:
    """Run the runs of ``plans`` that are not in ``store``; commit each task's rows as it finishes.

    Several plans run as one task graph (runs they share run once). A run recorded as a failure of
    its controller (:data:`~graspsim.experiments.runs.FAILURES`) is run again.
    """
    t0 = time.perf_counter()
    plans = [plans] if isinstance(plans, SweepPlan) else list(plans)
    executor = executor or LocalExecutor(1)
    done = store.done_keys(retry=FAILURES)  # a misbehaving controller's failed runs are tried again
    n_total = len({k for p in plans for k in p.keys()})
    n_before = len(done & {k for p in plans for k in p.keys()})
    tasks = [t for p in plans for t in p.tasks(done)]
    n_todo = sum(len(t.seeds) for t in tasks)
    init = open_loop_solutions(tasks, executor)
    bar = None
    if progress and n_todo:
        from tqdm import tqdm

        bar = tqdm(total=n_total, initial=n_before, desc=description, unit="run", file=sys.stderr,
                   mininterval=0.5, dynamic_ncols=True)
    try:
        for records in executor.imap_unordered(run_task, tasks, init=init):
            store.add(records)
            if bar is not None:
                bar.update(len(records))
    finally:
        if bar is not None:
            bar.close()
    return SweepReport(n_total, n_before, n_todo, time.perf_counter() - t0, executor.describe())




def table(plan: SweepPlan, store: ResultStore) -> list[dict]:
    """Every row of the plan, in the plan's order (controller, cell, seed)."""
    return store.rows(plan.keys())

