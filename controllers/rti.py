"""Real-time iteration (RTI) on the shared collocation NLP: one SQP step per re-plan (Sec. IV-D at servo rate).

The converged MPC (:mod:`graspsim.controllers.mpc`) solves the NLP of
:class:`~graspsim.controllers.transcription.CollocationProblem` (Eq. 12 with J of Eq. 4 and
the dynamics of Eq. 3) to tolerance at every re-plan. Re-planning every millisecond, the
problem changes little between two re-plans (the horizon slides by t_a, x0 moves by one
sample of the dynamics), so one Newton-type step from the previous solution lands within
the solver's tolerance of the new optimum's neighbourhood; that is the real-time iteration
of Diehl et al. (2005), acados's ``SQP_RTI``:

* **preparation** (before the new state estimate is known): at the guess w (the previous
  solution, shifted by the whole intervals the horizon moved) and the new reference window,
  evaluate the Hessian H, the objective gradient grad f and the constraint Jacobian
  A = dg/dw of the NLP;
* **feedback** (once x0 is known): evaluate the residual g(w, p(x0)), solve the QP::

      min_dw  1/2 dw^T H dw + grad f^T dw   s.t.  g + A dw = 0,   lbx - w <= dw <= ubx - w

  with the structure-exploiting interior-point QP solver HPIPM (CasADi ``conic`` plugin
  ``"hpipm"``, Riccati recursion over the stages of the NLP's multi-stage layout,
  :attr:`CollocationProblem.stage_structure`), and take the full step: w+ = w + dw, the NLP
  multipliers are the QP's (lam_g+ = lam_a, lam_x+ = lam_x).

The split is exact because x0 enters the NLP only through the residual of its initial-state
rows: H, grad f and A do not depend on x0 (checked symbolically when the solver is built;
if a transcription ever made them depend on x0, :meth:`RTISolver.feedback` re-linearises).

Hessian (``hessian``): ``"gauss_newton"`` (default) takes H = d^2 f / dw^2, exact for the
objective (the quadrature of Eq. 4 is quadratic in the scaled states and the force) and
positive semi-definite, so every QP is convex; it drops the constraint curvature
lam^T d^2 g, so repeated steps contract linearly (measured factor ~0.02 per step) instead of
quadratically; with one step per re-plan the closed loop's J stays within ~1e-5 of the
converged MPC's (``tests/test_rti.py``, ``graspsim bench``). ``"exact"``
takes the Hessian of the Lagrangian f + lam_g^T g (Newton's step; the QP can be non-convex
far from a solution).

Everything is derived from the NLP's expressions ``problem.nlp = {x, p, f, g}``, its
argument builder :meth:`CollocationProblem.arguments` and its solution reader
:meth:`CollocationProblem.solution`: no collocation is written here.
"""

from __future__ import annotations

import threading
import time as _time

import casadi as ca
import numpy as np

from graspsim.controllers.transcription import CollocationProblem, CollocationSolution
from graspsim.errors import ConfigError, SolverError, require_choice

HESSIANS = ("gauss_newton", "exact")
QP_INF = 1e4
"""What HPIPM takes for an infinite bound on a step (scaled states, N): see :class:`RTISolver`."""
QP_SOLVERS = ("hpipm",)

_HPIPM_STATUS = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded", 2: "Minimum_Step_Length",
                 3: "NaN_Detected", 4: "Inconsistent_Equality"}
"""HPIPM's return flags (hpipm_common.h) in IPOPT's words."""


