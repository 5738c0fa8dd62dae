"""The sweep engine: a task graph of closed-loop runs, executed locally or on Dask.

A :class:`SweepPlan` is controllers x noise cells x seeds on one scenario and
backend. It becomes a list of :class:`Task`\\ s, each one controller, one cell
and a chunk of seeds sized to a few seconds of work. :func:`run_task` runs
:func:`graspsim.runner.run` for each seed and returns only the cost records
(:data:`graspsim.experiments.store.FIELD_NAMES`), never a trajectory, so a
sweep's memory does not grow with its size.

The numbers of a run depend only on its configuration: the noise comes from
the run's own seed (:func:`graspsim.noise.draw_noise`), and the controller is
constructed afresh for every run. So a sweep gives the same table on one
process, on a pool, or on a Dask cluster, in any order of completion
(``tests/test_sweep.py`` checks all three, exactly).

Executors (same task function, same results):

* :class:`LocalExecutor`: in this process (1 worker) or a ``spawn`` process pool;
* :class:`DaskExecutor`: a ``dask.distributed`` scheduler at an address. The
  workers must be able to import ``graspsim``.

:func:`execute` sends the tasks not yet in the store, and commits each task's
rows as it finishes; killed at any moment and run again, it redoes only the
unfinished tasks.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from graspsim.errors import ConfigError, SimulationDiverged, SolverError
from graspsim.experiments.store import COST_PARTS, CONVENTIONS, ResultStore, cost_field, run_key
from graspsim.presets import Scenario

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_SOLVER = "solver_error"

TARGET_TASK_S = 3.0
"""Aimed-at seconds of work per task: long beside the scheduling overhead (ms),
short enough for load balance and for little lost work on a kill."""

_RUN_SECONDS = {"ode": 0.08, "mujoco": 0.5}
"""Rough seconds per 20-s run at the paper's period, by backend (for task sizing only)."""
_CONTROLLER_FACTOR = {"mpc": 5.0, "olopt": 1.0, "mpc_rti": 125.0, "mpc_fast": 5.0, "mpc-adaptive": 10.0,
                      "mpc-robust": 150.0, "mpc-robust-adaptive": 150.0}
"""Rough cost of a run of a controller relative to a PID run (for task sizing only;
MPC's is for t_p = t_a = 1 s and scales with t_p / t_a). mpc-robust: ~3 CPU-s per 20-s run at
5 %/5 % (its 9-scenario tree by Newton SQP; minutes where IPOPT takes over on soft tissue), so a
task is one seed and a kill loses one run."""


def _controller_factor(spec: "ControllerSpec") -> float:
    f = _CONTROLLER_FACTOR.get(spec.name, 1.0)
    if spec.name in ("mpc", "mpc_fast", "mpc-adaptive", "mpc-robust", "mpc-robust-adaptive"):
        from graspsim.controllers.options import controller_options

        opts = {k: o.default for k, o in controller_options(spec.name).items()}  # the class's own t_p, t_a
        opts.update(spec.options)
        f *= float(opts["prediction_horizon"]) / float(opts["applied_horizon"])
    return f


_SOURCE_DIGEST: str | None = None


