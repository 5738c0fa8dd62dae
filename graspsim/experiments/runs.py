"""One run and one task of a sweep: the cost records, never a trajectory.

:func:`run_task` runs :func:`graspsim.runner.run` for each seed of a task and returns only the
cost records (:data:`graspsim.experiments.store.FIELD_NAMES`), so a sweep's memory does not grow
with its size. The numbers of a run depend only on its configuration: the noise comes from the
run's own seed (:func:`graspsim.noise.draw_noise`) and the controller is built afresh for every
run, so a sweep gives the same table in any process and any order.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import replace
from typing import Any, Iterable, Mapping

from graspsim.errors import ConfigError, SimulationDiverged, SolverError
from graspsim.experiments.plan import Task
from graspsim.experiments.specs import ControllerSpec
from graspsim.experiments.store import CONVENTIONS, COST_PARTS, cost_field
from graspsim.presets import Scenario

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_SOLVER = "solver_error"

def _solve_times(info: Mapping[str, Any]) -> list[float]:
    """Per-solve wall times in [s] from a controller's ``info()["solves"]`` (MPC), else []."""
    return [float(s["wall_time"]) for s in info.get("solves", ())]


def _failed_record(base: dict, status: str, message: str, wall: float) -> dict:
    rec = dict(base, status=status, message=message, wall_time_s=wall)
    for conv in CONVENTIONS:
        for part in COST_PARTS:
            rec[cost_field(conv, part)] = math.inf
    return rec


def run_one(spec: ControllerSpec, scenario: Scenario, backend: str, plant_options: Mapping, key: str) -> dict:
    """One run's record: J under both conventions with parts, wall and solve times, status.

    A run that diverges (:class:`SimulationDiverged`) or whose solver fails
    (:class:`SolverError`) is recorded with J = inf and its status, never NaN.
    """
    from graspsim.runner import run

    base = {
        "key": key,
        "controller": spec.label,
        "input_noise": scenario.noise.input_pct,
        "output_noise": scenario.noise.output_pct,
        "seed": scenario.seed,
        "n_solves": None,
        "solve_median_s": None,
        "solve_max_s": None,
        "message": "",
    }
    t0 = time.perf_counter()
    try:
        rollout = run(spec.make(), spec.scenario_for(scenario), backend=backend, plant_options=dict(plant_options))
    except SimulationDiverged as exc:
        return _failed_record(base, STATUS_DIVERGED, str(exc), time.perf_counter() - t0)
    except SolverError as exc:
        return _failed_record(base, STATUS_SOLVER, str(exc), time.perf_counter() - t0)
    rec = dict(base, status=STATUS_OK, wall_time_s=rollout.wall_time)
    for conv in CONVENTIONS:
        c = rollout.costs[conv]
        for part in COST_PARTS:
            rec[cost_field(conv, part)] = float(getattr(c, part))
    times = _solve_times(rollout.controller_info)
    if times:
        rec["n_solves"] = len(times)
        rec["solve_median_s"] = statistics.median(times)
        rec["solve_max_s"] = max(times)
    return rec


def run_task(task: Task) -> list[dict]:
    """Run every seed of ``task``; returns one record per seed (no trajectories)."""
    out = []
    for seed, key in zip(task.seeds, task.keys):
        sc = task.scenario.with_noise(task.input_noise, task.output_noise, seed)
        out.append(run_one(task.controller, sc, task.backend, dict(task.plant_options), key))
    return out


def run_seeds(spec: ControllerSpec, scenario: Scenario, seeds: Iterable[int], *, backend: str = "ode",
              plant_options: Mapping | None = None, workers: int = 1) -> list[dict]:
    """One controller over many noise seeds in one call, on ``workers`` threads; records in seed order.

    The compiled loops release the GIL, so threads run seeds in parallel with no new
    process (no re-import, no re-compile). Rows carry no store key.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", workers, "allowed: an integer >= 1")
    opts = dict(plant_options or {})

    def one(seed: int) -> dict:
        return run_one(spec, replace(scenario, seed=seed), backend, opts, key="")

    seeds = list(seeds)
    if workers == 1:
        return [one(s) for s in seeds]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, seeds))


TIMING_FIELDS = ("wall_time_s", "solve_median_s", "solve_max_s")
"""Fields of a record that measure the machine, not the run; everything else is deterministic."""


def deterministic(record: dict) -> dict:
    """A record without its timing fields: equal for equal configurations, wherever they ran."""
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}