class RTISolver:
    """One warm-started SQP iteration per call on the NLP of a built :class:`CollocationProblem`.

    Args:
        problem: the collocation problem (its NLP, argument builder and solution reader).
        hessian: ``"gauss_newton"`` or ``"exact"`` (see the module docstring).
        qp_solver: ``"hpipm"`` (CasADi ``conic``).
        qp_max_iter: HPIPM's interior-point iteration limit per QP.
        fallback: if the QP fails, solve that re-plan to convergence with the problem's own NLP
            solver from the same start (``stats["fallback"]`` says so) instead of raising.

    :meth:`solve` has the signature of :meth:`CollocationProblem.solve` (``start`` is then
    required: the point to linearise at) and returns the same record; ``stats`` carries the
    ``prepare_time`` and ``feedback_time`` [s] of the two phases, their sum ``wall_time``,
    the QP's iterations and the largest scaled constraint residual after the step.
    """

    def __init__(self, problem: CollocationProblem, *, hessian: str = "gauss_newton",
                 qp_solver: str = "hpipm", qp_max_iter: int = 50, fallback: bool = False) -> None:
        require_choice("hessian", hessian, HESSIANS)
        require_choice("qp_solver", qp_solver, QP_SOLVERS)
        if not isinstance(qp_max_iter, int) or qp_max_iter < 1:
            raise ConfigError("qp_max_iter", qp_max_iter, "allowed: an integer >= 1")
        self.problem, self.hessian, self.qp_solver = problem, hessian, qp_solver
        self.fallback = bool(fallback)
        nlp = problem.nlp
        w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam = ca.SX.sym("lam_g", g.shape[0])
        if hessian == "gauss_newton":
            H = ca.hessian(f, w)[0]
        else:
            H = ca.hessian(f + ca.dot(lam, g), w)[0]
        A = ca.jacobian(g, w)
        grad = ca.gradient(f, w)
        x0_par = p[problem.initial_state_parameters]
        self.split_exact = not any(ca.depends_on(e, x0_par) for e in (H, A, grad))
        """True if the linearisation does not depend on x0 (the preparation/feedback split is exact)."""
        self._prep = ca.Function("rti_prepare", [w, p, lam], [H, grad, A])
        self._resid = ca.Function("rti_residual", [w, p], [g, f])
        # Two HPIPM set-ups: "speed" (0.8x "balance"'s CPU time, the same 3 iterations, steps to
        # ~1e-10) for the QPs without bounds (equalities only: the default unconstrained force),
        # "balance" once an input limit is set ("speed" stalls at the iteration limit once a bound
        # becomes active). ("speed_abs", 0.55x, leaves errors up to 2e-4 in the step: not used.)
        # inf: HPIPM sees every variable's infinite bounds as boxes at +-inf; at CasADi's default
        # (1e8) its interior point stalls at the iteration limit on some well-posed equality QPs
        # (measured: 1 of ~1000 steps under 5 % input noise, and 10x the iterations at 1-ms
        # re-plans), at 1e3-1e7 it takes its usual 3 iterations. The steps are in scaled states
        # (O(1)) and in N (|du| < 100 N): boxes at 1e4 are never active.
        self._qp_calls = {}
        for bounded, mode in ((False, "speed"), (True, "balance")):
            qp = ca.conic("rti_qp", "hpipm", {"h": H.sparsity(), "a": A.sparsity()},
                          {**problem.stage_structure, "hpipm": {"mode": mode, "iter_max": int(qp_max_iter)},
                           "inf": QP_INF, "print_time": False, "error_on_fail": False})
            # Called directly through Function.buffer, the conic returns its first answer again on
            # later calls with new data (CasADi 3.8.2, measured); wrapped in an MX Function it does not.
            syms = [ca.MX.sym(n, qp.sparsity_in(i)) for i, n in enumerate(qp.name_in())]
            self._qp_calls[bounded] = ca.Function("rti_qp_call", syms, qp(*syms), qp.name_in(), qp.name_out())
        self._qp = qp
        self._local = threading.local()

    def _state(self) -> "_ThreadState":
        """This thread's buffers and prepared point (a buffer owns one solver memory: one per thread)."""
        s = getattr(self._local, "s", None)
        if s is None:
            s = self._local.s = _ThreadState(self._prep, self._resid, self._qp_calls)
        return s

    # ------------------------------------------------------------------ the two phases
    def prepare(self, ref_samples: np.ndarray, *, start: dict, x_final=(0.0, 0.0),
                terminal_weights=(0.0, 0.0), input_limit: float | None = None,
                x0_guess=None) -> float:
        """Preparation phase: linearise at ``start`` (``x``, ``lam_g``) for the reference window ``ref_samples``.

        ``x0_guess`` stands in for the yet unknown initial state (any value when the split is
        exact: the linearisation does not depend on it). Returns the phase's wall time [s].
        """
        pr = self.problem
        x0 = np.zeros(2) if x0_guess is None else np.asarray(x0_guess, float)
        args = pr.arguments(x0, ref_samples, x_final=x_final, terminal_weights=terminal_weights,
                            input_limit=input_limit, start=start)
        w = np.array(args["x0"], float)
        lam_g = np.broadcast_to(np.asarray(args["lam_g0"], float), (pr.ng,)).copy()
        ts = self._state()
        t0 = _time.perf_counter()
        io = ts.prep
        io.set(0, w)
        io.set(1, args["p"])
        io.set(2, lam_g)
        io.call()
        lbx, ubx = np.asarray(args["lbx"], float), np.asarray(args["ubx"], float)
        ts.qp = qp = ts.qps[bool(np.isfinite(lbx).any() or np.isfinite(ubx).any())]
        qp.set_named("h", io.out[0])
        qp.set_named("g", io.out[1])
        qp.set_named("a", io.out[2])
        qp.set_named("lbx", lbx - w)
        qp.set_named("ubx", ubx - w)
        wall = _time.perf_counter() - t0
        ts.prepared = {"w": w, "p": np.array(args["p"], float), "lam_g": lam_g,
                          "lbg": args["lbg"], "ubg": args["ubg"], "ref": ref_samples}
        return wall

    def feedback(self, x0, *, t0: float = 0.0, prepare_time: float = 0.0) -> CollocationSolution:
        """Feedback phase: the QP at the prepared point for the initial state ``x0``; the full step.

        Raises:
            SolverError: the QP solver did not report success (carries its status).
        """
        ts = self._state()
        if ts.prepared is None:
            raise RuntimeError("RTISolver.feedback before prepare")
        pr, st = self.problem, ts.prepared
        ts.prepared = None
        w, p = st["w"], st["p"].copy()
        p[pr.initial_state_parameters] = np.asarray(x0, float)
        c0 = _time.perf_counter()
        if not self.split_exact:  # the linearisation depends on x0: redo it at the true x0
            io = ts.prep
            io.set(1, p)
            io.call()
            ts.qp.set_named("h", io.out[0])
            ts.qp.set_named("g", io.out[1])
            ts.qp.set_named("a", io.out[2])
        r = ts.resid
        r.set(0, w)
        r.set(1, p)
        r.call()
        gval = r.out[0]
        qp = ts.qp
        qp.set_named("lba", st["lbg"] - gval)
        qp.set_named("uba", st["ubg"] - gval)
        qp.call()
        dw = qp.out_named("x").copy()
        lam_g = qp.out_named("lam_a").copy()
        lam_x = qp.out_named("lam_x").copy()
        feedback = _time.perf_counter() - c0
        qst = qp.stats()  # the wrapper passes on the QP solver's stats
        status = _HPIPM_STATUS.get(qst.get("return_status"), f"hpipm status {qst.get('return_status')}")
        stats = {"status": status, "success": status == "Solve_Succeeded",
                 "iterations": 1, "qp_iterations": int(qst.get("iter_count", -1)),
                 "wall_time": prepare_time + feedback, "prepare_time": prepare_time,
                 "feedback_time": feedback}
        if not stats["success"]:
            raise SolverError(f"rti/{self.qp_solver}", status, f"after {stats['qp_iterations']} QP iterations")
        w_new = w + dw
        # diagnostics after the step, outside the timed phases: objective and constraint residual
        r.set(0, w_new)
        r.call()
        stats["residual_max"] = float(np.max(np.abs(r.out[0]))) if r.out[0].size else 0.0
        return pr.solution(w_new, lam_g, lam_x, float(r.out[1][0]), st["ref"], t0, stats)

    def solve(self, x0, ref_samples: np.ndarray, *, t0: float = 0.0, x_final=(0.0, 0.0),
              terminal_weights=(0.0, 0.0), input_limit: float | None = None,
              start: dict | None = None) -> CollocationSolution:
        """:meth:`prepare` then :meth:`feedback`: one RTI step, as :meth:`CollocationProblem.solve` is a solve."""
        if start is None:
            raise ConfigError("start", None, "allowed: a point to linearise at (RTI needs a warm start)")
        tp = self.prepare(ref_samples, start=start, x_final=x_final, terminal_weights=terminal_weights,
                          input_limit=input_limit, x0_guess=x0)
        try:
            return self.feedback(x0, t0=t0, prepare_time=tp)
        except SolverError as err:
            if not self.fallback:
                raise
            sol = self.problem.solve(x0, ref_samples, t0=t0, x_final=x_final, terminal_weights=terminal_weights,
                                     input_limit=input_limit, start=start)
            sol.stats.update({"fallback": True, "rti_status": err.status})
            return sol


