"""Particle swarm optimisation, the solver of the PID tuning of Sec. IV-A.

:func:`minimize` is a pure, batch-evaluated, inertia-weight PSO shaped like
mujoco's ``python/mujoco/minimize.py``: it returns the best point as a
:class:`PSOResult` with a :class:`Status`, and the trace as a list of frozen
:class:`IterationRecord`. All randomness comes from the ``rng`` passed in.
The tuning itself (closed-loop J as a function of the gains, which runs the
plant) is an experiment, not a controller: :mod:`graspsim.tuning`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from graspsim.errors import ConfigError, require_nonnegative, require_positive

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
            raise ConfigError(name, val,
                              "allowed: an integer >= 1" if name == "n_particles" else "allowed: an integer >= 0")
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
