"""Nonlinear model predictive control (Sec. IV-D).

At each re-plan time t_c (every ``applied_horizon`` t_a seconds, from t = 0) the
controller solves the problem of Sec. IV-C over [t_c, t_c + t_p]
(``prediction_horizon``) from the current state estimate, with a floating final
state (optionally a terminal cost Phi, Eq. 24), by the collocation of
:mod:`graspsim.controllers.optimal.transcription`. The first t_a of the plan is applied,
one force per sample, then it re-plans. The paper takes t_p = t_a = 1 s (Sec. V).
Beyond t_f the reference holds its last value (rest at 0).

Plan parameterization (``control``, ``feedforward``): by default each plan is a
correction held per interval on top of the feedforward of Eq. 1 along the reference,
u(t) = u_ff(t) + delta_k on interval k (u_ff taken at each sample's midpoint, as the
``feedforward`` controller does), so the feedforward is a feasible plan of every solve.
Noise-free on the paper's liver (0.1 ms) this gives J = 6.139e-7 (feedforward 6.185e-7,
OLOPT 5.985e-7); a correction per collocation point (``control="collocation"``, OLOPT's
default) gives 6.1386e-7, 5e-5 lower, at ~20 % more time per solve (fatrop's stage has
nu = 3d instead of 1 + 2d); a held force without the feedforward
(``control="hold", feedforward=False``) gives 6.462e-7. Warm fatrop solves re-planning every
10 ms (as ``graspsim.bench.mpc_solves``), fastest / 10th percentile of 3 x 2000, measured
on a loaded 2-core machine (medians there were 2-6 ms, load-bound): the held force alone 1.26 / 1.35 ms,
the held correction 1.35 / 1.43 ms (+6 %: f(x_r, u_ff) is one more exp per point), per
collocation point 1.53 / 1.65 ms.

The solver is built once per structure and each solve is warm-started from the
previous solution shifted by t_a (primal and dual). Every solve is recorded
(``info()["solves"]``: time, wall time, iterations, status, objective, x0); the whole planned
force (``plans``) and state trajectory (:meth:`MPC.trace`, for a recording) of every solve up
to a budget (:data:`PLAN_STATE_VALUES`), then of every 2nd, 4th... (``plan_index``), and
:meth:`MPC.resolve` solves a recorded problem again
cold with another solver (the check against cold IPOPT in the tests and the benchmark).

Solver (``solver``, default ``"fatrop"``). Measured on the paper's problem (t_p = 1 s,
Radau d = 3, h = 10 ms: 100 intervals, 902 variables), re-planning every 10 ms over 20 s
from the EKF estimate at 5 %/5 % noise (``graspsim.bench.mpc_solves``), 2 cores:

* IPOPT, warm (``warm_start_init_point``, mu_init 1e-6): median ~3.8-5.8 ms per solve;
* ``sqpmethod`` + ``qrqp``: ~2.6 ms (and ~1e-6 N from IPOPT's u when a bound is active);
* fatrop (Riccati on the stage structure): ~1.8 ms, then ~1.35 ms median and ~2.2 ms
  99th percentile once the solver is called through ``Function.buffer`` (no numpy-to-DM
  conversion), the whole 2000-solve run in ~4-5 s; cold IPOPT ~4.3 ms. The
  plans equal cold IPOPT's to ~1e-10 (relative in J, and in N).
* with the NLP's functions as compiled C (``codegen="c"``, compiled once per structure and
  machine, :mod:`graspsim.controllers.optimal.codegen`): ~1.4-1.5 ms median against ~2.5-2.65 ms in
  CasADi's virtual machine, the same solves to the bit (measured here, 2 cores, 2000 solves).

All solve the same NLP (one shared transcription); fatrop does IPOPT's iterations
(2 per warm solve, 3 on larger jumps) on a cheaper linear algebra.

State estimate at re-plan (``estimator``; the paper: "acquired by either
measurements or calculations"). The default is the EKF: re-planning from the raw
noisy measurement makes each plan chase the noise in its initial state, and its
5 %-output-noise cost comes out 50-80x the paper's (4.7e-2 against 6.2e-4), while
with the EKF MPC's costs fall within 0.44-0.95x of the paper's and its ranking
against the other controllers matches the paper's in all four conditions:

* ``"measurement"``: the measured (position, velocity) y_k (needs the
  ``position_velocity`` measurement convention); a belief with internal states takes them
  from the previous plan's prediction at the re-plan time (the first plan: at rest);
* ``"ekf"``: the extended Kalman filter of :mod:`graspsim.controllers.estimation.state_ekf` on what
  the scenario measures (the position and, where measured, the velocity); it runs at every sample
  in both loops through the law
  :data:`graspsim.controllers.core.laws.TABLE_EKF` (the n-state filter, ``TABLE_EKF_TISSUE``, for a
  belief other than the exponential), and at a re-plan sample the plan starts from
  its corrected estimate x_hat_{k|k} = (x1, x2, z_1..z_n).

Any believed tissue model (``Scenario.model_tissue``): the plans are on its n-state model
(:mod:`graspsim.controllers.optimal.transcription`), the feedforward u_ff that of Eq. 1 with its force.

(The true state is not offered: the runner does not pass it to controllers.)

Solve mode (``mode``):

* ``"converged"`` (default): every re-plan solves the NLP to ``tol``;
* ``"rti"``: the real-time iteration of :mod:`graspsim.controllers.optimal.rti`, one SQP step (one
  QP, condensed to the mesh states and the force by :mod:`graspsim.controllers.optimal.condensing`,
  solved by a Riccati recursion, or by HPIPM once an input limit is set) per re-plan from the
  previous solution shifted, after a converged first solve; meant for re-planning every few
  samples (t_a << t_p), where consecutive problems differ little. The registered variant
  ``mpc_rti`` is this mode re-planning every 1 ms (1 kHz, a surgical robot's servo rate).

Re-plan times. ``applied_horizon`` t_a is a whole number of sample periods; a multiple of
``control_interval`` h puts every re-plan on the mesh of the first, a shorter one (1 ms
against h = 10 ms) re-plans inside an interval: the new horizon starts at the re-plan time
(its reference window comes from a table per phase of the re-plan times on the mesh) and
the warm start is shifted by the whole intervals t_a spans (none for t_a < h).
"""

