"""The benchmark's tasks: named, versioned families of scenarios, each with its scoring unit.

A task builds *units*: one scenario (a :class:`~graspsim.experiments.plan.SweepPlan` of one noise
cell and its seeds) with the values that place it in the task (its *cell*). Every task is scored
cell by cell on the runs' J (Eq. 4, the scenario's convention) and paired by seed; ``patients``
pools its units into one cell, paired by patient (a patient's J is the mean over its seeds).

=================  ========================================================  ==================
task               what it asks                                              size (full)
=================  ========================================================  ==================
``paper``          the paper's grasp under its 4 noise conditions (Sec. V)   4 x 10 seeds
``noise-plane``    input x output noise, 0 .. 10 % each (Fig. 6)             6 x 6 x 5 seeds
``stiffness``      alpha, beta of the truth 1/3 .. 3x the belief, at 5/5 %   5 x 5 x 5 seeds
``viscoelastic``   QLV truth (tau scale 0.1 .. 10 x relaxation 0 .. 0.8),    5 x 5 x 5 seeds
                   exponential belief of its elastic response, at 5/5 %
``patients``       50 tissues of :mod:`graspsim.benchmark.population`,       50 x 2 seeds
                   belief the nominal liver, at 5/5 %
=================  ========================================================  ==================

``--quick`` takes a subset of every task's cells and seeds (the corners of each grid, the first
patients), so a quick run's results are reused by the full run.

Versions. Each task's definition has a version; it enters every run's key, so results of
different definitions never mix. :func:`fingerprint` hashes a definition: the test suite keeps the
fingerprint of every version and fails if a definition changes under the same version.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np

from graspsim.errors import ConfigError
from graspsim.experiments.grammar import FRACTIONS, SCALES
from graspsim.experiments.plan import SweepPlan
from graspsim.experiments.specs import ControllerSpec
from graspsim.presets import Scenario

NOISE = (5.0, 5.0)
"""(input %, output %) of the model-error tasks: the paper's 5 % on both."""


@dataclass(frozen=True)
class Unit:
    """One scenario of a task: its cell (values that place it in the task) and its plan."""

    cell: tuple[tuple[str, Any], ...]
    """The cell's values, e.g. (("alpha_scale", 0.333), ("beta_scale", 3.0)); for ``patients`` the
    patient's index and parameters."""
    plan: SweepPlan


@dataclass(frozen=True)
class Size:
    """How much of a task runs: its cells' axis indices and its seeds."""

    seeds: int
    picks: tuple[tuple[int, ...], ...] | None = None
    """Per axis, the indices of the full grid that run (None: all)."""
    patients: int | None = None


@dataclass(frozen=True)
class BenchTask:
    """A named, versioned family of scenarios."""

    name: str
    version: int
    summary: str
    full: Size
    quick: Size
    build: Callable[..., list[tuple[dict, Scenario, tuple[float, float]]]]
    """``build(base, size) -> [(cell, scenario, noise)]``."""
    pairing: str = "seed"
    """``"seed"``: every unit is a cell, paired by seed; ``"unit"``: the units pool into one cell,
    paired by unit (patient)."""

    @property
    def ref(self) -> str:
        return f"{self.name}@{self.version}"

    def size_text(self, quick: bool = False) -> str:
        s = self.quick if quick else self.full
        if s.patients is not None:
            return f"{s.patients} x {s.seeds} seeds"
        dims = " x ".join(str(len(p)) for p in s.picks) if s.picks else ""
        return f"{dims} x {s.seeds} seeds" if dims else f"{s.seeds} seeds"

    def units(self, controllers: Sequence[ControllerSpec], *, quick: bool = False, base: Scenario | None = None,
              backend: str = "ode", damage_threshold: float | None = None, seeds_per_task: int | None = None
              ) -> list[Unit]:
        """The units of this task for ``controllers`` (the full size, or the quick subset)."""
        size = self.quick if quick else self.full
        base = base or Scenario()
        out = []
        for cell, scenario, noise in self.build(base, size):
            plan = SweepPlan(controllers=tuple(controllers), scenario=scenario, cells=(noise,),
                             seeds=tuple(range(size.seeds)), backend=backend, seeds_per_task=seeds_per_task,
                             damage_threshold=damage_threshold, tag=(("task", self.name), ("version", self.version)))
            out.append(Unit(tuple(cell.items()), plan))
        return out


def _pick(values: Sequence[float], size: Size, axis: int) -> list[float]:
    if size.picks is None:
        return list(values)
    return [values[i] for i in size.picks[axis]]


def _log_grid(lo: float, hi: float, n: int) -> list[float]:
    return [SCALES.round(v) for v in np.geomspace(lo, hi, n)]


def _lin_grid(lo: float, hi: float, n: int, axis=FRACTIONS) -> list[float]:
    return [axis.round(v) for v in np.linspace(lo, hi, n)]


PAPER_CONDITIONS = ((0.0, 0.0), (5.0, 0.0), (0.0, 5.0), (5.0, 5.0))
"""The paper's noise conditions (input %, output %): none, input, output, both (Sec. V-A..D)."""


def _paper(base: Scenario, size: Size):
    names = ("none", "input", "output", "both")
    return [({"condition": n, "input_noise": c[0], "output_noise": c[1]}, base, c)
            for n, c in zip(_pick(names, size, 0), _pick(PAPER_CONDITIONS, size, 0))]


