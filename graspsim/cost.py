"""The quadratic tracking cost J of Eq. 4 and its three parts.

J = int_{t0}^{tf} q1 (x1 - x1r)^2 + q2 (x2 - x2r)^2 + rho (u - u_r)^2 dt, with
Q = diag(q1, q2) = I and rho from Eq. 25. The integral is taken consistently
with the simulation: the control is held over each sample period, so J is the
sum over samples of the integrand at the sample instant times the period (the
rectangle rule of a zero-order-hold discretisation). The same
:func:`stage_cost` serves numpy arrays and CasADi symbols.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.params import CostWeights, TissueParams


@register_jitable
def stage_cost(e1, e2, du, q1, q2, rho):
    """Integrand of Eq. 4: q1 e1^2 + q2 e2^2 + rho du^2 (numpy or CasADi values; compiled code
    may call it too: the Gymnasium environment's reward)."""
    return q1 * e1**2 + q2 * e2**2 + rho * du**2


@dataclass(frozen=True)
class Cost:
    """J of Eq. 4 and its parts; ``total = position + velocity + control``."""

    total: float
    """J, dimensionless (weights carry the units)."""
    position: float
    """int q1 (x1 - x1r)^2 dt."""
    velocity: float
    """int q2 (x2 - x2r)^2 dt."""
    control: float
    """int rho (u - u_r)^2 dt."""

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def quadratic_cost(
    position_error: np.ndarray,
    velocity_error: np.ndarray,
    control_error: np.ndarray,
    *,
    sample_period: float,
    weights: CostWeights,
    tissue: TissueParams,
) -> Cost:
    """Eq. 4 by the rectangle rule at ``sample_period`` [s] over samples of shape (N,).

    Args:
        position_error: x1 - x1r (or measured y - x1r) in [m] at each sample.
        velocity_error: x2 - x2r in [m/s] at each sample.
        control_error: u - u_r in [N] over each sample period.
    """
    q1, q2, rho = weights.position, weights.velocity, weights.rho(tissue)
    e1 = np.asarray(position_error, dtype=float)
    e2 = np.asarray(velocity_error, dtype=float)
    du = np.asarray(control_error, dtype=float)
    # einsum's own loop, not BLAS: no thread pool contending with parallel runs
    pos = float(q1 * np.einsum("i,i->", e1, e1) * sample_period)
    vel = float(q2 * np.einsum("i,i->", e2, e2) * sample_period)
    ctl = float(rho * np.einsum("i,i->", du, du) * sample_period)
    return Cost(total=pos + vel + ctl, position=pos, velocity=vel, control=ctl)


def running_cost(
    position_error: np.ndarray,
    velocity_error: np.ndarray,
    control_error: np.ndarray,
    *,
    sample_period: float,
    weights: CostWeights,
    tissue: TissueParams,
) -> dict[str, np.ndarray]:
    """J of Eq. 4 accumulated up to each sample time: ``{"total", "position", "velocity", "control"}``.

    The same rectangle rule as :func:`quadratic_cost` (arguments alike, (N,)); each array is
    (N+1,): the value at t_k = k dt, 0 at t_0, the last one equal to :func:`quadratic_cost`
    to round-off (the sums are taken in another order).
    """
    q1, q2, rho = weights.position, weights.velocity, weights.rho(tissue)
    e1 = np.asarray(position_error, dtype=float)
    e2 = np.asarray(velocity_error, dtype=float)
    du = np.asarray(control_error, dtype=float)
    zero = np.zeros_like(e1)
    parts = {
        "position": stage_cost(e1, zero, zero, q1, 0.0, 0.0),
        "velocity": stage_cost(zero, e2, zero, 0.0, q2, 0.0),
        "control": stage_cost(zero, zero, du, 0.0, 0.0, rho),
    }
    out = {k: np.concatenate([[0.0], np.cumsum(v * sample_period)]) for k, v in parts.items()}
    out["total"] = out["position"] + out["velocity"] + out["control"]
    return out
