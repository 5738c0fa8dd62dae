"""Verification oracles: independent solutions that the tests hold the controllers against.

Not a controller: nothing in the package's runs calls these. They solve the paper's optimal
open-loop problem (Sec. IV-C) another way than the direct collocation of
:mod:`graspsim.controllers.optimal.transcription`:

* :func:`pontryagin_residual`: the costates recovered from the NLP multipliers
  satisfy Eq. 23, u - u_r = -lambda2 / (2 rho m), at every collocation point;
* :func:`solve_pontryagin_bvp`: the indirect method, Eq. 19-22 with u eliminated
  by Eq. 23, solved as a two-point BVP by ``scipy.integrate.solve_bvp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspsim.controllers.optimal.transcription import CollocationSolution
from graspsim.cost import stage_cost
from graspsim.errors import SolverError
from graspsim.tissues.exponential import acceleration, tissue_stiffness


def pontryagin_residual(sol: CollocationSolution, scenario) -> dict[str, float]:
    """How well the collocation solution meets Eq. 23, 2 rho (u - u_r) + lambda2 / m = 0.

    With u* = u_r - lambda2 / (2 rho m) at the collocation points t_kj, the NLP's own
    stationarity in its control values is Eq. 23 at every point (``control="collocation"``)
    or its quadrature-weighted mean over each interval (``"hold"``: one value per interval).
    Returns, in [N]: ``discrete`` = that condition's largest violation, max_kj |u - u*| or
    max_k |sum_j B_j (u - u*)(t_kj)|; ``pointwise`` = max_kj |u - u*| (for ``"hold"`` it holds
    only up to the variation of u* - u_ff within one interval); ``scale`` = max |u - u_r|.
    """
    m = scenario.belief.mass
    rho = scenario.task_weights.rho(scenario.belief)
    u_star = sol.u_ref_colloc - sol.costate[:, :, 1] / (2.0 * rho * m)  # Eq. 23 solved for u
    err = sol.u - u_star  # (K, d)
    pointwise = float(np.max(np.abs(err)))
    if sol.control_kind == "hold":
        discrete = float(np.max(np.abs((err * sol.weights[None, :]).sum(axis=1))))
    else:
        discrete = pointwise
    return {
        "discrete": discrete,
        "pointwise": pointwise,
        "scale": float(np.max(np.abs(sol.u - sol.u_ref_colloc))),
    }


@dataclass(frozen=True)
class BVPSolution:
    """Indirect solution of Eq. 19-23 on a mesh: t (n,), x (n, 2), costate (n, 2), u (n,)."""

    t: np.ndarray
    x: np.ndarray
    costate: np.ndarray
    u: np.ndarray
    objective: float
    status: int
    message: str
    sol: object

    def __call__(self, t):
        """(x (n, 2), costate (n, 2), u (n,)) at times ``t`` [s] by the BVP's C1 interpolant."""
        t = np.asarray(t, float)
        return _unpack(self.sol.sol(t), self._scales, self._u_of, t)


def solve_pontryagin_bvp(
    scenario, *, nodes: int = 4001, tol: float = 1e-6, max_nodes: int = 200000
) -> BVPSolution:
    """Pontryagin's two-point BVP of Sec. IV-C by ``scipy.integrate.solve_bvp``.

    Unknowns (x1, x2, lambda1, lambda2) with u eliminated by Eq. 23,
    u = u_r - lambda2 / (2 rho m); Eq. 19-22 with x(0) = x(t_f) = 0 (Eq. 18).
    Scaled for the solver: x by (max_position, max_velocity), and the costates as
    p = lambda / (2 rho m) (so p2 is the force correction in [N]).

    Raises:
        SolverError: solve_bvp did not converge (its status and message).
    """
    from scipy.integrate import solve_bvp

    tis, w = scenario.belief, scenario.task_weights  # the problem the controller solves
    m, dmp, a, b, _ = tis.as_array()
    q1, q2, rho = w.position, w.velocity, w.rho(tis)
    ref = scenario.belief_reference
    sx, sv = tis.max_position, tis.max_velocity
    tf = scenario.reference_spec.t_final

    def rhs(t, Y):
        x1, x2, p1, p2 = Y[0] * sx, Y[1] * sv, Y[2], Y[3]
        x1r, x2r, _ = ref.evaluate(t)
        u = ref.steady_input(t) - p2  # Eq. 23
        dx1 = x2  # Eq. 19
        dx2 = acceleration(x1, x2, u, m, dmp, a, b)  # Eq. 20
        # Eq. 21-22 divided by 2 rho m: lambda = 2 rho m p
        dp1 = -q1 * (x1 - x1r) / (rho * m) + tissue_stiffness(x1, a, b) / m * p2
        dp2 = -q2 * (x2 - x2r) / (rho * m) - p1 + dmp / m * p2
        return np.vstack([dx1 / sx, dx2 / sv, dp1, dp2])

    def bc(Ya, Yb):
        return np.array([Ya[0], Ya[1], Yb[0], Yb[1]])  # Eq. 18

    t = np.linspace(0.0, tf, nodes)
    x1r, x2r, _ = ref.evaluate(t)
    Y0 = np.vstack([x1r / sx, x2r / sv, np.zeros_like(t), np.zeros_like(t)])
    res = solve_bvp(rhs, bc, t, Y0, tol=tol, max_nodes=max_nodes)
    if res.status != 0:
        raise SolverError("solve_bvp", str(res.status), res.message)
    scales = (sx, sv, 2.0 * rho * m)

    def u_of(tt, p2):
        return ref.steady_input(tt) - p2

    x, lam, u = _unpack(res.sol(res.x), scales, u_of, res.x)
    # J by the trapezoid rule on a 0.5 ms grid of the interpolant (0.01 % on the paper problem)
    tt = np.linspace(0.0, tf, int(round(2000 * tf)) + 1)
    xx, _, uu = _unpack(res.sol(tt), scales, u_of, tt)
    x1r, x2r, _ = ref.evaluate(tt)
    integrand = stage_cost(xx[:, 0] - x1r, xx[:, 1] - x2r, uu - ref.steady_input(tt), q1, q2, rho)
    J = float(np.trapezoid(integrand, tt))
    out = BVPSolution(res.x, x, lam, u, J, int(res.status), res.message, res)
    object.__setattr__(out, "_scales", scales)
    object.__setattr__(out, "_u_of", u_of)
    return out


def _unpack(Y, scales, u_of, t=None):
    sx, sv, sl = scales
    x = np.stack([Y[0] * sx, Y[1] * sv], axis=1)
    lam = np.stack([Y[2] * sl, Y[3] * sl], axis=1)
    return x, lam, u_of(t, Y[3]) if t is not None else None
