"""The analytic plant: Eq. 1-3 integrated by the classical fixed-step RK4."""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from graspsim.plants.base import PlantBackend
from graspsim.integrator import rk4_step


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

    def compiled_step(self):
        return "ode", self._plant, self._x
