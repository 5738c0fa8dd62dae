"""PID tuning of Sec. IV-A: the closed loop's J as a function of the gains, minimised by a swarm.

The swarm itself is a pure solver (:func:`graspsim.tuning.pso.minimize`); this
module runs the closed loops it evaluates, so it lives above the controllers, beside the
runner it calls.

* :func:`tune_pid` and :func:`grid_search_pid`: J of Eq. 4 of the closed loop
  (PID on the plant, compiled, ODE backend) as a function of (Kp, Ki, Kd),
  minimised by the swarm or by an exhaustive grid; :func:`compare_pso_grid`
  runs both on the same noise (the paper's claim: "almost equivalent tuning
  parameter values").

Tuning noise. The paper tunes "in the presence of a small amount of input and
output noise"; the default here is 1 % input and 1 % output noise, one
realisation drawn from the tuning seed and used for every candidate (common
random numbers: J differs between candidates because of the gains only, so the
search is deterministic and its comparisons are not blurred by noise).

Tuning period. ``sample_period`` may shorten the simulation (e.g. 1e-3 s, 10x
fewer samples); the default (None) tunes on the scenario as given (0.1 ms, 20 s:
about 0.07 s per candidate, so the default budgets below run in about 25 s (PSO)
and 35 s (grid) on one core). A coarser period changes J (the noise is held
over longer periods), so gains tuned at 1 ms are for exploration only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from graspsim.errors import ConfigError, SimulationDiverged
from graspsim.tuning.pso import IterationRecord, PSOOptions, _as_bounds, minimize

DEFAULT_BOUNDS: tuple[tuple[float, float], ...] = ((100.0, 2000.0), (0.0, 8000.0), (0.0, 30.0))
"""Search box of (Kp [N/m], Ki [N/(m s)], Kd [N s/m]); a limited domain around the paper's
(720, 3100, 8), as the paper compares PSO and grid "over a limited search domain"."""

DEFAULT_NOISE: tuple[float, float] = (1.0, 1.0)
"""(input %, output %) during tuning: "a small amount of input and output noise" (Sec. IV-A)."""

DIVERGED_COST = float("inf")
"""J of a candidate whose closed loop diverged."""


@dataclass(frozen=True)
class TuningResult:
    """Best PID gains found by one tuning method."""

    method: str
    """``"pso"`` or ``"grid"``."""
    gains: Any
    """Best :class:`graspsim.controllers.feedback.pid.PIDGains`."""
    cost: float
    """Its J (Eq. 4) on the tuning scenario (with the tuning noise)."""
    n_evaluations: int
    """Closed-loop simulations run."""
    seconds: float
    """Wall time of the search."""
    n_diverged: int
    """Candidates whose closed loop diverged (cost +inf)."""
    status: str
    """Solver status (``"GRID"`` for the grid)."""
    trace: tuple[IterationRecord, ...] = ()
    """PSO trace (empty for the grid)."""
    config: dict = field(default_factory=dict)
    """The resolved tuning settings (bounds, noise, seed, period, budget)."""

    def summary(self) -> dict:
        """JSON-serialisable digest (no trace)."""
        return {
            "method": self.method,
            "kp": self.gains.kp,
            "ki": self.gains.ki,
            "kd": self.gains.kd,
            "J": self.cost,
            "n_evaluations": self.n_evaluations,
            "n_diverged": self.n_diverged,
            "seconds": self.seconds,
            "status": self.status,
            "config": self.config,
        }


def _tuning_seeds(seed: int) -> tuple[int, np.random.Generator]:
    """(noise seed, swarm generator), independent children of SeedSequence(seed)."""
    from graspsim.noise import validate_seed

    noise_ss, swarm_ss = np.random.SeedSequence(validate_seed(seed)).spawn(2)
    return int(noise_ss.generate_state(1)[0]), np.random.default_rng(swarm_ss)


def _tuning_scenario(scenario, noise, noise_seed, sample_period):
    sc = scenario.with_noise(float(noise[0]), float(noise[1]), seed=noise_seed)
    if sample_period is not None:
        # the physics step becomes the new period (a finer step might not divide it)
        conv = replace(sc.conventions, sample_period=float(sample_period), physics_step=None)
        sc = replace(sc, conventions=conv)
    return sc


class PIDCost:
    """J of Eq. 4 of the PID closed loop as a batch function of (Kp, Ki, Kd) rows.

    One noise realisation (drawn once) serves every candidate. A candidate whose
    run raises :class:`SimulationDiverged` costs :data:`DIVERGED_COST`.
    """

    def __init__(self, scenario, *, backend: str = "ode", pid_options=None, workers: int = 1) -> None:
        from graspsim.noise import draw_noise

        self.workers = int(workers)
        self.scenario = scenario
        self.backend = backend
        self.pid_options = pid_options
        self.noise = draw_noise(scenario.noise, scenario.n_samples, seed=scenario.seed, tissue=scenario.tissue)
        self.n_evaluations = 0
        self.n_diverged = 0

    def _run(self, kp: float, ki: float, kd: float) -> float:
        from graspsim.controllers.feedback.pid import PID, PIDGains
        from graspsim.runner import run

        ctrl = PID(gains=PIDGains(float(kp), float(ki), float(kd)), options=self.pid_options)
        try:
            r = run(ctrl, self.scenario, backend=self.backend, fast=True, noise=self.noise)
        except SimulationDiverged:
            return DIVERGED_COST
        j = r.cost.total
        return float(j) if np.isfinite(j) else DIVERGED_COST

    def one(self, kp: float, ki: float, kd: float) -> float:
        return float(self(np.array([[kp, ki, kd]]))[0])

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        """Costs of a (n, 3) batch; with ``workers`` > 1 on a thread pool (the compiled loop frees the GIL)."""
        batch = np.atleast_2d(np.asarray(batch, dtype=float))
        if self.workers > 1 and len(batch) > 1:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(max_workers=self.workers) as pool:
                f = np.array(list(pool.map(lambda row: self._run(*row), batch)))
        else:
            f = np.array([self._run(*row) for row in batch])
        self.n_evaluations += len(batch)
        self.n_diverged += int(np.sum(f == DIVERGED_COST))
        return f


def tune_pid(
    scenario,
    *,
    bounds: Sequence[Sequence[float]] = DEFAULT_BOUNDS,
    seed: int = 0,
    n_particles: int = 16,
    iterations: int = 20,
    backend: str = "ode",
    noise: tuple[float, float] = DEFAULT_NOISE,
    sample_period: float | None = None,
    options: PSOOptions | None = None,
    pid_options=None,
    workers: int = 1,
) -> TuningResult:
    """Tune (Kp, Ki, Kd) by PSO on J of the noisy closed loop (Sec. IV-A).

    Args:
        scenario: the scenario to tune on; its own noise is replaced by ``noise``.
        bounds: (3, 2) box of (Kp, Ki, Kd).
        seed: gives both the noise realisation and the swarm's generator.
        n_particles, iterations: swarm budget; n_particles x (iterations + 1) runs.
        backend: plant backend of the runs.
        noise: (input %, output %) during tuning.
        sample_period: run the tuning at this period [s] instead of the scenario's (faster).
        options: :class:`PSOOptions`.
        pid_options: :class:`graspsim.controllers.feedback.pid.PIDOptions` of the tuned controller.
        workers: threads evaluating each swarm generation (the batch) in parallel.
    """
    t0 = time.perf_counter()
    noise_seed, rng = _tuning_seeds(seed)
    sc = _tuning_scenario(scenario, noise, noise_seed, sample_period)
    cost = PIDCost(sc, backend=backend, pid_options=pid_options, workers=workers)
    best, trace = minimize(cost, bounds, rng=rng, n_particles=n_particles, iterations=iterations, options=options)
    from graspsim.controllers.feedback.pid import PIDGains

    return TuningResult(
        method="pso",
        gains=PIDGains(*best.x),
        cost=best.f,
        n_evaluations=best.n_evaluations,
        seconds=time.perf_counter() - t0,
        n_diverged=cost.n_diverged,
        status=best.status.name,
        trace=tuple(trace),
        config=_config(bounds, noise, seed, noise_seed, sc, backend,
                       n_particles=n_particles, iterations=iterations),
    )


def grid_search_pid(
    scenario,
    *,
    bounds: Sequence[Sequence[float]] = DEFAULT_BOUNDS,
    points_per_axis: int | Sequence[int] = 8,
    seed: int = 0,
    backend: str = "ode",
    noise: tuple[float, float] = DEFAULT_NOISE,
    sample_period: float | None = None,
    pid_options=None,
    workers: int = 1,
) -> TuningResult:
    """Exhaustive search of (Kp, Ki, Kd) on an evenly spaced grid, end points included.

    Same cost as :func:`tune_pid` (same ``seed`` gives the same noise realisation).
    """
    t0 = time.perf_counter()
    lo, hi = _as_bounds(bounds)
    ppa = [points_per_axis] * lo.shape[0] if np.ndim(points_per_axis) == 0 else list(points_per_axis)
    if len(ppa) != lo.shape[0] or any(isinstance(p, bool) or int(p) != p or p < 2 for p in ppa):
        raise ConfigError("points_per_axis", points_per_axis, "allowed: an integer >= 2 (or one per axis)")
    axes = [np.linspace(a, b, int(p)) for a, b, p in zip(lo, hi, ppa)]
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    noise_seed, _ = _tuning_seeds(seed)
    sc = _tuning_scenario(scenario, noise, noise_seed, sample_period)
    cost = PIDCost(sc, backend=backend, pid_options=pid_options, workers=workers)
    f = cost(grid)
    i = int(np.argmin(f))
    from graspsim.controllers.feedback.pid import PIDGains

    return TuningResult(
        method="grid",
        gains=PIDGains(*(float(c) for c in grid[i])),
        cost=float(f[i]),
        n_evaluations=int(grid.shape[0]),
        seconds=time.perf_counter() - t0,
        n_diverged=cost.n_diverged,
        status="GRID",
        config=_config(bounds, noise, seed, noise_seed, sc, backend, points_per_axis=[int(p) for p in ppa]),
    )


def _config(bounds, noise, seed, noise_seed, sc, backend, **budget) -> dict:
    return {
        "bounds": [[float(a), float(b)] for a, b in np.asarray(bounds, dtype=float)],
        "noise": {"input_pct": float(noise[0]), "output_pct": float(noise[1]), "seed": noise_seed},
        "seed": int(seed),
        "sample_period": sc.conventions.sample_period,
        "t_final": sc.reference_spec.t_final,
        "backend": backend,
        **budget,
    }


def compare_pso_grid(
    scenario,
    *,
    bounds: Sequence[Sequence[float]] = DEFAULT_BOUNDS,
    seed: int = 0,
    n_particles: int = 16,
    iterations: int = 20,
    points_per_axis: int | Sequence[int] = 8,
    backend: str = "ode",
    noise: tuple[float, float] = DEFAULT_NOISE,
    sample_period: float | None = None,
    workers: int = 1,
    pid_options=None,
) -> dict:
    """PSO and grid search on the same cost and noise: both optima, J, evaluations, seconds.

    ``pid_options``: :class:`graspsim.controllers.feedback.pid.PIDOptions` of the tuned controller (both searches).

    ``relative_gain_difference`` is |g_pso - g_grid| / |g_grid| per gain, and
    ``grid_spacing`` the grid step per gain, to judge "almost equivalent" (Sec. IV-A):
    gains that differ by less than one grid step are as close as the grid can tell.
    """
    common = dict(bounds=bounds, seed=seed, backend=backend, noise=noise, sample_period=sample_period,
                  workers=workers, pid_options=pid_options)
    pso = tune_pid(scenario, n_particles=n_particles, iterations=iterations, **common)
    grid = grid_search_pid(scenario, points_per_axis=points_per_axis, **common)
    lo, hi = _as_bounds(bounds)
    ppa = np.broadcast_to(np.asarray(points_per_axis), lo.shape)
    gp, gg = pso.gains.as_array(), grid.gains.as_array()
    return {
        "pso": pso.summary(),
        "grid": grid.summary(),
        "relative_gain_difference": (np.abs(gp - gg) / np.maximum(np.abs(gg), 1e-12)).tolist(),
        "grid_spacing": ((hi - lo) / (ppa - 1)).tolist(),
        "J_ratio_pso_over_grid": pso.cost / grid.cost,
        "evaluation_ratio_grid_over_pso": grid.n_evaluations / pso.n_evaluations,
    }
