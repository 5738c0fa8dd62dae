"""The classical fixed-step RK4 of Eq. 3: the analytic plant's integrator and the EKFs' model step.

It lives in the physics layer, beside the dynamics it integrates, so that the ODE
backend (:mod:`graspsim.plants.ode`) and the estimators (:mod:`graspsim.controllers.estimation.state_ekf`)
share one definition without a controller importing a backend. The step is the one RK4 of
every plant (:func:`graspsim.tissues.dynamics.scalar_rk4`) on the exponential law of Eq. 1.
"""

from __future__ import annotations

from numba.extending import register_jitable

from graspsim.tissues import exponential
from graspsim.tissues.dynamics import scalar_rk4

_EXPONENTIAL_STEP = scalar_rk4(exponential.force, exponential.internal_rate, 0, returning=True)


@register_jitable(inline="always")
def rk4_step(x1, x2, u, h, m, d, alpha, beta):
    """One classical Runge-Kutta step of length ``h`` [s] of Eq. 3 under a held force ``u`` [N]:
    the new (x1 [m], x2 [m/s])."""
    return _EXPONENTIAL_STEP(x1, x2, u, h, m, d, (alpha, beta))
