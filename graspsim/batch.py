"""Many noise realisations of one closed loop in one call, on one or more threads.

The compiled loops release the GIL, so a thread pool runs seeds in parallel
without new processes (no re-import, no re-compile). Only the cost records are
kept: a run's trajectories are dropped as soon as its J is computed, so memory
does not grow with the number of seeds.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

from controllers import make
from graspsim.errors import ConfigError, SimulationDiverged
from graspsim.presets import Scenario
from graspsim.runner import run


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one run: J under both state conventions, or the divergence."""

    controller: str
    seed: int
    status: str
    """``"ok"`` or ``"diverged"`` (then every J is +inf)."""
    costs: dict[str, dict[str, float]]
    """{"measured": Cost.as_dict(), "true": Cost.as_dict()}."""
    wall_time: float


def run_one(controller: str, scenario: Scenario, seed: int, *, backend: str = "ode",
            controller_options: dict[str, Any] | None = None,
            plant_options: dict[str, Any] | None = None) -> RunRecord:
    """One run of a named controller with noise seed ``seed``; a divergence is a record, not an error."""
    sc = replace(scenario, seed=seed)
    ctl = make(controller, **(controller_options or {}))
    try:
        r = run(ctl, sc, backend=backend, plant_options=plant_options)
    except SimulationDiverged:
        inf = {"total": float("inf"), "position": float("inf"), "velocity": float("inf"), "control": float("inf")}
        return RunRecord(controller, seed, "diverged", {"measured": inf, "true": dict(inf)}, 0.0)
    return RunRecord(controller, seed, "ok", {k: c.as_dict() for k, c in r.costs.items()}, r.wall_time)


def run_seeds(controller: str, scenario: Scenario, seeds, *, backend: str = "ode", workers: int = 1,
              controller_options: dict[str, Any] | None = None,
              plant_options: dict[str, Any] | None = None) -> list[RunRecord]:
    """Run ``controller`` once per seed; ``workers`` threads. Records come back in seed order."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", workers, "allowed: an integer >= 1")
    seeds = list(seeds)

    def one(seed):
        return run_one(controller, scenario, seed, backend=backend,
                       controller_options=controller_options, plant_options=plant_options)

    if workers == 1:
        return [one(s) for s in seeds]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, seeds))
