"""Particle swarm optimisation and the PID tuning of Sec. IV-A.

Two layers:

* :func:`minimize`: a pure, batch-evaluated, inertia-weight PSO shaped like
  mujoco's ``python/mujoco/minimize.py``: it returns the best point as a
  :class:`PSOResult` with a :class:`Status`, and the trace as a list of frozen
  :class:`IterationRecord`. All randomness comes from the ``rng`` passed in.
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

import enum
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from graspsim.errors import ConfigError, SimulationDiverged, require_nonnegative, require_positive

# -------------------------------------------------------------------------------------------
# The solver
# -------------------------------------------------------------------------------------------


class Status(enum.Enum):
    """Why :func:`minimize` stopped."""

    MAX_ITERATIONS = 0
    """The iteration budget ran out."""
    STAGNATED = 1
    """The best cost improved by less than ``ftol`` (relative) for ``patience`` iterations."""
    NO_FINITE_COST = 2
    """No candidate ever had a finite cost (every one diverged)."""


BOUNDARIES = ("reflect", "clip")


@dataclass(frozen=True)
class PSOOptions:
    """Settings of the inertia-weight PSO (Shi & Eberhart 1998, linearly decreasing inertia)."""

    inertia_start: float = 0.9
    """Inertia weight w at the first iteration (dimensionless)."""
    inertia_end: float = 0.4
    """Inertia weight w at the last iteration; w decreases linearly in between."""
    cognitive: float = 1.5
    """c1: pull towards each particle's own best."""
    social: float = 1.5
    """c2: pull towards the swarm's best."""
    velocity_clamp: float = 0.2
    """|v_i| <= velocity_clamp x (upper_i - lower_i) per iteration."""
    boundary: str = "reflect"
    """``"reflect"``: mirror a particle that leaves the box and reverse that velocity
    component; ``"clip"``: put it on the bound and zero that velocity component."""
    ftol: float = 0.0
    """Relative improvement of the best cost below which an iteration counts as stagnant."""
    patience: int = 0
    """Stop after this many stagnant iterations in a row; 0 never stops early."""

    def __post_init__(self) -> None:
        for name in ("inertia_start", "inertia_end", "cognitive", "social", "ftol"):
            require_nonnegative(f"pso.{name}", getattr(self, name))
        require_positive("pso.velocity_clamp", self.velocity_clamp)
        if self.boundary not in BOUNDARIES:
            raise ConfigError("pso.boundary", self.boundary, "allowed: one of " + ", ".join(BOUNDARIES))
        if isinstance(self.patience, bool) or not isinstance(self.patience, int) or self.patience < 0:
            raise ConfigError("pso.patience", self.patience, "allowed: an integer >= 0")


@dataclass(frozen=True)
class PSOResult:
    """The best point found."""

    x: tuple[float, ...]
    """Best point, (dim,)."""
    f: float
    """Its cost (+inf if no candidate had a finite cost)."""
    n_evaluations: int
    """Candidates evaluated (rows passed to ``cost_batch``)."""
    status: Status


@dataclass(frozen=True)
class IterationRecord:
    """State of the swarm after one iteration (iteration 0 is the initial swarm)."""

    iteration: int
    best_f: float
    """Best cost found so far."""
    best_x: tuple[float, ...]
    """Point of ``best_f``."""
    mean_f: float
    """Mean cost of the finite costs of this iteration's swarm (+inf if none is finite)."""
    n_infinite: int
    """Particles of this iteration whose cost was not finite (diverged)."""
    inertia: float
    """Inertia weight used to move the swarm to this iteration (0 at iteration 0)."""
    n_evaluations: int
    """Evaluations so far."""


def _as_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ConfigError("bounds", bounds, "allowed: a sequence of (lower, upper) pairs, shape (dim, 2)")
    lo, hi = b[:, 0].copy(), b[:, 1].copy()
    if not (np.all(np.isfinite(b)) and np.all(hi > lo)):
        raise ConfigError("bounds", bounds, "allowed: finite pairs with upper > lower")
    return lo, hi


def _safe_costs(f: np.ndarray, n: int) -> np.ndarray:
    f = np.asarray(f, dtype=float).reshape(-1)
    if f.shape[0] != n:
        raise ValueError(f"cost_batch returned {f.shape[0]} costs for {n} candidates")
    return np.where(np.isfinite(f), f, np.inf)  # NaN and -inf count as failures