class _BufferedCall:
    """A CasADi Function called through ``Function.buffer`` on numpy arrays (no DM conversion)."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self.buffer, self.call = fn.buffer()
        self.inp = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._in_index = {n: i for i, n in enumerate(fn.name_in())}
        self._out_index = {n: i for i, n in enumerate(fn.name_out())}
        for i, a in enumerate(self.inp):
            self.buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self.out):
            self.buffer.set_res(i, memoryview(a))

    def set(self, i: int, value) -> None:
        self.inp[i][:] = value

    def set_named(self, name: str, value) -> None:
        self.inp[self._in_index[name]][:] = value

    def out_named(self, name: str) -> np.ndarray:
        return self.out[self._out_index[name]]

    def stats(self) -> dict:
        return self.buffer.stats()


class _ThreadState:
    """One thread's buffered calls of the three functions and its prepared point."""

    def __init__(self, prep: ca.Function, resid: ca.Function, qps: dict) -> None:
        self.prep, self.resid = _BufferedCall(prep), _BufferedCall(resid)
        self.qps = {bounded: _BufferedCall(qp) for bounded, qp in qps.items()}
        self.qp = self.qps[False]
        self.prepared: dict | None = None


_SOLVERS: dict = {}


def rti_solver(problem: CollocationProblem, *, hessian: str = "gauss_newton", fallback: bool = False) -> RTISolver:
    """The :class:`RTISolver` of a built problem, cached per (problem, hessian, fallback): built once per structure."""
    key = (id(problem), hessian, bool(fallback))
    if key not in _SOLVERS:
        _SOLVERS[key] = (problem, RTISolver(problem, hessian=hessian, fallback=fallback))
    return _SOLVERS[key][1]