from __future__ import annotations

import functools
import inspect
import typing
from dataclasses import asdict
from typing import Any

import numpy as np

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import EstimatorParams, TableParams
from graspsim.controllers.estimation.registry import require_estimator
from graspsim.controllers.estimation.state_ekf import EKFSettings, estimator
from graspsim.controllers.optimal.codegen import resolve as resolve_codegen
from graspsim.controllers.optimal.rti import HESSIANS, QP_SOLVERS, rti_solver
from graspsim.controllers.optimal.transcription import (
    SOLVERS,
    ReferenceWindow,
    TranscriptionOptions,
    check_model,
    feedforward_samples,
    problem,
    sample_plan,
    samples_per_interval,
)
from graspsim.errors import ConfigError, SolverError, require_choice, require_nonnegative, require_positive

PLAN_STATE_VALUES = 1_500_000
"""Budget of the planned state trajectories kept per run, in float64 values (12 MB): at most
``PLAN_STATE_VALUES // (3 (K+1))`` plans (every plan of a 20-s run re-planning every 10 ms).
The planned forces (:attr:`MPC.plans`) are kept for the same solves."""
WARM_STARTS = ("primal_dual", "primal", "none")
MODES = ("converged", "rti")


def _intervals(field: str, horizon: float, control_interval: float) -> int:
    """horizon / h as a whole number, or ConfigError naming the horizon."""
    try:
        return samples_per_interval(horizon, control_interval)
    except ConfigError:
        raise ConfigError(field, horizon,
                          f"allowed: a whole multiple of control_interval = {control_interval:g} s") from None


