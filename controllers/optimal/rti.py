"""Real-time iteration (RTI) on the shared collocation NLP: one SQP step per re-plan (Sec. IV-D at servo rate).

The converged MPC (:mod:`graspsim.controllers.mpc.nominal`) solves the NLP of
:class:`~graspsim.controllers.optimal.transcription.CollocationProblem` (Eq. 12 with J of Eq. 4 and
the dynamics of Eq. 3) to tolerance at every re-plan. Re-planning every millisecond, the
problem changes little between two re-plans (the horizon slides by t_a, x0 moves by one
sample of the dynamics), so one Newton-type step from the previous solution lands within
the solver's tolerance of the new optimum's neighbourhood; that is the real-time iteration
of Diehl et al. (2005), acados's ``SQP_RTI``:

* **preparation** (before the new state estimate is known): at the guess w (the previous
  solution, shifted by the whole intervals the horizon moved) and the new reference window,
  evaluate the Hessian H, the objective gradient grad f and the constraint Jacobian
  A = dg/dw of the NLP and, condensed (below), eliminate the collocation states and run the
  Riccati recursion's backward pass;
* **feedback** (once x0 is known): the QP::

      min_dw  1/2 dw^T H dw + grad f^T dw   s.t.  g + A dw = 0,   lbx - w <= dw <= ubx - w

  at the new initial-state residual, and the full step: w+ = w + dw, the NLP multipliers are
  the QP's (lam_g+ = lam_a, lam_x+ = lam_x).

The split is exact because x0 enters the NLP only through the residual of its initial-state
rows: H, grad f, A and the other rows do not depend on x0 (checked symbolically when the
solver is built; if a transcription ever made them depend on x0, :meth:`RTISolver.feedback`
re-linearises).

QP (``qp_solver``, ``condense``). By default (``condense=True``) the QP is condensed
(:mod:`graspsim.controllers.optimal.condensing`): the collocation states are eliminated interval by
interval, leaving nx states and nu controls per stage (2 and 1 for MPC's held correction,
against 1 + 6 "controls" and 6 path rows per stage uncondensed), and recovered after.

* ``"riccati"`` (default): without inequality bounds (the unconstrained force) the condensed
  QP is equality-constrained and one Riccati recursion solves it exactly; its backward pass
  is in the preparation, the feedback is the forward pass. With an input limit the step
  falls back to HPIPM on the condensed QP.
* ``"hpipm"``: HPIPM's interior point (CasADi ``conic`` plugin ``"hpipm"``, Riccati over the
  stages, :attr:`CondensedQP.structure`) on the condensed QP, bounded or not;
  ``condense=False`` gives it the uncondensed QP (:attr:`CollocationProblem.stage_structure`).

All of them solve the same QP: the steps agree to HPIPM's tolerance (``tests/test_rti.py``).

Hessian (``hessian``): ``"gauss_newton"`` (default) takes H = d^2 f / dw^2, exact for the
objective (the quadrature of Eq. 4 is quadratic in the scaled states and the force) and
positive semi-definite, so every QP is convex; it drops the constraint curvature
lam^T d^2 g, so repeated steps contract linearly (measured factor ~0.02 per step) instead of
quadratically; with one step per re-plan the closed loop's J stays within ~1e-5 of the
converged MPC's (``tests/test_rti.py``, ``graspsim bench``). ``"exact"``
takes the Hessian of the Lagrangian f + lam_g^T g (Newton's step; the QP can be non-convex
far from a solution).

Everything is derived from the NLP's expressions ``problem.nlp = {x, p, f, g}``, its stage
layout, its argument builder :meth:`CollocationProblem.arguments` and its solution reader
:meth:`CollocationProblem.solution`: no collocation is written here.
"""

from __future__ import annotations

import threading
import time as _time

import casadi as ca
import numpy as np

from graspsim.controllers.optimal.codegen import CODEGEN, compiled
from graspsim.controllers.optimal.condensing import PIVOT_MIN, CondensedQP
from graspsim.controllers.optimal.transcription import CollocationProblem, CollocationSolution
from graspsim.errors import ConfigError, SolverError, require_choice