NOISE_GRID = [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
"""Noise levels [%] of ``noise-plane`` on each axis."""


def _noise_plane(base: Scenario, size: Size):
    return [({"input_noise": a, "output_noise": b}, base, (a, b))
            for a in _pick(NOISE_GRID, size, 0) for b in _pick(NOISE_GRID, size, 1)]


STIFFNESS_GRID = _log_grid(1 / 3, 3.0, 5)
"""Scales of the truth's alpha and beta over the belief's in ``stiffness``."""


def _stiffness(base: Scenario, size: Size):
    from graspsim.experiments.mismatch import cell_scenario

    return [({"alpha_scale": a, "beta_scale": b}, cell_scenario(base, a, b), NOISE)
            for a in _pick(STIFFNESS_GRID, size, 0) for b in _pick(STIFFNESS_GRID, size, 1)]


TAU_GRID = _log_grid(0.1, 10.0, 5)
"""Scales of the QLV relaxation times in ``viscoelastic``."""
RELAXATION_GRID = _lin_grid(0.0, 0.8, 5)
"""Relaxation fractions sum g_i of ``viscoelastic``."""


def _viscoelastic(base: Scenario, size: Size):
    from graspsim.experiments.mismatch import qlv_cell_scenario
    from graspsim.tissues.qlv import QLVParams

    qlv = replace(base, plant_tissue=QLVParams(alpha=base.tissue.alpha, beta=base.tissue.beta), model=base.belief)
    return [({"tau_scale": t, "relaxation": r}, qlv_cell_scenario(qlv, t, r), NOISE)
            for t in _pick(TAU_GRID, size, 0) for r in _pick(RELAXATION_GRID, size, 1)]


def _patients(base: Scenario, size: Size):
    from graspsim.benchmark.population import population

    return [(p.as_dict(), p.scenario(base), NOISE) for p in population(size.patients)]


_ALL = (
    BenchTask("paper", 1, "the paper's grasp under its 4 noise conditions (Sec. V)",
              Size(10, ((0, 1, 2, 3),)), Size(1, ((0, 1, 2, 3),)), _paper),
    BenchTask("noise-plane", 1, "input x output noise, 0-10 % each (Fig. 6)",
              Size(5, ((0, 1, 2, 3, 4, 5), (0, 1, 2, 3, 4, 5))), Size(1, ((0, 5), (0, 5))), _noise_plane),
    BenchTask("stiffness", 1, "alpha, beta of the truth 1/3-3x the belief, at 5 %/5 % noise",
              Size(5, ((0, 1, 2, 3, 4), (0, 1, 2, 3, 4))), Size(1, ((0, 4), (0, 4))), _stiffness),
    BenchTask("viscoelastic", 1, "QLV truth (tau scale 0.1-10 x relaxation 0-0.8), exponential belief, 5 %/5 %",
              Size(5, ((0, 1, 2, 3, 4), (0, 1, 2, 3, 4))), Size(1, ((0, 4), (2, 4))), _viscoelastic),
    BenchTask("patients", 1, "50 drawn tissues (QLV, own jaw), belief the nominal liver, 5 %/5 %",
              Size(2, patients=50), Size(1, patients=3), _patients, pairing="unit"),
)

TASKS: dict[str, dict[int, BenchTask]] = {}
for _t in _ALL:
    TASKS.setdefault(_t.name, {})[_t.version] = _t

DEFAULT_TASKS = tuple(TASKS)
"""Every task, in the suite's order."""


def task(ref: str, field: str = "--tasks") -> BenchTask:
    """``NAME`` (its latest version) or ``NAME@VERSION``; ConfigError for an unknown task or version."""
    name, at, version = ref.strip().partition("@")
    if name not in TASKS:
        raise ConfigError(field, name, "allowed: one of " + ", ".join(TASKS))
    versions = TASKS[name]
    if not at:
        return versions[max(versions)]
    try:
        v = int(version)
    except ValueError:
        v = None
    if v not in versions:
        raise ConfigError(field, ref.strip(), f"allowed: {name}@" + " or @".join(str(k) for k in sorted(versions))
                          + f" (the versions of {name})")
    return versions[v]


def parse_tasks(text: str | None, field: str = "--tasks") -> tuple[BenchTask, ...]:
    """A comma list of task refs (None: every task at its latest version)."""
    if text is None:
        return tuple(task(n) for n in DEFAULT_TASKS)
    refs = [r for r in (p.strip() for p in text.split(",")) if r]
    if not refs:
        raise ConfigError(field, text, "allowed: a comma list of tasks: " + ", ".join(TASKS))
    out = tuple(dict.fromkeys(task(r, field) for r in refs))
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise ConfigError(field, text, "allowed: each task once (one version of it)")
    return out


def fingerprint(t: BenchTask, quick: bool = False) -> str:
    """SHA-256 (16 hex digits) of a task's definition: every unit's cell, scenario, noise and seeds."""
    from graspsim.experiments.store import config_hash

    spec = ControllerSpec("pid")
    units = [{"cell": dict(u.cell), "scenario": u.plan.scenario.as_dict(), "noise": list(u.plan.cells[0]),
              "seeds": list(u.plan.seeds)} for u in t.units([spec], quick=quick)]
    return config_hash({"task": t.name, "version": t.version, "pairing": t.pairing, "units": units})[:16]