@register("mpc")
class MPC(Controller):
    """Receding-horizon optimal control of Sec. IV-D.

    Args:
        prediction_horizon: t_p in [s] (paper: 1 s); a multiple of ``control_interval``.
        applied_horizon: t_a in [s] (paper: 1 s), <= t_p; a multiple of ``control_interval``, or
            shorter than it (a whole number of sample periods: re-plans inside an interval).
        control_interval: h, the mesh interval in [s].
        control: ``"hold"`` (default: one correction per interval) or ``"collocation"`` (one per
            collocation point, interpolated to each sample); see
            :class:`~graspsim.controllers.optimal.transcription.TranscriptionOptions`.
        feedforward: plan delta in u = u_ff + delta (default) rather than u itself.
        input_limit: |u| <= input_limit [N] at the collocation points of each plan (the applied
            force is clipped to it at every sample), or None (default: unconstrained, as OLOPT).
        terminal_weights: (phi1 [1/m^2], phi2 [s^2/m^2]) of Phi = phi1 e1^2 + phi2 e2^2, e = x - x_r
            at t_c + t_p; (0, 0) is the floating end of the paper.
        estimator: ``"ekf"`` or ``"measurement"`` (:mod:`graspsim.controllers.estimation.registry`).
        ekf: :class:`~graspsim.controllers.estimation.state_ekf.EKFSettings` (noise levels the filter assumes).
        warm_start: ``"primal_dual"`` (shifted x, lam_g, lam_x), ``"primal"`` (x only) or ``"none"``.
        degree, scheme, tol, max_iter: collocation and solver settings.
        solver: ``"fatrop"`` (default: the fastest that equals cold IPOPT), ``"ipopt"`` or ``"sqp"``
            (:data:`graspsim.controllers.optimal.transcription.SOLVERS`); in ``"rti"`` mode it makes the first solve.
        mode: ``"converged"`` or ``"rti"`` (one SQP iteration per re-plan, :mod:`graspsim.controllers.optimal.rti`).
        rti_hessian: the RTI's Hessian, ``"gauss_newton"`` or ``"exact"``
            (:data:`graspsim.controllers.optimal.rti.HESSIANS`).
        rti_fallback: in ``"rti"`` mode, solve a re-plan whose QP fails to convergence instead of
            stopping the run with a SolverError (counted in ``info()["rti_fallbacks"]``).
        rti_qp_solver: the RTI's QP solver on the condensed QP, ``"riccati"`` (default; HPIPM once
            an input limit is set) or ``"hpipm"`` (:data:`graspsim.controllers.optimal.rti.QP_SOLVERS`).
        codegen: ``"c"``: the CasADi functions each re-plan evaluates (the NLP solver's objective,
            constraints and derivatives, and the RTI step's) as generated C, compiled once per
            structure and machine by the system C compiler and cached: the same numbers to the bit,
            each solve faster (:mod:`graspsim.controllers.optimal.codegen`); ``"off"``: CasADi's
            virtual machine; ``"auto"``: ``"c"`` where there is a C compiler; None (default): the
            process's default, ``$GRASPSIM_CODEGEN`` (the sweep commands' ``--codegen``), else ``"off"``.
        replan_fallback: a re-plan whose solver fails (SolverError) applies the last solved plan's
            continuation over its window instead, if that plan reaches past the window (t_a < t_p),
            and the next re-plan starts cold; counted in ``info()["replan_fallbacks"]``. Without
            such a plan (the first, or t_a = t_p) the SolverError ends the run, as with False.
    """

    has_compiled = True

    def __init__(
        self,
        *,
        prediction_horizon: float = 1.0,
        applied_horizon: float = 1.0,
        control_interval: float = 0.01,
        control: str = "hold",
        feedforward: bool = True,
        input_limit: float | None = None,
        terminal_weights: tuple[float, float] = (0.0, 0.0),
        estimator: str = "ekf",
        ekf: EKFSettings = EKFSettings(),
        warm_start: str = "primal_dual",
        degree: int = 3,
        scheme: str = "radau",
        tol: float = 1e-10,
        max_iter: int = 500,
        solver: str = "fatrop",
        mode: str = "converged",
        rti_hessian: str = "gauss_newton",
        rti_fallback: bool = True,
        rti_qp_solver: str = "riccati",
        codegen: str | None = None,
        replan_fallback: bool = True,
    ) -> None:
        require_positive("prediction_horizon", prediction_horizon)
        require_positive("applied_horizon", applied_horizon)
        if applied_horizon > prediction_horizon * (1 + 1e-12):
            raise ConfigError("applied_horizon", applied_horizon,
                              f"allowed: at most prediction_horizon = {prediction_horizon:g} s")
        if input_limit is not None:
            require_positive("input_limit", input_limit)
        for i, wgt in enumerate(terminal_weights):
            require_nonnegative(f"terminal_weights[{i}]", wgt)
        require_estimator("mpc", estimator)
        require_choice("warm_start", warm_start, WARM_STARTS)
        require_choice("solver", solver, SOLVERS)
        require_choice("mode", mode, MODES)
        require_choice("rti_hessian", rti_hessian, HESSIANS)
        require_choice("rti_qp_solver", rti_qp_solver, QP_SOLVERS)
        if mode == "rti" and warm_start == "none":
            raise ConfigError("warm_start", warm_start, "allowed: 'primal_dual' or 'primal' in mode 'rti' "
                              "(each RTI step linearises at the previous solution)")
        if not isinstance(ekf, EKFSettings):
            raise ConfigError("ekf", ekf, "allowed: an EKFSettings")
        self.prediction_horizon = float(prediction_horizon)
        self.applied_horizon = float(applied_horizon)
        self.input_limit = input_limit
        self.terminal_weights = tuple(float(w) for w in terminal_weights)
        self.estimator = estimator
        self.ekf = ekf
        self.warm_start = warm_start
        self.mode = mode
        self.rti_hessian = rti_hessian
        self.rti_fallback = bool(rti_fallback)
        self.rti_qp_solver = rti_qp_solver
        self.codegen = resolve_codegen(codegen)
        if not isinstance(replan_fallback, bool):
            raise ConfigError("replan_fallback", replan_fallback, "allowed: true or false")
        self.replan_fallback = replan_fallback
        self.transcription = TranscriptionOptions(
            control_interval=control_interval, control=control, feedforward=feedforward,
            degree=degree, scheme=scheme, terminal="free",
            tol=tol, max_iter=max_iter, warm_start=(warm_start == "primal_dual"), solver=solver,
            codegen=self.codegen,
        )
        self.n_intervals = _intervals("prediction_horizon", prediction_horizon, control_interval)
        ratio = applied_horizon / control_interval
        self.n_applied_intervals = int(np.floor(ratio + 1e-9))
        """Whole intervals the horizon moves per re-plan (the warm start's shift); 0 for t_a < h."""
        if self.n_applied_intervals >= 1 and abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError("applied_horizon", applied_horizon,
                              f"allowed: a whole multiple of control_interval = {control_interval:g} s, "
                              "or less than it")
        self._cold = TranscriptionOptions(**{**asdict(self.transcription), "warm_start": False})
        self.solves: list[dict] = []
        self.plans: list[np.ndarray] = []
        """The planned force at the collocation points (K, d) [N] of the solves ``plan_index``: every
        solve while they fit :data:`PLAN_STATE_VALUES` (then ``plans[i]`` is solve ``i``'s), then
        every ``2^m``-th, as :attr:`plan_states`."""
        self.plan_index: list[int] = []
        """Index in ``solves`` of each of :attr:`plans`."""
        self.plan_states: list[tuple[int, np.ndarray]] = []
        """(solve index, (t [s], x1 [m], x2 [m/s]) at the K+1 mesh times (K+1, 3)) of every
        ``_plan_state_every``-th solve, within :data:`PLAN_STATE_VALUES` (thinned by halves)."""
        self._plan_state_every = 1
        self._table = np.zeros((0, 1))
        self._rti = None

    # ------------------------------------------------------------------ run
    def check(self, scenario) -> None:
        check_model(scenario.belief, scenario.model_tissue)
        if self.estimator == "measurement" and scenario.conventions.measurement != "position_velocity":
            raise ConfigError("estimator", self.estimator,
                              "allowed: 'ekf' when only the position is measured")
        samples_per_interval(self.transcription.control_interval, scenario.conventions.sample_period)
        self._samples_per_replan(scenario.conventions.sample_period)

    def _samples_per_replan(self, dt: float) -> int:
        """t_a / dt as a whole number, or ConfigError naming ``applied_horizon``."""
        ratio = self.applied_horizon / dt
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
            raise ConfigError("applied_horizon", self.applied_horizon,
                              f"allowed: a whole multiple of the sample period {dt:g} s")
        return n

    def reset(self, scenario) -> None:
        self.check(scenario)
        dt = scenario.conventions.sample_period
        self._per = samples_per_interval(self.transcription.control_interval, dt)
        self._n_applied = self._samples_per_replan(dt)  # samples per re-plan
        self._n = scenario.n_samples
        self._reference = scenario.belief_reference  # the task's x_r, the model's u_r
        self._dt = dt
        # one solver per structure, reused by every solve (cold one for the first solve)
        model = scenario.model_tissue  # the belief's law (None: the exponential of scenario.belief)
        self._problem = problem(scenario.belief, scenario.task_weights, self.n_intervals, self.transcription, model)
        self._problem_cold = (
            problem(scenario.belief, scenario.task_weights, self.n_intervals, self._cold, model)
            if self.transcription.warm_start else self._problem
        )
        self._model_problem = self._problem  # the belief's own problem (a subclass may plan on another)
        self._nx = self._problem.nx  # the plan's initial state: (x1, x2, z_1..z_n)
        self._rti = (rti_solver(self._problem, hessian=self.rti_hessian, fallback=self.rti_fallback,
                                qp_solver=self.rti_qp_solver, codegen=self.codegen)
                     if self.mode == "rti" else None)
        # the reference at every collocation point of the run (and a horizon beyond), once per
        # reset and phase: a re-plan at sample k reads rows k//per .. k//per + K - 1 of the
        # table of phase k % per (re-plans on the mesh of t = 0: phase 0 only)
        self._n_mesh = -(-self._n // self._per) + self.n_intervals
        self._ref_tables = {0: self._problem.shared_reference_table(self._reference, self._n_mesh)}
        self._terminal_table = terminal_table(self._reference, self._n, dt, self.prediction_horizon)
        self._uff = feedforward_samples(self.transcription, self._reference, self._n, dt, model)
        self._table = np.zeros((self._n, 1))
        self._next = 0
        self._prev = None
        self._prev_solution = None
        self._prev_k = 0
        self.solves = []
        self.plans = []
        self.plan_index = []
        self.plan_states = []
        self._plan_state_every = 1
        if self.estimator == "ekf":  # the 2-state filter, or the n-state one of a non-exponential belief
            self._kind, self._params, self._state, self._correct = estimator(scenario, self.ekf)  # x(0) = 0, Sec. V
            self._record = EstimatorParams(self._params)
            self._initial = self._state.copy()
        else:
            self._kind = laws.TABLE
            self._record = TableParams()
            self._params = self._record.pack()
            self._state = np.zeros(1)

    def _estimate(self, y) -> np.ndarray:
        """The plan's initial state (x1, x2, z_1..z_n) at this sample.

        ``"ekf"``: the filter's corrected estimate; ``"measurement"``: the measured (x1, x2), and a
        model with internal states (nothing measures them) takes them from the previous plan's
        prediction at this time (:meth:`CollocationProblem.state_at`), the first plan from the
        reference (the tissue at rest at t = 0).
        """
        if self.estimator == "ekf":
            s = self._state.copy()  # the law applies this very correction at this sample
            self._correct(self._params, s, float(y[0]), float(y[1]) if len(y) > 1 else float("nan"))
            return s[:self._nx]  # (x1, x2, z): the n-state filter's estimate of the model's state
        x = np.array([y[0], y[1]], dtype=float)
        pr = self._model_problem
        if pr.n_internal:
            z = (self._plan_ref.mesh[0, pr._state_cols[2:]] if self._prev_solution is None
                 else pr.state_at(self._prev_solution, self._t)[2:])
            x = np.concatenate([x, z])
        return x

    def _plan(self, k: int, t: float, y) -> None:
        """Solve at sample k and write the applied part of the plan into table rows k.. ."""
        pr = self._problem if self._prev is not None else self._problem_cold
        ref = self._ref_window(k)
        self._t, self._plan_ref = t, ref  # the re-plan's time and reference window (for _estimate)
        x0 = self._estimate(y)
        start = None
        if self._prev is not None and self.warm_start != "none":
            # re-plans inside an interval (t_a < h) start from the previous solution as it is
            # (every solver copies its start): no shift to make
            start = pr.shift(self._prev, self.n_applied_intervals) if self.n_applied_intervals else self._prev
            if self.warm_start == "primal":
                start = {"x": start["x"]}
        # RTI: one SQP step from the shifted previous solution; the first plan is solved to tol
        solver = self._rti if (self._rti is not None and start is not None) else pr
        k1 = min(k + self._n_applied, self._n)
        try:
            sol = solver.solve(
                x0, ref, t0=t, x_final=self._terminal_reference(t),
                terminal_weights=self.terminal_weights, input_limit=self.input_limit, start=start,
            )
        except SolverError as exc:
            if not self._continue_plan(k, k1, t, x0, exc):
                raise
            return
        self._prev = sol.raw
        self._prev_solution = sol
        self._prev_k = k
        n_used = -(-(k1 - k) // self._per)  # intervals of the plan applied (the first, for t_a < h)
        u = self._uff[k:k1] + sample_plan(self.transcription, sol.control[:n_used], self._per)[: k1 - k]
        if self.input_limit is not None:  # the bound holds at the collocation points; keep it at every sample
            u = np.clip(u, -self.input_limit, self.input_limit)
        self._table[k:k1, 0] = u
        st = sol.stats
        rec = {"t": float(t), "wall_time": st["wall_time"], "iterations": st["iterations"],
               "status": st["status"], "objective": sol.objective, "warm": start is not None,
               "k": int(k), "x0": tuple(float(v) for v in x0)}
        for key in ("prepare_time", "feedback_time", "qp_time", "cpu_time", "qp_iterations", "qp", "fallback",
                    "method", "sqp_failed"):
            if key in st:
                rec[key] = st[key]
        self._keep_plan(sol)
        self.solves.append(rec)
        self._next = k1

    def _continue_plan(self, k: int, k1: int, t: float, x0, exc: SolverError) -> bool:
        """``replan_fallback``: samples k..k1-1 from the last solved plan (made at sample
        ``_prev_k``), if it covers them; False if it does not (the caller raises ``exc``)."""
        sol = self._prev_solution
        if not self.replan_fallback or sol is None:
            return False
        j0, phase = divmod(k - self._prev_k, self._per)  # the window's interval and offset in that plan
        n_used = -(-(phase + k1 - k) // self._per)
        if j0 + n_used > sol.control.shape[0]:
            return False
        held = sample_plan(self.transcription, sol.control[j0:j0 + n_used], self._per)
        u = self._uff[k:k1] + held[phase:phase + k1 - k]
        if self.input_limit is not None:
            u = np.clip(u, -self.input_limit, self.input_limit)
        self._table[k:k1, 0] = u
        self._prev = None  # the next re-plan starts cold: the warm start's shift assumes one t_a
        self.solves.append({"t": float(t), "wall_time": 0.0, "iterations": 0, "status": exc.status,
                            "objective": float("nan"), "warm": False, "k": int(k),
                            "x0": tuple(float(v) for v in x0), "replan_fallback": True})
        self._next = k1
        return True

    def _keep_plan(self, sol) -> None:
        """Keep this solve's planned force and mesh states if its index is a multiple of the thinning."""
        i = len(self.solves)  # the index this solve gets in ``solves``
        if i % self._plan_state_every:
            return
        self.plans.append(sol.u)
        self.plan_index.append(i)
        self.plan_states.append((i, np.column_stack([sol.t_mesh, sol.x_mesh[:, :2]])))
        if len(self.plan_states) > max(2, PLAN_STATE_VALUES // (3 * (self.n_intervals + 1))):
            # keep every other: the multiples of 2 * every
            self.plan_states = self.plan_states[::2]
            self.plans = self.plans[::2]
            self.plan_index = self.plan_index[::2]
            self._plan_state_every *= 2

    def plan(self, i: int) -> np.ndarray | None:
        """The planned force (K, d) [N] of solve ``i``, or None if it was not kept (:attr:`plan_index`)."""
        if self._plan_state_every == 1:
            return self.plans[i] if 0 <= i < len(self.plans) else None
        j = i // self._plan_state_every
        if i % self._plan_state_every or j >= len(self.plan_index) or self.plan_index[j] != i:
            return None
        return self.plans[j]

    def _ref_window(self, k: int) -> ReferenceWindow:
        """The reference over the horizon from sample k (:meth:`CollocationProblem.reference_samples`)."""
        phase, j = k % self._per, k // self._per
        table = self._ref_tables.get(phase)
        if table is None:
            table = self._ref_tables[phase] = self._problem.shared_reference_table(
                self._reference, self._n_mesh, phase * self._dt)
        return table.window(j, self.n_intervals)

    def _terminal_reference(self, t: float) -> tuple[float, float]:
        """x_r(t + t_p), the target of the terminal cost Phi (the reference rests at 0 after t_f).

        Read from a table of every sample time of the run (one vectorised evaluation per reset:
        at 1-ms re-plans a scalar evaluation per re-plan costs as much as the RTI step).
        """
        k = int(round(t / self._dt))
        if abs(k * self._dt - t) <= 1e-9 * max(1.0, t) and 0 <= k < len(self._terminal_table):
            x1r, x2r = self._terminal_table[k]
            return float(x1r), float(x2r)
        x1r, x2r, _ = self._reference.evaluate(np.array(t + self.prediction_horizon))
        return float(x1r), float(x2r)

    def recorded_problem(self, i: int) -> dict[str, Any]:
        """The arguments of recorded solve ``i`` for :meth:`CollocationProblem.solve` (or an RTI step):
        ``x0``, ``ref`` (the reference window), ``t0``, ``x_final``, ``terminal_weights``, ``input_limit``."""
        rec = self.solves[i]
        return {"x0": rec["x0"], "ref": self._ref_window(rec["k"]), "t0": rec["t"],
                "x_final": self._terminal_reference(rec["t"]), "terminal_weights": self.terminal_weights,
                "input_limit": self.input_limit}

    @property
    def collocation_problem(self):
        """The warm-started :class:`~graspsim.controllers.optimal.transcription.CollocationProblem`
        of the last reset."""
        return self._problem

    def resolve(self, i: int, *, solver: str = "ipopt"):
        """Solve the problem of recorded solve ``i`` again, cold (from the reference), with ``solver``.

        The same x0, reference window and terminal data as the run's solve: the benchmark's
        and the tests' independent check of the warm-started fast solver against cold IPOPT.
        Returns the :class:`~graspsim.controllers.optimal.transcription.CollocationSolution`.
        """
        opts = TranscriptionOptions(**{**asdict(self.transcription), "warm_start": False, "solver": solver,
                                       "codegen": "off"})
        pr = problem(self._problem.tissue, self._problem.weights, self.n_intervals, opts, self._problem.model)
        a = self.recorded_problem(i)
        return pr.solve(a.pop("x0"), a.pop("ref"), **a)

    def act(self, k, t, y) -> float:
        if k == self._next:
            self._plan(k, t, y)
        if self._kind == laws.TABLE_EKF:
            return laws.table_ekf_law(self._params, self._state, self._table[k], y[0], y[1])
        if self._kind == laws.TABLE_EKF_TISSUE:
            return laws.table_ekf_tissue_law(self._params, self._state, self._table[k], y[0], y[1])
        return laws.table_law(self._params, self._state, self._table[k], y[0], y[1])

    def compiled(self, k, t, y) -> CompiledLaw:
        if k != self._next:
            raise RuntimeError(f"MPC re-plans at sample {self._next}, was asked at {k}")
        self._plan(k, t, y)
        return CompiledLaw(self._kind, self._record, self._state, self._table, self._next)

    def trace(self) -> dict[str, np.ndarray]:
        """The plans of the last run and the filter that made their initial states.

        ``plan_time`` (P,) [s]: every solve (the kept force plans are in :attr:`plans`); ``plan_index`` (Q,),
        ``plan_state`` (Q, K+1, 3) (t [s], x1 [m], x2 [m/s]) at the mesh: the kept solves
        (:data:`PLAN_STATE_VALUES`); with the EKF, ``ekf_params`` and ``ekf_initial_state``, from
        which :func:`~graspsim.controllers.estimation.state_ekf.filter_record` replays the estimate of every sample.
        """
        k1 = self.n_intervals + 1
        out = {
            "plan_time": np.array([s["t"] for s in self.solves], dtype=float),
            "plan_index": np.array([i for i, _ in self.plan_states], dtype=np.int64),
            "plan_state": np.array([x for _, x in self.plan_states], dtype=float).reshape(-1, k1, 3),
        }
        if self.estimator == "ekf" and self.solves:
            out["ekf_params"] = self._params.copy()
            out["ekf_initial_state"] = self._initial.copy()
        return out

    def info(self) -> dict[str, Any]:
        walls = np.array([s["wall_time"] for s in self.solves]) if self.solves else np.zeros(0)
        iters = np.array([s["iterations"] for s in self.solves]) if self.solves else np.zeros(0)
        return {
            "name": self.name,
            "prediction_horizon": self.prediction_horizon,
            "applied_horizon": self.applied_horizon,
            "input_limit": self.input_limit,
            "terminal_weights": list(self.terminal_weights),
            "estimator": self.estimator,
            "ekf": asdict(self.ekf) if self.estimator == "ekf" else None,
            "warm_start": self.warm_start,
            "mode": self.mode,
            "rti_hessian": self.rti_hessian if self.mode == "rti" else None,
            "rti_qp_solver": self.rti_qp_solver if self.mode == "rti" else None,
            "codegen": self.codegen,
            "rti_fallbacks": sum(1 for s in self.solves if s.get("fallback")),
            "replan_fallbacks": sum(1 for s in self.solves if s.get("replan_fallback")),
            "transcription": asdict(self.transcription),
            "n_solves": len(self.solves),
            "solve_wall_time": {
                "total": float(walls.sum()),
                "median": float(np.median(walls)) if walls.size else 0.0,
                "p99": float(np.percentile(walls, 99)) if walls.size else 0.0,
            },
            "iterations_total": int(iters.sum()),
            "solves": list(self.solves),
        }


@functools.lru_cache(maxsize=4)  # 3.2 MB each at 200,000 samples; a sweep meets one per task and belief
def terminal_table(reference, n: int, sample_period: float, horizon: float) -> np.ndarray:
    """(n, 2) x_r(t_k + t_p) at every sample k, the end of the horizon of a re-plan at t_k; cached
    per process and read-only (every run of a sweep on one task shares it: ~40 ms a run)."""
    x1r, x2r, _ = reference.evaluate(np.arange(n) * sample_period + horizon)
    table = np.stack([x1r, x2r], axis=1)
    table.flags.writeable = False
    return table


def _variant(name: str, defaults: dict[str, Any], doc: str, base: type | None = None, module: str = __name__) -> type:
    """Register ``name``: ``base`` (:class:`MPC`) with other defaults for some options (a first-class variant).

    Every option of ``base`` stays settable; :mod:`graspsim.controllers.core.options` reads the
    variant's signature, so ``--set`` and the recorded options see its own defaults.
    """
    base = MPC if base is None else base

    def __init__(self, **options: Any) -> None:
        base.__init__(self, **{**defaults, **options})

    __init__.__signature__ = inspect.signature(base.__init__).replace(parameters=[
        p.replace(default=defaults.get(p.name, p.default))
        for p in inspect.signature(base.__init__).parameters.values()])
    __init__.__annotations__ = typing.get_type_hints(base.__init__)  # resolved in base's module
    cls = type(name.upper().replace("-", "_"), (base,), {"__init__": __init__, "__doc__": doc,
                                                          "_DEFAULTS": dict(defaults), "__module__": module})
    return register(name)(cls)


MPCRTI = _variant("mpc_rti", {"mode": "rti", "applied_horizon": 0.001},
                  """MPC at servo rate: real-time iteration (``mode="rti"``) re-planning every 1 ms (1 kHz).""")

MPCFast = _variant("mpc_fast", {"applied_horizon": 0.01},
                   """MPC re-planning every 10 ms, each plan solved to convergence.

                   The paper's MPC applies each plan open loop for t_a = 1 s; re-planning 100x as often
                   from the EKF's estimate closes most of the gap to FLDB under input noise while keeping
                   MPC's advantage under output noise (README, "One controller for the noise plane").""")
