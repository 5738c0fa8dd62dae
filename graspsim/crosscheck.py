"""Cross-check of the two backends: the same closed loop on the analytic ODE and on MuJoCo.

Both integrate Eq. 1 with the classical RK4 at the same step, the force held
over each step, the tissue force evaluated at every stage (MuJoCo: in the
passive callback), so they should agree to round-off: the paper-length run
takes 200,000 steps, each adding a few ulps of error to a position of order
5e-2 m, so differences of order 1e-15 m per step, 1e-12 m or less over the
run, are round-off; the acceptance bounds are 1e-9 m and 1e-8 m/s. The same holds for every
tissue model of :mod:`graspsim.tissues` (``--tissue``): MuJoCo integrates its internal
states with the jaw (:mod:`graspsim.plants.mujoco`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspsim.controllers import make
from graspsim.presets import Scenario
from graspsim.runner import run

POSITION_TOLERANCE = 1e-9
"""Acceptance bound on max |x1_ode - x1_mujoco| over a run, in [m]."""
VELOCITY_TOLERANCE = 1e-8
"""Acceptance bound on max |x2_ode - x2_mujoco| over a run, in [m/s]."""


@dataclass(frozen=True)
class Agreement:
    """Largest deviation between the backends over one run, per signal."""

    controller: str
    position: float
    """max |x1| deviation in [m]."""
    velocity: float
    """max |x2| deviation in [m/s]."""
    applied_force: float
    """max |u_applied| deviation in [N]."""
    cost_rel: float
    """|J_ode - J_mujoco| / J_ode."""
    internal: float = 0.0
    """max |z| deviation of the tissue's internal states (0 without any), in the model's unit
    ([N] for QLV)."""

    @property
    def ok(self) -> bool:
        return self.position <= POSITION_TOLERANCE and self.velocity <= VELOCITY_TOLERANCE


def compare(controller: str, scenario: Scenario, *, plant_options=None, options=None) -> Agreement:
    """Run ``controller`` on both backends with the same noise and compare the trajectories."""
    a = run(make(controller, **(options or {})), scenario, backend="ode")
    b = run(make(controller, **(options or {})), scenario, backend="mujoco", plant_options=plant_options)
    return Agreement(
        controller=controller,
        position=float(np.max(np.abs(a.x[:, 0] - b.x[:, 0]))),
        velocity=float(np.max(np.abs(a.x[:, 1] - b.x[:, 1]))),
        applied_force=float(np.max(np.abs(a.u_applied - b.u_applied))),
        cost_rel=float(abs(a.cost.total - b.cost.total) / abs(a.cost.total)),
        internal=float(np.max(np.abs(a.x[:, 2:] - b.x[:, 2:]))) if a.x.shape[1] > 2 else 0.0,
    )
