"""The analytic plant: Eq. 1-3 integrated by the classical fixed-step RK4."""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from graspsim.plants.base import PlantBackend
from graspsim.tissue import acceleration


@register_jitable(inline="always")
def rk4_step(x1, x2, u, h, m, d, alpha, beta):
    """One classical Runge-Kutta step of length ``h`` [s] of Eq. 3 under a held force ``u`` [N]."""
    k1x = x2
    k1v = acceleration(x1, x2, u, m, d, alpha, beta)
    k2x = x2 + 0.5 * h * k1v
    k2v = acceleration(x1 + 0.5 * h * k1x, k2x, u, m, d, alpha, beta)
    k3x = x2 + 0.5 * h * k2v
    k3v = acceleration(x1 + 0.5 * h * k2x, k3x, u, m, d, alpha, beta)
    k4x = x2 + h * k3v
    k4v = acceleration(x1 + h * k3x, k4x, u, m, d, alpha, beta)
    x1n = x1 + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    x2n = x2 + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return x1n, x2n


@register_jitable(inline="always")
def ode_sample_step(plant, force, x):
    """Advance ``x`` (2,) in place over one sample period; return the applied force.

    ``plant = (params, h, substeps)`` with params = (m, d, alpha, beta, peak_force).
    """
    params, h, n = plant
    umax = params[4]
    ua = min(max(force, -umax), umax)
    x1, x2 = x[0], x[1]
    for _ in range(n):
        x1, x2 = rk4_step(x1, x2, ua, h, params[0], params[1], params[2], params[3])
    x[0] = x1
    x[1] = x2
    return ua


class OdePlant(PlantBackend):
    """Fixed-step RK4 of the analytic model, with the +-peak force limit of the actuator."""

    name = "ode"

    def __init__(self, scenario) -> None:
        conv = scenario.conventions
        self._plant = (np.array(scenario.tissue.as_array()), float(conv.step), int(conv.substeps))
        self._x = np.zeros(2)

    def reset(self, x0=(0.0, 0.0)) -> None:
        self._x = np.array(x0, dtype=float)

    def step(self, force: float) -> float:
        return ode_sample_step(self._plant, float(force), self._x)

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    def fast_segment(self):
        from graspsim.fastloop import ode_segment

        return ode_segment, self._plant, self._x
