"""The classical fixed-step RK4 of Eq. 3: the analytic plant's integrator and the EKF's model step.

It lives in the physics layer, beside the dynamics it integrates, so that the ODE
backend (:mod:`graspsim.plants.ode`) and the estimators (:mod:`graspsim.controllers.estimation.state_ekf`)
share one definition without a controller importing a backend.
"""

from __future__ import annotations

from numba.extending import register_jitable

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
