"""Model-inverse feedforward: u = u_r(t) + m x1r'' + d x2r, i.e. Eq. 1 along the reference.

Without noise this tracks the reference up to the error of holding the force
over each sample period; the force of each period is Eq. 1 at the period's
midpoint t_k + dt/2, which makes that error second order in dt (the held force
then equals the period's mean force to O(dt^2)).
"""

from __future__ import annotations

import numpy as np

from graspsim.controllers import laws
from graspsim.controllers.base import CompiledLaw, Controller, register
from graspsim.tissue import inverse_dynamics


def feedforward_force(reference, t) -> np.ndarray:
    """Eq. 1 along the reference at times ``t`` [s]: u_ff = m x1r'' + d x2r + alpha (exp(beta x1r) - 1), in [N].

    Args:
        reference: a :class:`graspsim.reference.Reference`: its x_r, and the dynamics of its
            ``model`` (a controller's belief), else of its ``tissue``.
        t: times of any shape; the result has that shape.
    """
    p, v, a = reference.evaluate(t)
    model = reference.tissue if reference.model is None else reference.model
    m, d, alpha, beta, _ = model.as_array()
    return inverse_dynamics(p, v, a, m, d, alpha, beta)


def sample_times(n: int, sample_period: float, *, midpoint: bool = True) -> np.ndarray:
    """(n,) times [s] at which the force of sample k is taken: t_k + dt/2 (``midpoint``) or t_k."""
    return (np.arange(n) + (0.5 if midpoint else 0.0)) * sample_period


@register("feedforward")
class Feedforward(Controller):
    """Open-loop inverse dynamics along the reference."""

    has_compiled = True

    def __init__(self, *, midpoint: bool = True) -> None:
        self.midpoint = bool(midpoint)
        self._table = np.zeros((0, 1))

    def reset(self, scenario) -> None:
        t = sample_times(scenario.n_samples, scenario.conventions.sample_period, midpoint=self.midpoint)
        self._table = feedforward_force(scenario.belief_reference, t)[:, None]  # the model along the task's x_r

    def act(self, k, t, y) -> float:
        return laws.table_law(None, None, self._table[k], y[0], y[1])

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(laws.TABLE, np.zeros(1), np.zeros(1), self._table, self._table.shape[0])

    def info(self) -> dict:
        return {"name": self.name, "midpoint": self.midpoint}
