"""A sweep's plan: controllers x noise cells x seeds on one scenario, cut into tasks of a few seconds.

A :class:`SweepPlan` becomes a list of tasks (:class:`Task`), each one controller, one cell and a
chunk of seeds sized by a rough cost model of a run (:func:`run_seconds`) to about
:data:`TARGET_TASK_S` of work. The same model estimates a whole sweep's time
(:func:`estimated_seconds`), printed before any work. Every run is keyed by its configuration
and :func:`code_version` (:func:`graspsim.experiments.store.run_key`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

from graspsim.errors import ConfigError
from graspsim.experiments.specs import ControllerSpec
from graspsim.experiments.store import run_key
from graspsim.presets import Scenario

TARGET_TASK_S = 3.0
"""Aimed-at seconds of work per task: long beside the scheduling overhead (ms),
short enough for load balance and for little lost work on a kill."""

_RUN_SECONDS = {"ode": 0.08, "mujoco": 0.5}
"""Rough seconds per 20-s run at the paper's period, by backend (task sizing and the plan's estimate)."""
_CONTROLLER_FACTOR = {"mpc": 5.0, "olopt": 1.0, "mpc_rti": 125.0, "mpc_fast": 5.0, "mpc-adaptive": 1.0,
                      "mpc-robust": 20.0, "mpc-robust-adaptive": 150.0}
"""Rough cost of a run of a controller relative to a PID run (task sizing and the plan's estimate;
MPC's is for t_p = t_a = 1 s and scales with t_p / t_a; mpc-adaptive's from the benchmark suite's
3420 runs: 7.4-8.2 CPU-s per 20-s run at its default t_p = 1 s, t_a = 10 ms). mpc-robust: ~1.2-1.6 CPU-s per
20-s run at 5 %/5 % over the 9 x 9 mismatch map (its tree of up to 9 scenarios by Newton SQP, built
once per cell in ~5 s), so a task is one seed and a kill loses one run."""


_EXTERNAL_FACTOR = 40.0
"""Rough cost of a run of an external controller relative to a PID run: ``act(t, y)`` called from
Python at every sample (``graspsim bench``: protocol_act_over_compiled)."""


def _controller_factor(spec: "ControllerSpec") -> float:
    from graspsim.controllers.core.base import is_builtin

    f = _CONTROLLER_FACTOR.get(spec.name, 1.0 if is_builtin(spec.name) else _EXTERNAL_FACTOR)
    if spec.name in ("mpc", "mpc_fast", "mpc-adaptive", "mpc-robust", "mpc-robust-adaptive"):
        from graspsim.controllers.core.options import controller_options

        opts = {k: o.default for k, o in controller_options(spec.name).items()}  # the class's own t_p, t_a
        opts.update(spec.options)
        f *= float(opts["prediction_horizon"]) / float(opts["applied_horizon"])
    return f


def run_seconds(spec: ControllerSpec, scenario: Scenario, backend: str) -> float:
    """Rough seconds of one run of ``spec`` on ``scenario`` and ``backend`` (the cost model of task
    sizing: :data:`_RUN_SECONDS` scaled by the controller, the sample period and the grasp's length)."""
    per_run = _RUN_SECONDS.get(backend, 1.0) * _controller_factor(spec)
    per_run *= 1e-4 / scenario.conventions.sample_period * scenario.reference_spec.t_final / 20.0
    return per_run


def code_version() -> str:
    """The version string that enters every run key: the package version and the digest of the
    source that computes a run (:func:`graspsim.sourcedigest.digest`).

    Results of edited code therefore never mix with older ones: a changed source is
    another configuration (a new ``--out`` folder is needed).
    """
    from graspsim import __version__
    from graspsim.sourcedigest import digest

    return f"graspsim {__version__} src {digest()[:12]}"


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
    time_limit: float | None = None
    """Seconds of wall time a run may take; None: no limit."""
    damage_threshold: float | None = None
    """Tissue force [N] above which a run's time is counted (None: the peak force)."""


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
    time_limit: float | None = None
    """Seconds of wall time a run may take before it is recorded as failed; None: no limit. Not part
    of a run's key (a run that finishes gives the same numbers under any limit)."""
    damage_threshold: float | None = None
    """Tissue force [N] above which a run's time is counted (``time_above_s``); None: the peak force.
    Part of a run's key when given."""
    tag: tuple[tuple[str, Any], ...] = ()
    """Extra identity of every run (a benchmark task's name and version), part of each key."""
    _keys: dict = field(default_factory=dict, compare=False, repr=False)
    _scenarios: dict = field(default_factory=dict, compare=False, repr=False)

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
        object.__setattr__(self, "tag", tuple(sorted(self.tag)))
        if self.time_limit is not None and not (self.time_limit > 0 and math.isfinite(self.time_limit)):
            raise ConfigError("--time-limit", self.time_limit, "allowed: a number of seconds > 0")
        if self.damage_threshold is not None and not (self.damage_threshold > 0
                                                      and math.isfinite(self.damage_threshold)):
            raise ConfigError("--damage-threshold", self.damage_threshold, "allowed: a force in N > 0")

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
            scenario = dict(self._scenario_dict(cell, seed))
            if self.tag:
                scenario["task"] = dict(self.tag)
            if self.damage_threshold is not None:
                scenario["damage_threshold"] = float(self.damage_threshold)
            self._keys[k] = run_key(
                scenario=scenario,
                controller=spec.identity(),
                backend=self.backend,
                plant_options=dict(self.plant_options),
                version=code_version(),
            )
        return self._keys[k]

    def _scenario_dict(self, cell: tuple[float, float], seed: int) -> dict:
        """``scenario.with_noise(*cell, seed).as_dict()``, once per (cell, seed): every controller's
        run there shares it (the dict of a 200,000-sample task is ~0.3 ms, 4840 of them a map's 1.6 s)."""
        d = self._scenarios.get((cell, seed))
        if d is None:
            d = self._scenarios[(cell, seed)] = self.scenario.with_noise(cell[0], cell[1], seed).as_dict()
        return d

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
        per_run = run_seconds(spec, self.scenario, self.backend)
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
                            time_limit=self.time_limit,
                            damage_threshold=self.damage_threshold,
                        )
                    )
        return out


    def estimated_seconds(self) -> float:
        """Rough CPU seconds of every run of the plan (:func:`run_seconds`)."""
        per_cell = len(self.cells) * len(self.seeds)
        return sum(run_seconds(s, self.scenario, self.backend) * per_cell for s in self.controllers)


def estimated_seconds(plans: Sequence[SweepPlan]) -> float:
    """Rough CPU seconds of every run of ``plans``."""
    return sum(p.estimated_seconds() for p in plans)