def code_version() -> str:
    """The version string that enters every run key: the package version and a digest of the
    source that computes a run (graspsim's core, plants and tissue models, the controllers, the MJCF model).

    Results of edited code therefore never mix with older ones: a changed source is
    another configuration (a new ``--out`` folder is needed).
    """
    global _SOURCE_DIGEST
    from graspsim import __version__

    if _SOURCE_DIGEST is None:
        import hashlib
        from pathlib import Path

        import graspsim
        import graspsim.controllers
        from graspsim.plants.mujoco import default_mjcf

        root = Path(graspsim.__file__).resolve().parent
        not_numbers = {"cli.py", "bench.py", "__main__.py"}  # do not change a run's numbers
        files = [f for f in sorted(root.glob("*.py")) if f.name not in not_numbers]
        files += sorted((root / "plants").glob("*.py"))
        files += sorted((root / "tissues").glob("*.py"))  # the tissue laws of plant and belief
        files += [root / "experiments" / "sweep.py"]  # decides what a stored record holds
        files += sorted(Path(graspsim.controllers.__file__).resolve().parent.glob("*.py"))
        files += [default_mjcf()]
        h = hashlib.sha256()
        for f in files:
            h.update(f.name.encode())
            h.update(f.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()[:12]
    return f"graspsim {__version__} src {_SOURCE_DIGEST}"


MODEL = "model"
"""The reserved ``--controllers`` key choosing the controller's model: ``NAME@model=truth``."""
MODEL_BELIEF, MODEL_TRUTH = "belief", "truth"
MODELS = (MODEL_BELIEF, MODEL_TRUTH)


@dataclass(frozen=True)
class ControllerSpec:
    """A controller by registry name, with constructor options and a label for tables."""

    name: str
    """Registry name (:func:`graspsim.controllers.make`)."""
    options: tuple[tuple[str, Any], ...] = ()
    """Constructor keyword options, as sorted (name, value) pairs of JSON values."""
    label: str = ""
    """Name in tables and figures; default the registry name, with its options as in
    ``--controllers``: ``pid@kp=500``."""
    model: str = MODEL_BELIEF
    """Whose tissue the controller models: ``"belief"``, the scenario's model (``--model-*``), or
    ``"truth"``, the plant's (a known-model baseline: ``mpc@model=truth``)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "options", tuple(sorted((str(k), v) for k, v in self.options)))
        if self.model not in MODELS:
            raise ConfigError(f"{self.name}@{MODEL}", self.model, "allowed: " + " or ".join(MODELS))
        if not self.label:
            from graspsim.controllers.options import format_value

            label = self.name + "".join(f"@{k}={format_value(v)}" for k, v in self.options)
            object.__setattr__(self, "label", label + (f"@{MODEL}={self.model}" if self.knows_truth else ""))

    @property
    def knows_truth(self) -> bool:
        return self.model == MODEL_TRUTH

    def scenario_for(self, scenario: Scenario) -> Scenario:
        """The scenario this controller runs: ``scenario``, with the truth as its model if it knows it."""
        return scenario.with_known_model() if self.knows_truth else scenario

    @classmethod
    def of(cls, name: str, *, label: str = "", **options: Any) -> "ControllerSpec":
        return cls(name, tuple(options.items()), label)

    def make(self):
        from graspsim.controllers import make

        return make(self.name, **dict(self.options))

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "options": dict(self.options), "label": self.label,
                **({"model": self.model} if self.knows_truth else {})}

    def identity(self) -> dict[str, Any]:
        """What determines the numbers (the label does not)."""
        out = {"name": self.name, "options": dict(self.options)}
        if self.knows_truth:  # a belief run keeps the key it always had
            out["model"] = self.model
        return out


@dataclass(frozen=True)
class Task:
    """One controller, one noise cell, a chunk of seeds."""

    controller: ControllerSpec
    scenario: Scenario
    """The base scenario; each run takes its noise levels and seed from the task."""
    backend: str
    plant_options: tuple[tuple[str, Any], ...]
    input_noise: float
    """Input noise std in [%] of the peak force."""
    output_noise: float
    """Output noise std in [%] of the maximum position/velocity."""
    seeds: tuple[int, ...]
    keys: tuple[str, ...]
    """The run key of each seed (:func:`graspsim.experiments.store.run_key`)."""


def check_controllers(specs: Sequence[ControllerSpec], field: str = "--controllers",
                      scenario: Scenario | None = None) -> None:
    """Refuse a controller the registry does not have, or (given ``scenario``) options that do not fit it.

    With ``scenario``, each spec is built and asked :meth:`Controller.check` (e.g. a control
    interval that is not a whole multiple of the sample period), so a sweep refuses it
    before any run instead of failing in a worker.
    """
    from graspsim.controllers import available

    have = available()
    for s in specs:
        if s.name not in have:
            raise ConfigError(field, s.name, "allowed: one of " + ", ".join(have))
    if scenario is not None:
        for s in specs:
            try:
                s.make().check(s.scenario_for(scenario))
            except ConfigError as exc:
                raise ConfigError(f"{field} {s.label}: {exc.field}", exc.value, exc.allowed) from None


@dataclass(frozen=True)
class SweepPlan:
    """Controllers x cells x seeds of one scenario on one backend."""

    controllers: tuple[ControllerSpec, ...]
    scenario: Scenario
    cells: tuple[tuple[float, float], ...]
    """(input %, output %) noise levels."""
    seeds: tuple[int, ...]
    backend: str = "ode"
    plant_options: tuple[tuple[str, Any], ...] = ()
    seeds_per_task: int | None = None
    """Seeds per task; None sizes tasks to about :data:`TARGET_TASK_S` seconds."""
    _keys: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        labels = [c.label for c in self.controllers]
        if len(set(labels)) != len(labels):
            raise ConfigError("controllers", labels, "allowed: distinct controller labels")
        ids = [json.dumps(c.identity(), sort_keys=True, default=list) for c in self.controllers]
        if len(set(ids)) != len(ids):  # they would share run keys, so one's rows would carry the other's label
            raise ConfigError("controllers", labels, "allowed: controllers that differ in name or options")
        if not self.controllers or not self.cells or not self.seeds:
            raise ConfigError("sweep", "empty", "allowed: at least one controller, cell and seed")
        object.__setattr__(self, "cells", tuple((float(a), float(b)) for a, b in self.cells))
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "plant_options", tuple(sorted(self.plant_options)))

    @property
    def n_runs(self) -> int:
        return len(self.controllers) * len(self.cells) * len(self.seeds)

    def config(self) -> dict[str, Any]:
        """Everything that defines the sweep, JSON-like (for the folder check and results.json)."""
        base = Scenario(
            tissue=self.scenario.tissue,
            model=self.scenario.model,
            plant_tissue=self.scenario.plant_tissue,
            model_tissue=self.scenario.model_tissue,
            weights=self.scenario.weights,
            reference_spec=self.scenario.reference_spec,
            conventions=self.scenario.conventions,
        )
        return {
            "scenario": base.as_dict(),
            "controllers": [c.as_dict() for c in self.controllers],
            "cells": [list(c) for c in self.cells],
            "seeds": list(self.seeds),
            "backend": self.backend,
            "plant_options": dict(self.plant_options),
            "version": code_version(),
        }

    def key(self, spec: ControllerSpec, cell: tuple[float, float], seed: int) -> str:
        k = (spec, cell, seed)
        if k not in self._keys:
            sc = self.scenario.with_noise(cell[0], cell[1], seed)
            self._keys[k] = run_key(
                scenario=sc.as_dict(),
                controller=spec.identity(),
                backend=self.backend,
                plant_options=dict(self.plant_options),
                version=code_version(),
            )
        return self._keys[k]

    def runs(self) -> Iterator[tuple[ControllerSpec, tuple[float, float], int, str]]:
        """Every (controller, cell, seed, key), in the table's order."""
        for spec in self.controllers:
            for cell in self.cells:
                for seed in self.seeds:
                    yield spec, cell, seed, self.key(spec, cell, seed)

    def keys(self) -> list[str]:
        return [k for *_, k in self.runs()]

    def chunk_size(self, spec: ControllerSpec) -> int:
        if self.seeds_per_task is not None:
            return max(1, int(self.seeds_per_task))
        per_run = _RUN_SECONDS.get(self.backend, 1.0) * _controller_factor(spec)
        per_run *= 1e-4 / self.scenario.conventions.sample_period * self.scenario.reference_spec.t_final / 20.0
        return max(1, int(TARGET_TASK_S / max(per_run, 1e-6)))

    def tasks(self, done: set[str] | frozenset = frozenset()) -> list[Task]:
        """Tasks for the runs not in ``done``; the costliest controllers first (load balance).

        If ``done`` is a mutable set, the planned keys are added to it, so that plans
        sharing runs (same configuration) can be planned one after another without
        running anything twice.
        """
        out: list[Task] = []
        for spec in sorted(self.controllers, key=_controller_factor, reverse=True):
            size = self.chunk_size(spec)
            for cell in self.cells:
                todo = []
                for s in self.seeds:
                    k = self.key(spec, cell, s)
                    if k not in done:
                        todo.append((s, k))
                        if isinstance(done, set):
                            done.add(k)
                for i in range(0, len(todo), size):
                    part = todo[i : i + size]
                    out.append(
                        Task(
                            controller=spec,
                            scenario=self.scenario,
                            backend=self.backend,
                            plant_options=self.plant_options,
                            input_noise=cell[0],
                            output_noise=cell[1],
                            seeds=tuple(s for s, _ in part),
                            keys=tuple(k for _, k in part),
                        )
                    )
        return out


# -- one task --------------------------------------------------------------------------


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


# -- executors -------------------------------------------------------------------------


def _interrupt_on_sigterm() -> Callable[[], None]:
    """SIGTERM as Ctrl-C while a pool runs (the caller's ``finally`` then stops the workers; SIGTERM's
    default would end this process alone and leave them computing); returns the undo."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, old)


class LocalExecutor:
    """Tasks in this process (``workers = 1``) or in a pool of ``spawn``\\ ed processes."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ConfigError("--workers", workers, "allowed: an integer >= 1")

    def describe(self) -> dict[str, Any]:
        return {"executor": "local", "workers": self.workers}

    def imap_unordered(self, fn: Callable[[Task], list[dict]], tasks: Sequence[Task],
                       init: tuple[Callable, tuple] | None = None) -> Iterator[list[dict]]:
        """``fn`` of each task, in order of completion; ``init = (f, args)`` runs ``f(*args)`` once in
        each worker process before its first task (in this process, the caller has its state already)."""
        if self.workers == 1 or len(tasks) <= 1:
            for t in tasks:
                yield fn(t)
            return
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        ctx = multiprocessing.get_context("spawn")
        initializer, initargs = init if init is not None else (None, ())
        pool = ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)), mp_context=ctx,
                                   initializer=initializer, initargs=initargs)
        finished_all = False
        on_term = _interrupt_on_sigterm()
        try:
            # Keep a bounded number of tasks in flight: memory stays flat however large the sweep.
            pending = iter(tasks)
            running = set()
            for t in pending:
                running.add(pool.submit(fn, t))
                if len(running) >= 4 * self.workers:
                    break
            while running:
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for f in finished:
                    for t in pending:
                        running.add(pool.submit(fn, t))
                        break
                    yield f.result()
            finished_all = True
        finally:
            # Done: wait for the idle workers to exit, so that their memory is given back before
            # the caller goes on (reproduce re-runs traces in this process). Interrupted: do not
            # wait, and stop the workers' running tasks (their records are lost, the finished kept).
            if not finished_all:
                for proc in multiprocessing.active_children():
                    proc.terminate()
            pool.shutdown(wait=finished_all, cancel_futures=not finished_all)
            on_term()

    def close(self) -> None:
        pass


