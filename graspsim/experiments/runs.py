"""One run and one task of a sweep: the cost records, never a trajectory.

:func:`run_task` runs :func:`graspsim.runner.run` for each seed of a task and returns only the
cost and safety records (:data:`graspsim.experiments.store.FIELD_NAMES`), so a sweep's memory does not grow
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

import numpy as np

from graspsim.controllers.core.plugins import STATUS_TIME_LIMIT
from graspsim.errors import ConfigError, ControllerFailure, SimulationDiverged, SolverError
from graspsim.experiments.plan import Task
from graspsim.experiments.specs import ControllerSpec
from graspsim.experiments.store import CONVENTIONS, COST_PARTS, cost_field
from graspsim.presets import Scenario

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_SOLVER = "solver_error"
STATUS_CONTROLLER = "controller_error"
FAILURES = (STATUS_CONTROLLER, STATUS_TIME_LIMIT)
"""Statuses of a run whose controller misbehaved (raised, returned NaN or a wrong shape, or ran
over its time limit): recorded with the reason, the sweep goes on, the command exits non-zero.
A diverged run or a solver failure is a result of the controller, not a failure of its code."""


def _solve_times(info: Mapping[str, Any]) -> list[float]:
    """Per-solve wall times in [s] from a controller's ``info()["solves"]`` (MPC), else []."""
    return [float(s["wall_time"]) for s in info.get("solves", ())]


def _failed_record(base: dict, status: str, message: str, wall: float, cpu: float) -> dict:
    rec = dict(base, status=status, message=message, wall_time_s=wall, cpu_time_s=cpu)
    for conv in CONVENTIONS:
        for part in COST_PARTS:
            rec[cost_field(conv, part)] = math.inf
    return rec


def safety(rollout, scenario: Scenario, damage_threshold: float | None = None) -> dict[str, float]:
    """The safety figures of a run: the peak tissue force [N] over the run and the time [s] the tissue
    force spent above ``damage_threshold`` [N] (None: the task's peak force, the paper's 50 N full scale).

    The force is the plant's own law (:mod:`graspsim.tissues`) at every sample state, F(p, v, z), so a
    relaxing tissue is measured by its relaxed force; the time is dt times the samples above.
    """
    from graspsim import tissues

    record = scenario.plant_record
    model = tissues.model_of(record)
    x = rollout.x[:-1]
    force = np.asarray(model.force(x[:, 0], x[:, 1], x[:, 2:].T, record.packed()), dtype=float)
    force = np.broadcast_to(force, x[:, 0].shape)
    limit = scenario.tissue.peak_force if damage_threshold is None else float(damage_threshold)
    dt = scenario.conventions.sample_period
    return {"peak_force_N": float(np.max(force)), "time_above_s": float(np.count_nonzero(force > limit)) * dt}


class _Alarm:
    """Stops a run after ``seconds`` of wall time by SIGALRM (in the main thread of a process only:
    elsewhere the guard of an external controller checks its deadline at every call)."""

    def __init__(self, seconds: float | None, name: str) -> None:
        self.seconds, self.name, self._old = seconds, name, None

    def __enter__(self):
        import signal
        import threading

        if self.seconds is None or not hasattr(signal, "setitimer") or threading.current_thread() \
                is not threading.main_thread():
            self.seconds = None
            return self

        def on_alarm(signum, frame):
            raise ControllerFailure(self.name, f"exceeded the time limit of {self.seconds:g} s per run",
                                    status=STATUS_TIME_LIMIT)

        self._old = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc) -> None:
        if self.seconds is not None:
            import signal

            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._old)


def run_one(spec: ControllerSpec, scenario: Scenario, backend: str, plant_options: Mapping, key: str,
            *, time_limit: float | None = None, damage_threshold: float | None = None) -> dict:
    """One run's record: J under both conventions with parts, the safety figures, wall, CPU and
    solve times, status.

    A run that diverges (:class:`SimulationDiverged`) or whose solver fails (:class:`SolverError`)
    is recorded with J = inf and its status, never NaN; so is a run whose controller misbehaves
    (:class:`ControllerFailure`: :data:`FAILURES`), with the reason in ``message``. ``time_limit``:
    seconds of wall time a run may take (None: no limit).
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
        "peak_force_N": None,
        "time_above_s": None,
        "message": "",
    }
    t0, c0 = time.perf_counter(), time.thread_time()

    def failed(status: str, exc: Exception) -> dict:
        return _failed_record(base, status, str(exc), time.perf_counter() - t0, time.thread_time() - c0)

    own = spec.scenario_for(scenario)
    try:
        with _Alarm(time_limit, spec.label):
            controller = spec.make()
            if time_limit is not None and hasattr(controller, "time_limit"):
                controller.time_limit = time_limit
            rollout = run(controller, own, backend=backend, plant_options=dict(plant_options))
    except SimulationDiverged as exc:
        return failed(STATUS_DIVERGED, exc)
    except SolverError as exc:
        return failed(STATUS_SOLVER, exc)
    except ControllerFailure as exc:
        return failed(exc.status if exc.status in FAILURES else STATUS_CONTROLLER, exc)
    rec = dict(base, status=STATUS_OK, wall_time_s=rollout.wall_time, cpu_time_s=time.thread_time() - c0)
    for conv in CONVENTIONS:
        c = rollout.costs[conv]
        for part in COST_PARTS:
            rec[cost_field(conv, part)] = float(getattr(c, part))
    rec.update(safety(rollout, own, damage_threshold))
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
        out.append(run_one(task.controller, sc, task.backend, dict(task.plant_options), key,
                           time_limit=task.time_limit, damage_threshold=task.damage_threshold))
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


TIMING_FIELDS = ("wall_time_s", "cpu_time_s", "solve_median_s", "solve_max_s")
"""Fields of a record that measure the machine, not the run; everything else is deterministic."""


def deterministic(record: dict) -> dict:
    """A record without its timing fields: equal for equal configurations, wherever they ran."""
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}