HESSIANS = ("gauss_newton", "exact")
QP_INF = 1e4
"""What HPIPM takes for an infinite bound on a step (scaled states, N): see :class:`RTISolver`."""
QP_SOLVERS = ("riccati", "hpipm")

_HPIPM_STATUS = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded", 2: "Minimum_Step_Length",
                 3: "NaN_Detected", 4: "Inconsistent_Equality"}
"""HPIPM's return flags (hpipm_common.h) in IPOPT's words."""


def _hpipm_call(name: str, h: ca.Sparsity, a: ca.Sparsity, structure: dict, mode: str, max_iter: int) -> ca.Function:
    """An HPIPM ``conic`` of the given sparsity and stage structure, wrapped in an MX Function.

    inf: HPIPM sees every variable's infinite bounds as boxes at +-inf; at CasADi's default
    (1e8) its interior point stalls at the iteration limit on some well-posed equality QPs
    (measured on the uncondensed QP: 1 of ~1000 steps under 5 % input noise, and 10x the
    iterations at 1-ms re-plans), at 1e3-1e7 it takes its usual 3 iterations. The steps are in
    scaled states (O(1)) and in N (|du| < 100 N): boxes at 1e4 are never active.
    """
    qp = ca.conic(name, "hpipm", {"h": h, "a": a},
                  {**structure, "hpipm": {"mode": mode, "iter_max": int(max_iter)},
                   "inf": QP_INF, "print_time": False, "error_on_fail": False})
    # Called directly through Function.buffer, the conic returns its first answer again on
    # later calls with new data (CasADi 3.8.2, measured); wrapped in an MX Function it does not.
    syms = [ca.MX.sym(n, qp.sparsity_in(i)) for i, n in enumerate(qp.name_in())]
    return ca.Function(name + "_call", syms, qp(*syms), qp.name_in(), qp.name_out())


# Two HPIPM set-ups: "speed" (0.8x "balance"'s CPU time, the same iterations, steps to ~1e-10)
# for the QPs without bounds (equalities only: the default unconstrained force), "balance" once
# an input limit is set ("speed" stalls at the iteration limit once a bound becomes active).
# ("speed_abs", 0.55x, leaves errors up to 2e-4 in the step: not used.)
_HPIPM_MODES = ((False, "speed"), (True, "balance"))
HPIPM_MODES = ("speed_abs", "speed", "balance", "robust")