class DaskExecutor:
    """Tasks on a ``dask.distributed`` scheduler at ``address`` (``tcp://HOST:PORT``)."""

    def __init__(self, address: str, *, timeout: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover
            raise ConfigError("--scheduler", address, f"allowed: with dask.distributed installed ({exc})") from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(
                "--scheduler", address, f"allowed: the address of a running dask scheduler, tcp://HOST:PORT ({exc})"
            ) from None

    def describe(self) -> dict[str, Any]:
        return {"executor": "dask", "scheduler": self.address, "workers": len(self.client.scheduler_info()["workers"])}

    def imap_unordered(self, fn, tasks: Sequence[Task], init: tuple[Callable, tuple] | None = None
                       ) -> Iterator[list[dict]]:
        """``fn`` of each task, in order of completion; ``init = (f, args)`` runs ``f(*args)`` on each
        worker connected now (a worker that joins later does without: ``init`` only saves work)."""
        from distributed import as_completed

        if not tasks:
            return
        if init is not None:
            self.client.run(init[0], *init[1])
        futures = self.client.map(fn, list(tasks), pure=False)
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                result = fut.result()
                fut.release()
                yield result
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        self.client.close()


def make_executor(*, workers: int | None = None, scheduler: str | None = None):
    """A :class:`DaskExecutor` if ``scheduler`` is given, else a :class:`LocalExecutor`."""
    if scheduler:
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)


