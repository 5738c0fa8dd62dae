"""``graspsim benchmark``: a suite of named, versioned tasks, a scorecard per task, a resumable store.

* :mod:`.tasks` -- the tasks (``paper``, ``noise-plane``, ``stiffness``, ``viscoelastic``,
  ``patients``), their sizes and versions;
* :mod:`.population` -- the ``patients`` population, drawn once with a fixed seed;
* :mod:`.scorecard` -- J over the best, the paired test, wins, divergences, failures, safety
  figures and CPU time, per cell and per task;
* :mod:`.render` -- the Markdown tables, the printed summary and the PNG.

:func:`plan` builds every unit's :class:`~graspsim.experiments.plan.SweepPlan`; the plans run as
one task graph in one result store (:func:`graspsim.experiments.sweep.execute`), whose keys hold
the task's name and version but not the other controllers benchmarked: a run of a built-in is
computed once and reused by every later benchmark in the same folder, so benchmarking a new
controller runs only that controller's runs. :func:`build_scorecard` scores what the store holds.
"""

from __future__ import annotations

from typing import Any, Sequence

from graspsim.benchmark.tasks import DEFAULT_TASKS, TASKS, BenchTask, Unit, parse_tasks, task

__all__ = ["BUILTIN_SUITE", "DEFAULT_TASKS", "DEFAULT_DAMAGE_THRESHOLD", "TASKS", "BenchTask", "Unit", "parse_tasks",
           "build_scorecard", "plan", "task"]

BUILTIN_SUITE = ("pid", "fldb", "olopt", "mpc", "fldb-adaptive", "mpc-adaptive")
"""The built-in controllers a benchmark scores a controller beside (its leaderboard)."""

DEFAULT_DAMAGE_THRESHOLD = 50.0
"""Tissue force [N] above which time is counted as risking damage: the paper's 50 N full scale."""


def plan(tasks: Sequence[BenchTask], controllers, *, quick: bool = False, backend: str = "ode",
         damage_threshold: float = DEFAULT_DAMAGE_THRESHOLD, patients: int | None = None,
         seeds_per_task: int | None = None) -> list[tuple[BenchTask, list[Unit]]]:
    """Every task's units for ``controllers`` (specs). ``patients``: the population size of the
    ``patients`` task (default: its size)."""
    from dataclasses import replace

    from graspsim.errors import ConfigError

    if not (isinstance(damage_threshold, (int, float)) and damage_threshold > 0):
        raise ConfigError("--damage-threshold", damage_threshold, "allowed: a force in N > 0")
    out = []
    for t in tasks:
        if patients is not None and t.full.patients is not None:
            if isinstance(patients, bool) or not isinstance(patients, int) or patients < 1:
                raise ConfigError("--patients", patients, "allowed: an integer >= 1 (patients of the population)")
            t = replace(t, full=replace(t.full, patients=patients),
                        quick=replace(t.quick, patients=min(patients, t.quick.patients)))
        out.append((t, t.units(controllers, quick=quick, backend=backend, damage_threshold=float(damage_threshold),
                               seeds_per_task=seeds_per_task)))
    return out


def build_scorecard(planned: Sequence[tuple[BenchTask, list[Unit]]], tables: Sequence[Sequence[list[dict]]],
              controllers: Sequence[str], *, damage_threshold: float, quick: bool, backend: str) -> dict[str, Any]:
    """The scorecard of every task: ``tables[i][j]`` are the rows of unit j of task i."""
    from graspsim.benchmark.scorecard import score_task
    from graspsim.experiments.plan import code_version

    return {
        "version": code_version(),
        "backend": backend,
        "quick": quick,
        "damage_threshold_N": damage_threshold,
        "controllers": list(controllers),
        "tasks": [score_task(t, units, tabs, controllers, damage_threshold=damage_threshold, quick=quick)
                  for (t, units), tabs in zip(planned, tables)],
    }
