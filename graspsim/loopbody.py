"""One sample of the closed loop, written once: the measurement and the divergence checks.

At every sample k the loop measures y_k = h(x_k) + output noise (Eq. 2-3: the position,
and the velocity when the convention measures it), asks the law for u_k, checks that u_k
is finite, applies it for one period, and checks that the new state is finite and within
the runaway position. The three loops that do this share these functions:

* the plain loop of :mod:`graspsim.runner` (Python calls them as ordinary functions);
* the compiled loop of :mod:`graspsim.fastloop` (numba inlines them, ``register_jitable``);
* the dm_control task of :mod:`graspsim.plants.env` (its observation is :func:`measure`;
  its reward is the stage cost of :func:`graspsim.cost.stage_cost`).

The plain and the compiled loop call the same functions, term for term
(``tests/test_runner.py``: compiled = plain; ``tests/test_env.py``: the task = the runner).
This module sits beside the physics (it imports nothing of the loops), so a plant may use it.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

OK = -1
"""Status of a loop (or a segment of it) that ran to its end; otherwise the sample index where it stopped."""


@register_jitable(inline="always")
def measure(x1, x2, position_noise, velocity_noise, measure_velocity):
    """The output y = (x1 + position noise, x2 + velocity noise) of Eq. 2-3, [m] and [m/s].

    With ``measure_velocity`` false (the ``position`` convention) the velocity is NaN: the
    controller must estimate it.
    """
    y1 = x1 + position_noise
    y2 = x2 + velocity_noise if measure_velocity else np.nan
    return y1, y2


@register_jitable(inline="always")
def command_diverged(u):
    """Whether the commanded force u [N] left the finite range (NaN or inf)."""
    return not np.isfinite(u)


@register_jitable(inline="always")
def state_diverged(x, runaway):
    """Whether the state x = (x1, x2, z_1..z_n) is not finite or |x1| exceeds ``runaway`` [m]."""
    finite = True
    for j in range(x.shape[0]):
        finite = finite and np.isfinite(x[j])
    return not finite or abs(x[0]) > runaway


def divergence_reason(u: float, runaway: float) -> str:
    """Why a loop stopped, given the last command: the text of :class:`graspsim.errors.SimulationDiverged`."""
    if command_diverged(u):
        return f"the controller commanded a non-finite force ({u})"
    return f"the state left the finite range |x1| <= {runaway:g} m"