# -- running a plan --------------------------------------------------------------------


def _solve_open_loop(problem: tuple["ControllerSpec", Scenario]) -> dict[str, dict]:
    """Solve one open-loop problem of :func:`open_loop_solutions` in this process; its cache entries."""
    from graspsim.controllers import olopt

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
    from graspsim.controllers import olopt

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

    Several plans run as one task graph (runs they share run once).
    """
    t0 = time.perf_counter()
    plans = [plans] if isinstance(plans, SweepPlan) else list(plans)
    executor = executor or LocalExecutor(1)
    done = store.done_keys()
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


TIMING_FIELDS = ("wall_time_s", "solve_median_s", "solve_max_s")
"""Fields of a record that measure the machine, not the run; everything else is deterministic."""


def deterministic(record: dict) -> dict:
    """A record without its timing fields: equal for equal configurations, wherever they ran."""
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}


def table(plan: SweepPlan, store: ResultStore) -> list[dict]:
    """Every row of the plan, in the plan's order (controller, cell, seed)."""
    return store.rows(plan.keys())


def split_specs(text: str) -> list[str]:
    """``"pid,mpc@terminal_weights=[1,2]"`` -> ``["pid", "mpc@terminal_weights=[1,2]"]``: commas inside
    brackets belong to a value."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth = max(0, depth - 1)
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def parse_spec(text: str, *, base: Mapping[str, Mapping[str, Any]] | None = None,
               extra: Mapping[str, str] | None = None, field: str = "--controllers") -> ControllerSpec:
    """One controller spec: ``NAME`` or ``NAME@KEY=VALUE@KEY=VALUE...`` (``@label=TEXT`` names it).

    The options are, in increasing priority: ``base[NAME]`` (typed, already validated: the
    ``[controller.NAME]`` table of ``--config``), the ``@KEY=VALUE`` pairs, then ``extra``
    (``--set KEY=VALUE`` texts). Values are parsed to the constructor's types and the controller
    is built once (:func:`graspsim.controllers.options.parse`). The label is ``label=``'s, else
    the text as written (``mpc@applied_horizon=0.01``), else the name.
    """
    from graspsim.controllers import available
    from graspsim.controllers.options import LABEL, parse

    text = text.strip()
    name, *pairs = [p.strip() for p in text.split("@")]
    if name not in available():
        raise ConfigError(field, name, "allowed: one of " + ", ".join(available()))
    label = ""
    model = MODEL_BELIEF
    raw: dict[str, str] = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"{field} {text}", pair, "allowed: NAME@KEY=VALUE[@KEY=VALUE...]")
        if key == LABEL:
            if not value.strip():
                raise ConfigError(f"{field} {text}", pair, "allowed: a non-empty label")
            label = value.strip()
        elif key == MODEL:
            model = value.strip()
            if model not in MODELS:
                raise ConfigError(f"{field} {text}", pair, "allowed: " + " or ".join(f"{MODEL}={m}" for m in MODELS))
        else:
            raw[key] = value
    opts = dict(base.get(name, {})) if base else {}
    if raw:
        opts.update(parse(name, raw, where=f"{field} {text}", text=True, build=False))
    if extra:
        opts.update(parse(name, dict(extra), where="--set", text=True, build=False))
    # the merged set, built once: range checks that span sources (t_a <= t_p) see it whole
    opts = parse(name, opts, where=f"{field} {text}" + (" with --set" if extra else ""), text=False)
    if not label:
        label = text if pairs and (raw or model != MODEL_BELIEF) else name
    return ControllerSpec(name, tuple(opts.items()), label, model)


def parse_controllers(text: str | Sequence[str] | None, default: Iterable[str], *,
                      base: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[ControllerSpec, ...]:
    """``"pid,fldb,mpc@applied_horizon=0.01"`` (or a list of such) as specs; None gives ``default``.

    Each item is a :func:`parse_spec`; ``base`` holds the ``[controller.NAME]`` options of
    ``--config``, applied to every spec of that name.
    """
    if text is None:
        names = list(default)
    elif isinstance(text, str):
        names = split_specs(text)
    else:
        names = [n for part in text for n in split_specs(part)]
    if not names:
        raise ConfigError("--controllers", text, "allowed: a comma-separated list of controller names")
    specs = tuple(parse_spec(n, base=base) for n in dict.fromkeys(names))
    check_controllers(specs)
    return specs