class RTISolver:
    """One warm-started SQP iteration per call on the NLP of a built :class:`CollocationProblem`.

    Args:
        problem: the collocation problem (its NLP, stage layout, argument builder and solution reader).
        hessian: ``"gauss_newton"`` or ``"exact"`` (see the module docstring).
        qp_solver: ``"riccati"`` or ``"hpipm"`` (see the module docstring).
        condense: eliminate the collocation states from the QP (:mod:`graspsim.controllers.optimal.condensing`);
            ``False`` (HPIPM only) solves the QP as it stands.
        qp_max_iter: HPIPM's interior-point iteration limit per QP.
        fallback: if the QP fails, solve that re-plan to convergence with the problem's own NLP
            solver from the same start (``stats["fallback"]`` says so) instead of raising.
        hpipm_mode: HPIPM's ``mode`` (``"speed_abs"``, ``"speed"``, ``"balance"``, ``"robust"``); None:
            ``"speed"`` without bounds, ``"balance"`` with them (see :data:`_HPIPM_MODES`).
        residual_check: after the step, evaluate the NLP's constraints there
            (``stats["residual_max"]``, scaled; a diagnostic outside the timed phases, off by
            default: at 1-ms re-plans it costs a tenth of the step).
        cpu_timing: also measure the thread's CPU time of both phases (``stats["cpu_time"]``),
            outside their wall-time windows. Off by default: reading a thread's CPU clock is a
            system call, which on a virtual machine can cost more than the step itself.
        codegen: ``"off"`` (default) evaluates the step's CasADi functions in CasADi's virtual
            machine; ``"c"`` runs them as generated C, compiled by the system C compiler once per
            structure and machine and cached (:mod:`graspsim.controllers.optimal.codegen`): the
            same numbers to the bit, the preparation ~10x faster, compiled in tens of seconds the first time.

    :meth:`solve` has the signature of :meth:`CollocationProblem.solve` (``start`` is then
    required: the point to linearise at) and returns the same record; ``stats`` carries the
    ``prepare_time`` and ``feedback_time`` [s] of the two phases, their sum ``wall_time``,
    the QP solver used (``qp``: ``"riccati"``, ``"hpipm"`` or ``"hpipm_full"``), its
    iterations (1 for the Riccati recursion), the time of the solver call alone
    (``qp_time`` [s]: HPIPM's, or the Riccati forward pass and recovery) and, with
    ``cpu_timing``, the thread's CPU time of both phases (``cpu_time`` [s]: the step without the
    time other processes took the core away, which a loaded machine adds to the wall times).
    """

    def __init__(self, problem: CollocationProblem, *, hessian: str = "gauss_newton",
                 qp_solver: str = "riccati", condense: bool = True, qp_max_iter: int = 50,
                 fallback: bool = False, residual_check: bool = False, hpipm_mode: str | None = None,
                 cpu_timing: bool = False, codegen: str = "off") -> None:
        require_choice("hessian", hessian, HESSIANS)
        require_choice("qp_solver", qp_solver, QP_SOLVERS)
        if not isinstance(condense, bool):
            raise ConfigError("condense", condense, "allowed: true or false")
        if qp_solver == "riccati" and not condense:
            raise ConfigError("condense", condense,
                              "allowed: true with qp_solver 'riccati' (it solves the condensed QP)")
        if not isinstance(qp_max_iter, int) or qp_max_iter < 1:
            raise ConfigError("qp_max_iter", qp_max_iter, "allowed: an integer >= 1")
        if hpipm_mode is not None:
            require_choice("hpipm_mode", hpipm_mode, HPIPM_MODES)
        require_choice("codegen", codegen, CODEGEN)
        self.codegen = codegen
        self._modes = _HPIPM_MODES if hpipm_mode is None else ((False, hpipm_mode), (True, hpipm_mode))
        self.problem, self.hessian, self.qp_solver, self.condense = problem, hessian, qp_solver, condense
        self.fallback = bool(fallback)
        self.residual_check = bool(residual_check)
        self.cpu_timing = bool(cpu_timing)
        self.qp_max_iter = int(qp_max_iter)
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
        self._prep = ca.Function("rti_prepare", [w, p, lam], [H, grad, A])
        self._resid = ca.Function("rti_residual", [w, p], [g, f])
        self._objective = ca.Function("rti_objective", [w, p], [f])
        self._H_sp, self._A_sp = H.sparsity(), A.sparsity()
        self._full_qp: dict = {}
        self._lock = threading.RLock()
        self.condensed: CondensedQP | None = None
        self._cfun: dict = {}
        lin = [H, A, grad]
        if condense:
            self.condensed = cq = CondensedQP(problem, w, p, lam, H, grad, A, g)
            other = np.setdiff1d(np.arange(problem.ng), cq.row_full[cq.general_rows])
            lin.append(g[[int(i) for i in other]])  # the rows whose residual the preparation condenses
            self._zc = cq.zc_full
            self._cfun["hpipm"] = cq.hpipm_functions()
            self._cfun["hpipm_qp"] = {b: _hpipm_call("rti_cqp", cq.Hc.sparsity(), cq.Ac.sparsity(), cq.structure,
                                                     mode, self.qp_max_iter) for b, mode in self._modes}
            if qp_solver == "riccati":
                if not cq.riccati_available():
                    raise ConfigError("qp_solver", qp_solver, "allowed: 'hpipm' for a QP with constraint rows "
                                      "other than the initial state (a fixed end)")
                self._cfun["riccati"] = cq.riccati_functions()
        self.split_exact = not any(ca.depends_on(e, x0_par) for e in lin)
        """True if the linearisation does not depend on x0 (the preparation/feedback split is exact)."""
        self._local = threading.local()
        # the SX functions a step calls, by name; with codegen "c" each is compiled on first use,
        # and those of this solver's own QP path here, before any step
        self._functions = {"prep": self._prep, "resid": self._resid, "objective": self._objective}
        if condense:
            cprep, recover = self._cfun["hpipm"]
            self._functions.update(general=cq.general, cprep=cprep, recover=recover)
            if "riccati" in self._cfun:
                self._functions.update(zip(("ric_prep", "ric_fb"), self._cfun["riccati"]))
        self._native: dict = {}
        if codegen == "c":
            path = (("prep", "resid") if not condense else
                    ("ric_prep", "ric_fb") if qp_solver == "riccati" else ("cprep", "recover"))
            for name in (*path, "general", "objective"):
                if name in self._functions:
                    self.function(name)

    def function(self, name: str) -> ca.Function:
        """The step's function ``name``: CasADi's (``codegen="off"``) or its compiled C (``"c"``,
        :mod:`graspsim.controllers.optimal.codegen`: the same outputs to the bit)."""
        if self.codegen == "off":
            return self._functions[name]
        with self._lock:
            fn = self._native.get(name)
            if fn is None:
                fn = self._native[name] = compiled(self._functions[name])
        return fn

    def _full_qp_calls(self) -> dict:
        """The HPIPM calls of the uncondensed QP (built on first use)."""
        with self._lock:
            if not self._full_qp:
                self._full_qp.update({b: _hpipm_call("rti_qp", self._H_sp, self._A_sp, self.problem.stage_structure,
                                                     mode, self.qp_max_iter) for b, mode in self._modes})
        return self._full_qp

    def _state(self) -> "_ThreadState":
        """This thread's buffers and prepared point (a buffer owns one solver memory: one per thread)."""
        s = getattr(self._local, "s", None)
        if s is None:
            s = self._local.s = _ThreadState(self)
        return s

    # ------------------------------------------------------------------ the two phases
    def prepare(self, ref_samples, *, start: dict, x_final=(0.0, 0.0),
                terminal_weights=(0.0, 0.0), input_limit: float | None = None,
                x0_guess=None) -> float:
        """Preparation phase: linearise at ``start`` (``x``, ``lam_g``) for the reference window ``ref_samples``.

        ``x0_guess`` stands in for the yet unknown initial state (any value when the split is
        exact: the linearisation does not depend on it). Returns the phase's wall time [s].
        """
        pr = self.problem
        sl = pr.initial_state_parameters
        x0 = np.zeros(sl.stop - sl.start) if x0_guess is None else np.asarray(x0_guess, float)
        args = pr.arguments(x0, ref_samples, x_final=x_final, terminal_weights=terminal_weights,
                            input_limit=input_limit, start=start)
        w = np.array(args["x0"], float)
        lam_g = np.broadcast_to(np.asarray(args["lam_g0"], float), (pr.ng,)).copy()
        p = np.array(args["p"], float)
        lbx, ubx = np.asarray(args["lbx"], float), np.asarray(args["ubx"], float)
        bounded = bool(np.isfinite(lbx).any() or np.isfinite(ubx).any())
        ts = self._state()
        c0 = _time.thread_time() if self.cpu_timing else 0.0
        t0 = _time.perf_counter()
        mode = self._mode(bounded, lbx, ubx, args)
        st = {"w": w, "p": p, "lam_g": lam_g, "lbg": args["lbg"], "ubg": args["ubg"], "ref": ref_samples,
              "lbx": lbx, "ubx": ubx, "bounded": bounded}
        mode = self._linearise(ts, mode, st)
        wall = _time.perf_counter() - t0
        st["mode"], st["cpu"] = mode, (_time.thread_time() - c0 if self.cpu_timing else 0.0)
        ts.prepared = st
        return wall

    def _mode(self, bounded: bool, lbx, ubx, args) -> str:
        """Which QP this preparation builds: ``"riccati"``, ``"hpipm"`` (condensed) or ``"hpipm_full"``."""
        if self.condensed is None:
            return "hpipm_full"
        if bounded and (np.isfinite(lbx[self._zc]).any() or np.isfinite(ubx[self._zc]).any()):
            return "hpipm_full"  # a bound on a collocation state: it cannot be eliminated
        for b in (args["lbg"], args["ubg"]):
            if np.ndim(b) or b != 0.0:
                bb = np.broadcast_to(np.asarray(b, float), (self.problem.ng,))
                cq = self.condensed
                if np.any(np.delete(bb, cq.row_full[cq.general_rows])):
                    return "hpipm_full"  # condensing takes the continuity and collocation rows as = 0
        return "riccati" if (self.qp_solver == "riccati" and not bounded) else "hpipm"

    def _linearise(self, ts: "_ThreadState", mode: str, st: dict) -> str:
        """Evaluate the chosen QP's data at the prepared point; returns the mode (``"hpipm_full"`` if
        a collocation matrix's pivot is too small to condense)."""
        w, p, lam_g = st["w"], st["p"], st["lam_g"]
        if mode == "riccati":
            io = ts.ric_prep
        elif mode == "hpipm":
            io = ts.cprep
        else:
            io = ts.prep
        io.set(0, w)
        io.set(1, p)
        io.set(2, lam_g)
        io.call()
        if mode in ("riccati", "hpipm") and not io.out_named("pivot_min")[0] >= PIVOT_MIN:
            return self._linearise(ts, "hpipm_full", st)
        if mode == "hpipm":
            cq = self.condensed
            ts.qp = qp = ts.cqps[st["bounded"]]
            qp.set_named("h", io.out_named("h"))
            qp.set_named("g", io.out_named("g"))
            qp.set_named("a", io.out_named("a"))
            qp.set_named("lbx", (st["lbx"] - w)[cq.v_full])
            qp.set_named("ubx", (st["ubx"] - w)[cq.v_full])
        elif mode == "hpipm_full":
            ts.qp = qp = ts.full_qps()[st["bounded"]]
            qp.set_named("h", io.out[0])
            qp.set_named("g", io.out[1])
            qp.set_named("a", io.out[2])
            qp.set_named("lbx", st["lbx"] - w)
            qp.set_named("ubx", st["ubx"] - w)
        return mode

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
        w, p = st["w"], st["p"]
        p[pr.initial_state_parameters] = np.asarray(x0, float)
        mode = st["mode"]
        cpu0 = _time.thread_time() if self.cpu_timing else 0.0
        c0 = _time.perf_counter()
        if not self.split_exact:  # the linearisation depends on x0: redo it at the true x0
            mode = self._linearise(ts, mode, st)
        qp_iterations, status = 1, "Solve_Succeeded"
        if mode == "hpipm_full":
            r = ts.resid
            r.set(0, w)
            r.set(1, p)
            r.call()
            gval = r.out[0]
            qp = ts.qp
            qp.set_named("lba", st["lbg"] - gval)
            qp.set_named("uba", st["ubg"] - gval)
            q0 = _time.perf_counter()
            qp.call()
            qp_time = _time.perf_counter() - q0
            dw = qp.out_named("x")
            lam_g = qp.out_named("lam_a").copy()
            lam_x = qp.out_named("lam_x").copy()
        else:
            cq = self.condensed
            gen = ts.general
            gen.set(0, w)
            gen.set(1, p)
            gen.call()
            rows = cq.row_full[cq.general_rows]
            lo, hi = ((b if np.ndim(b) == 0 else np.asarray(b, float)[rows]) - gen.out[0]
                      for b in (st["lbg"], st["ubg"]))
            if mode == "riccati":
                fb = ts.ric_fb
                fb.set(0, ts.ric_prep.out[0])
                fb.set(1, ts.ric_prep.out[1])
                fb.set(2, -lo)  # the initial-state rows: dz_0 = lbg - g0
                q0 = _time.perf_counter()
                fb.call()
                qp_time = _time.perf_counter() - q0
            else:
                qp = ts.qp
                b = ts.cprep.out_named("b")  # the continuity rows' right-hand side; the general rows' now
                for name, bound in (("lba", lo), ("uba", hi)):
                    v = qp.inp_named(name)
                    v[:] = b
                    v[cq.general_rows] = bound
                q0 = _time.perf_counter()
                qp.call()
                qp_time = _time.perf_counter() - q0
                fb = ts.recover
                fb.set(0, ts.cprep.out_named("aux"))
                fb.set(1, qp.out_named("x"))
                fb.set(2, qp.out_named("lam_a"))
                fb.set(3, qp.out_named("lam_x"))
                fb.call()
            dw = fb.out[0]
            lam_g = fb.out[1].copy()
            lam_x = fb.out[2].copy()
        if mode != "riccati":
            qst = ts.qp.stats()  # the wrapper passes on the QP solver's stats
            status = _HPIPM_STATUS.get(qst.get("return_status"), f"hpipm status {qst.get('return_status')}")
            qp_iterations = int(qst.get("iter_count", -1))
        w_new = w + dw
        feedback = _time.perf_counter() - c0
        stats = {"status": status, "success": status == "Solve_Succeeded",
                 "iterations": 1, "qp_iterations": qp_iterations, "qp": mode, "qp_time": qp_time,
                 "wall_time": prepare_time + feedback, "prepare_time": prepare_time,
                 "feedback_time": feedback}
        if self.cpu_timing:
            stats["cpu_time"] = _time.thread_time() - cpu0 + st["cpu"]
        if not stats["success"]:
            raise SolverError(f"rti/{mode}", status, f"after {qp_iterations} QP iterations")
        ob = ts.objective
        ob.set(0, w_new)
        ob.set(1, p)
        ob.call()
        if self.residual_check:  # diagnostics after the step, outside the timed phases
            r = ts.resid
            r.set(0, w_new)
            r.set(1, p)
            r.call()
            stats["residual_max"] = float(np.max(np.abs(r.out[0]))) if r.out[0].size else 0.0
        return pr.solution(w_new, lam_g, lam_x, float(ob.out[0][0]), st["ref"], t0, stats)

    def solve(self, x0, ref_samples, *, t0: float = 0.0, x_final=(0.0, 0.0),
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

    def inp_named(self, name: str) -> np.ndarray:
        return self.inp[self._in_index[name]]

    def stats(self) -> dict:
        return self.buffer.stats()


class _ThreadState:
    """One thread's buffered calls of the solver's functions and its prepared point.

    The calls of the step's functions (``prep``, ``resid``, ``objective``, ``general``, ``cprep``,
    ``recover``, ``ric_prep``, ``ric_fb``: :meth:`RTISolver.function`) are made on first use.
    """

    def __init__(self, solver: RTISolver) -> None:
        self._solver = solver
        self._full: dict | None = None
        if solver.condensed is not None:
            self.cqps = {bounded: _BufferedCall(qp) for bounded, qp in solver._cfun["hpipm_qp"].items()}
        self.qp: _BufferedCall | None = None
        self.prepared: dict | None = None

    def __getattr__(self, name: str) -> _BufferedCall:
        # only for a call not made yet: it becomes an attribute, so the next use is a plain lookup
        if name.startswith("_") or name not in self._solver._functions:
            raise AttributeError(name)
        call = _BufferedCall(self._solver.function(name))
        setattr(self, name, call)
        return call

    def full_qps(self) -> dict:
        """This thread's calls of the uncondensed QP (built on first use)."""
        if self._full is None:
            self._full = {bounded: _BufferedCall(qp) for bounded, qp in self._solver._full_qp_calls().items()}
        return self._full


_SOLVERS: dict = {}
_SOLVERS_MAX = 8
"""RTI solvers kept, the latest (each holds its problem: bounded as the problems are, see
:data:`graspsim.controllers.optimal.transcription._PROBLEMS_MAX`)."""


def rti_solver(problem: CollocationProblem, *, hessian: str = "gauss_newton", fallback: bool = False,
               qp_solver: str = "riccati", codegen: str = "off") -> RTISolver:
    """The :class:`RTISolver` of a built problem, cached per (problem, hessian, fallback, qp_solver,
    codegen): built once per structure."""
    key = (id(problem), hessian, bool(fallback), qp_solver, codegen)
    if key not in _SOLVERS:
        while len(_SOLVERS) >= _SOLVERS_MAX:
            _SOLVERS.pop(next(iter(_SOLVERS)))
        _SOLVERS[key] = (problem, RTISolver(problem, hessian=hessian, fallback=fallback, qp_solver=qp_solver,
                                            codegen=codegen))
    return _SOLVERS[key][1]