def minimize(
    cost_batch: Callable[[np.ndarray], np.ndarray],
    bounds: Sequence[Sequence[float]],
    *,
    rng: np.random.Generator,
    n_particles: int = 16,
    iterations: int = 20,
    options: PSOOptions | None = None,
) -> tuple[PSOResult, list[IterationRecord]]:
    """Minimise ``cost_batch`` over the box ``bounds`` with a particle swarm.

    Args:
        cost_batch: costs of a batch of candidates, (n, dim) -> (n,). A non-finite
            cost (a diverged candidate) is treated as +inf.
        bounds: (dim, 2) lower and upper bound of each coordinate.
        rng: the only source of randomness; the same generator state gives the same trace.
        n_particles: swarm size.
        iterations: swarm moves after the initial swarm; evaluations are
            ``n_particles * (iterations + 1)`` unless the run stagnates first.
        options: :class:`PSOOptions`.

    Returns:
        (best, trace): the :class:`PSOResult` and one :class:`IterationRecord` per iteration.
    """
    opt = options or PSOOptions()
    lo, hi = _as_bounds(bounds)
    for name, val in (("n_particles", n_particles), ("iterations", iterations)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < (1 if name == "n_particles" else 0):
            raise ConfigError(name, val, "allowed: an integer >= 1" if name == "n_particles" else "allowed: an integer >= 0")
    span = hi - lo
    vmax = opt.velocity_clamp * span
    dim = lo.shape[0]

    # Initial swarm: uniform positions, uniform velocities within the clamp.
    x = lo + rng.random((n_particles, dim)) * span
    v = (2.0 * rng.random((n_particles, dim)) - 1.0) * vmax
    f = _safe_costs(cost_batch(x.copy()), n_particles)
    n_eval = n_particles
    pbest_x, pbest_f = x.copy(), f.copy()
    g = int(np.argmin(pbest_f))
    gbest_x, gbest_f = pbest_x[g].copy(), float(pbest_f[g])

    def record(it: int, w: float) -> IterationRecord:
        fin = f[np.isfinite(f)]
        return IterationRecord(
            iteration=it,
            best_f=gbest_f,
            best_x=tuple(float(c) for c in gbest_x),
            mean_f=float(np.mean(fin)) if fin.size else float("inf"),
            n_infinite=int(n_particles - fin.size),
            inertia=w,
            n_evaluations=n_eval,
        )

    trace = [record(0, 0.0)]
    status = Status.MAX_ITERATIONS
    stagnant = 0
    for it in range(1, iterations + 1):
        frac = (it - 1) / max(iterations - 1, 1)
        w = opt.inertia_start + (opt.inertia_end - opt.inertia_start) * frac
        r1 = rng.random((n_particles, dim))
        r2 = rng.random((n_particles, dim))
        v = w * v + opt.cognitive * r1 * (pbest_x - x) + opt.social * r2 * (gbest_x - x)
        v = np.clip(v, -vmax, vmax)
        x = x + v
        x, v = _apply_bounds(x, v, lo, hi, opt.boundary)
        f = _safe_costs(cost_batch(x.copy()), n_particles)
        n_eval += n_particles
        better = f < pbest_f
        pbest_x[better], pbest_f[better] = x[better], f[better]
        g = int(np.argmin(pbest_f))
        previous = gbest_f
        if pbest_f[g] < gbest_f:
            gbest_x, gbest_f = pbest_x[g].copy(), float(pbest_f[g])
        trace.append(record(it, float(w)))
        if opt.patience > 0:
            improved = np.isfinite(previous) and (previous - gbest_f) > opt.ftol * abs(previous)
            stagnant = 0 if (improved or not np.isfinite(previous)) else stagnant + 1
            if stagnant >= opt.patience:
                status = Status.STAGNATED
                break
    if not np.isfinite(gbest_f):
        status = Status.NO_FINITE_COST
    best = PSOResult(tuple(float(c) for c in gbest_x), gbest_f, n_eval, status)
    return best, trace


def _apply_bounds(x, v, lo, hi, mode):
    if mode == "reflect":
        above, below = x > hi, x < lo
        x = np.where(above, 2.0 * hi - x, x)
        x = np.where(below, 2.0 * lo - x, x)
        v = np.where(above | below, -v, v)
        # a step longer than the box (impossible with velocity_clamp <= 1) would still be clipped
        x = np.clip(x, lo, hi)
    else:
        out = (x > hi) | (x < lo)
        x = np.clip(x, lo, hi)
        v = np.where(out, 0.0, v)
    return x, v


# -------------------------------------------------------------------------------------------
# PID tuning
# -------------------------------------------------------------------------------------------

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
    """Best :class:`controllers.pid.PIDGains`."""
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
        from graspsim.controllers.pid import PID, PIDGains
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
        pid_options: :class:`controllers.pid.PIDOptions` of the tuned controller.
        workers: threads evaluating each swarm generation (the batch) in parallel.
    """
    t0 = time.perf_counter()
    noise_seed, rng = _tuning_seeds(seed)
    sc = _tuning_scenario(scenario, noise, noise_seed, sample_period)
    cost = PIDCost(sc, backend=backend, pid_options=pid_options, workers=workers)
    best, trace = minimize(cost, bounds, rng=rng, n_particles=n_particles, iterations=iterations, options=options)
    from graspsim.controllers.pid import PIDGains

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
    from graspsim.controllers.pid import PIDGains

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
) -> dict:
    """PSO and grid search on the same cost and noise: both optima, J, evaluations, seconds.

    ``relative_gain_difference`` is |g_pso - g_grid| / |g_grid| per gain, and
    ``grid_spacing`` the grid step per gain, to judge "almost equivalent" (Sec. IV-A):
    gains that differ by less than one grid step are as close as the grid can tell.
    """
    common = dict(bounds=bounds, seed=seed, backend=backend, noise=noise, sample_period=sample_period,
                  workers=workers)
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
