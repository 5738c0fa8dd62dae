"""The MPC problem of Sec. IV-D posed in do-mpc (optional extra ``[compare]``), for ``graspsim bench``.

An independent second implementation of the same discretised problem, to compare solve times
and optimal costs with :class:`graspsim.controllers.optimal.transcription.CollocationProblem`:

* the same horizon (``K`` intervals of ``h``), the same held force per interval and the same
  collocation (Radau, degree d, one finite element per interval: do-mpc's
  ``collocation_ni = 1``);
* the same objective. do-mpc sums a stage cost at the mesh points; ours integrates Eq. 4 with
  the collocation quadrature. So the integrand (:func:`graspsim.cost.stage_cost`, divided by
  rho as our NLP's objective is) is a third state c' = L / rho, collocated like the others:
  Radau collocation of a pure quadrature gives c(t_{k+1}) - c(t_k) = h sum_j B_j L(t_kj),
  our quadrature; the objective is do-mpc's terminal term c(t0 + t_p), free end;
* the same reference values at the same collocation times. do-mpc passes time-varying
  parameters once per interval, so each interval's parameters are its start time t_k and the
  reference at its d collocation points (``CollocationProblem.reference_samples``); a fourth
  state, the time tau' = 1, and the Lagrange polynomial through the collocation points in
  theta = (tau - t_k) / h give the model those very values at the collocation points.

The dynamics are :func:`graspsim.tissues.exponential.casadi_dynamics` (Eq. 3). IPOPT solves do-mpc's NLP to
``tol`` on its scaled problem (states scaled by the maximum position and velocity, the cost
state by 100 N^2 s, the time by h).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from graspsim.controllers.optimal.transcription import CollocationProblem
from graspsim.cost import stage_cost
from graspsim.tissues.exponential import casadi_dynamics


def available() -> bool:
    """True if do-mpc is installed (``pip install graspsim[compare]``)."""
    import importlib.util

    return importlib.util.find_spec("do_mpc") is not None


class DoMPCProblem:
    """do-mpc's MPC on the problem of a :class:`CollocationProblem` (free end, no terminal weight, no bounds)."""

    def __init__(self, problem: CollocationProblem, reference, *, tol: float = 1e-12) -> None:
        import warnings

        with warnings.catch_warnings():  # do-mpc announces the features it was installed without
            warnings.simplefilter("ignore")
            import do_mpc

        self.problem = problem
        self.reference = reference
        K, d, h = problem.K, problem.d, problem.h
        tissue, weights = problem.tissue, problem.weights
        rho = weights.rho(tissue)
        model = do_mpc.model.Model("continuous")
        x1 = model.set_variable("_x", "x1")
        x2 = model.set_variable("_x", "x2")
        model.set_variable("_x", "c")
        tau = model.set_variable("_x", "tau")
        u = model.set_variable("_u", "u")
        tk = model.set_variable("_tvp", "tk")
        r = model.set_variable("_tvp", "r", shape=(3 * d, 1))  # (x1r, x2r, ur) per point, point-major
        theta = (tau - tk) / h
        pts = problem.tau[1:]
        basis = []
        for j in range(d):
            lj = 1
            for m in range(d):
                if m != j:
                    lj = lj * (theta - pts[m]) / (pts[j] - pts[m])
            basis.append(lj)
        ref = [sum(basis[j] * r[3 * j + i] for j in range(d)) for i in range(3)]
        xdot = casadi_dynamics(tissue)(ca.vertcat(x1, x2), u)
        model.set_rhs("x1", xdot[0])
        model.set_rhs("x2", xdot[1])
        L = stage_cost(x1 - ref[0], x2 - ref[1], u - ref[2], weights.position, weights.velocity, rho)
        model.set_rhs("c", L / rho)
        model.set_rhs("tau", ca.DM(1.0))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = K
        mpc.settings.t_step = h
        mpc.settings.n_robust = 0
        mpc.settings.state_discretization = "collocation"
        mpc.settings.collocation_type = "radau"
        mpc.settings.collocation_deg = d
        mpc.settings.collocation_ni = 1
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0,
                                    "ipopt.tol": tol, "ipopt.max_iter": 500}
        mpc.scaling["_x", "x1"] = tissue.max_position
        mpc.scaling["_x", "x2"] = tissue.max_velocity
        # c of order 1-100 N^2 s over a 1-s horizon; tau in intervals: the reference is a quadratic in
        # (tau - t_k) / h, so unscaled its curvature (1/h^2) makes IPOPT's steps blow up the exponential
        mpc.scaling["_x", "c"] = 100.0
        mpc.scaling["_x", "tau"] = h
        mpc.set_objective(mterm=model.x["c"], lterm=ca.DM(0.0))
        mpc.set_rterm(u=0.0)
        self._tvp = mpc.get_tvp_template()
        self._t = 0.0
        mpc.set_tvp_fun(self._tvp_fun)
        mpc.setup()
        self.mpc = mpc

    def _tvp_fun(self, t_now):
        ref = self.problem.reference_samples(self.reference, self._t).points[:, :, :3]  # (K, d, x1r x2r ur)
        K, h = self.problem.K, self.problem.h
        for k in range(K + 1):  # entry K is read by the terminal term only (which does not use it)
            kk = min(k, K - 1)
            self._tvp["_tvp", k, "tk"] = self._t + kk * h
            self._tvp["_tvp", k, "r"] = ref[kk].ravel()
        return self._tvp

    def solve(self, x0, t0: float) -> dict:
        """Solve from state ``x0`` (m, m/s) at ``t0`` [s], warm-started from the previous solve.

        Returns the optimal objective (J / rho of the horizon, in N^2 s, as
        ``CollocationSolution.stats["objective_scaled"]``), the planned force (K,), the wall time
        of ``make_step`` [s] (do-mpc's whole solve: parameters, IPOPT, bookkeeping) and IPOPT's
        iterations.
        """
        mpc = self.mpc
        self._t = float(t0)
        xs = np.array([x0[0], x0[1], 0.0, t0], dtype=float).reshape(-1, 1)
        if not mpc.flags["set_initial_guess"]:
            mpc.x0 = xs
            mpc.set_initial_guess()
        w0 = time.perf_counter()
        mpc.make_step(xs)
        wall = time.perf_counter() - w0
        st = mpc.solver_stats
        if not st.get("success", False):
            raise RuntimeError(f"do-mpc's IPOPT: {st.get('return_status')}")
        xN = mpc.opt_x_num_unscaled["_x", self.problem.K, 0, -1]
        c_end = float(np.asarray(xN).ravel()[2])
        u = np.array([float(mpc.opt_x_num["_u", k, 0]) for k in range(self.problem.K)])
        return {"objective_scaled": c_end, "u": u, "make_step_wall": wall,
                "iterations": int(st.get("iter_count", -1))}
