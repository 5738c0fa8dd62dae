"""Adaptive MPC: the MPC of Sec. IV-D on the tissue as it is being learned.

Certainty equivalence at every re-plan. Between re-plans the joint EKF of
:mod:`graspsim.controllers.estimation.identification` (state x1, x2, ln alpha, ln beta [, ln d]) is corrected
with every measurement and predicted under every applied force, by the law
:data:`graspsim.controllers.core.laws.TABLE_IDENT` (the plan's force per sample, as ``mpc``'s
:data:`~graspsim.controllers.core.laws.TABLE_EKF`), on both paths and both backends. At a re-plan
sample t_c the filter's corrected estimate gives

* the initial state x0 = x_hat_{c|c} of the plan (as ``mpc``'s EKF does), and
* the model of the plan: alpha_c, beta_c (and d_c when the filter estimates it) in place of the
  belief's, in the dynamics of Eq. 3, the steady input u_r of Eq. 5 and the feedforward u_ff
  of Eq. 1 along the reference (the plan is u = u_ff + delta on the model it is solved on);
  the task (x_r, the weights with rho resolved on the task, Eq. 25) does not change.

The model's values enter the collocation NLP as parameters: :func:`graspsim.controllers.optimal.transcription.problem`
returns the problem of the same structure bound to the new values (no rebuild, when the
transcription carries the values as NLP parameters; otherwise one build per distinct model,
cached). The filter starts at the belief, so the first plan is ``mpc``'s.

**Memory** (``ekf.relaxation_basis``, e.g. ``mpc-adaptive@ekf.relaxation_basis=[0.1,1,10]``): the
plans are on Fung's QLV (:mod:`graspsim.tissues.qlv`) with the basis' time constants, the filter
is the joint EKF with memory (:mod:`graspsim.controllers.estimation.memory_ekf`), which learns the
fractions g_i instead of alpha, beta, and each plan is on the belief's alpha, beta and the
filter's g_c, from its x_hat_{c|c} = (x1, x2, zeta_1..zeta_n). Its reference windows start the
internal states at the filter's estimate
(:class:`~graspsim.controllers.mpc.model_windows.MemoryTables`). The first plan is on
the belief with no relaxation (g = 0: the exponential law). Re-plans are on the mesh
(``applied_horizon`` a whole multiple of ``control_interval``).

``adapt=False`` keeps the belief's model in every plan (the joint EKF then only gives x0): the
control experiment that isolates what adaptation buys.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

import numpy as np

from graspsim.controllers.core.base import register
from graspsim.controllers.estimation.identification import JointEKFSettings, ident_parameters, joint_ekf_params
from graspsim.controllers.estimation.joint_estimate import JointEKFEstimate
from graspsim.controllers.estimation.memory_ekf import memory_fractions, memory_plant_state
from graspsim.controllers.estimation.state_ekf import EKFSettings
from graspsim.controllers.feedback.feedforward import sample_times
from graspsim.controllers.mpc.model_windows import KinematicTables, MemoryTables
from graspsim.controllers.mpc.nominal import MPC
from graspsim.controllers.optimal.transcription import TranscriptionOptions, problem
from graspsim.errors import ConfigError
from graspsim.tissues.qlv import QLVParams


@register("mpc-adaptive")
class AdaptiveMPC(JointEKFEstimate, MPC):
    """MPC re-planning on the joint EKF's current (alpha, beta [, d]) and state estimate.

    Args:
        ekf: :class:`~graspsim.controllers.estimation.joint_ekf.JointEKFSettings` of the joint EKF.
        adapt: plan on the EKF's parameters (default) or on the belief's (x0 only from the EKF).
        applied_horizon: t_a, the re-plan interval: 10 ms by default (``mpc_fast``'s), not the
            paper's 1 s. A plan applied open loop for 1 s on what the filter knew at its start is
            what keeps the learned model out of the loop (on soft tissue up to 480x the known
            model's J at t_a = 1 s; README, "The comparison map"); ``applied_horizon=1`` is the paper's.

    Every other option is :class:`~graspsim.controllers.mpc.nominal.MPC`'s (``estimator`` is the joint EKF).
    """

    def __init__(self, *, ekf: JointEKFSettings = JointEKFSettings(), adapt: bool = True,
                 prediction_horizon: float = 1.0, applied_horizon: float = 0.01, control_interval: float = 0.01,
                 control: str = "hold", feedforward: bool = True, input_limit: float | None = None,
                 terminal_weights: tuple[float, float] = (0.0, 0.0), warm_start: str = "primal_dual",
                 degree: int = 3, scheme: str = "radau", tol: float = 1e-10, max_iter: int = 500,
                 solver: str = "fatrop") -> None:
        if not isinstance(ekf, JointEKFSettings):
            raise ConfigError("ekf", ekf, "allowed: a JointEKFSettings")
        if not isinstance(adapt, bool):
            raise ConfigError("adapt", adapt, "allowed: true or false")
        self._plan_options = dict(prediction_horizon=prediction_horizon, applied_horizon=applied_horizon,
                                  control_interval=control_interval, control=control, feedforward=feedforward,
                                  input_limit=input_limit, terminal_weights=terminal_weights,
                                  warm_start=warm_start, degree=degree, scheme=scheme, tol=tol,
                                  max_iter=max_iter, solver=solver, mode="converged")
        MPC.__init__(self, estimator="ekf", ekf=EKFSettings(), **self._plan_options)
        self.joint_ekf = ekf  # the joint EKF's settings (``self.ekf``, MPC's state-only EKF, is unused)
        self.adapt = adapt
        self._estimator_params = np.zeros(0)
        self._initial = np.zeros(0)

    def known_model_twin(self) -> MPC:
        """``mpc`` with this controller's plan options (the same re-plan interval, horizon, solver)
        and the state EKF of the joint EKF's settings, using the velocity where it is measured:
        the joint EKF with learning off (``tests/test_estimators.py`` checks the two equal), on
        any believed tissue model (a QLV truth too)."""
        return MPC(estimator="ekf", ekf=self.joint_ekf.state_filter(), **self._plan_options)

    @property
    def memory(self) -> tuple[float, ...]:
        """The time constants [s] of the learned relaxation (empty: no memory)."""
        return self.joint_ekf.relaxation_basis

    def memory_belief(self, tissue) -> QLVParams | None:
        """The model the plans start on with memory: QLV on the basis, the belief's alpha, beta and
        no relaxation (g = 0, the exponential law); None without memory."""
        if not self.memory:
            return None
        return QLVParams(alpha=tissue.alpha, beta=tissue.beta, g=(0.0,) * len(self.memory), tau=self.memory)

    def check(self, scenario) -> None:
        super().check(scenario)
        if scenario.model_tissue is not None and scenario.model_tissue != self.memory_belief(scenario.belief):
            raise ConfigError("model_tissue", scenario.belief_record.model,
                              "allowed: the exponential model for mpc-adaptive (the joint EKF learns its alpha, beta; "
                              "ekf.relaxation_basis adds a learned relaxation)")
        if self.memory:
            per = self._plan_options["applied_horizon"] / self._plan_options["control_interval"]
            if abs(per - round(per)) > 1e-9 * max(1.0, per) or round(per) < 1:
                raise ConfigError("applied_horizon", self._plan_options["applied_horizon"],
                                  "allowed with ekf.relaxation_basis: a whole multiple of control_interval "
                                  f"({self._plan_options['control_interval']:g} s; the re-plans on the mesh)")
        joint_ekf_params(scenario, self.joint_ekf)  # refuses bad settings before any work

    def reset(self, scenario) -> None:
        memory = self.memory_belief(scenario.belief)
        if memory is not None:  # MPC's problems, tables and feedforward on the QLV belief of the basis
            scenario = replace(scenario, model_tissue=memory)
        super().reset(scenario)
        self._memory0 = self._model_record = memory
        self._cur_reference = None
        self._joint_reset(scenario)
        self._belief = scenario.belief
        self._weights = scenario.task_weights
        self._t_mid = np.minimum(sample_times(self._n, self._dt), self._reference.spec.t_final)
        self._model = self._belief
        # the built structures of this run (warm and cold options): every re-plan binds one to the
        # estimate (the weights' rho is resolved on the task, so the structure is the belief's)
        self._cores = {}
        self._kin = KinematicTables(self._reference, self._problem, self._n_mesh, self._t_mid)
        self._mem = (MemoryTables(self._reference, self._problem, self._n_mesh, self._t_mid,
                                  [1.0 / t for t in self.memory]) if memory is not None else None)
        self._mem_window = None

    # ------------------------------------------------------------------ the re-plan's model
    def _update_model(self, k: int, y) -> None:
        """Bind the plan's problem, reference window and feedforward to the estimate at sample k."""
        s = self._corrected(y)
        if self.adapt:
            a, b, d = ident_parameters(self._params, s)
            self._model = replace(self._belief, alpha=float(a), beta=float(b), damping=float(d))
            if self._memory0 is not None:
                g = tuple(float(v) for v in memory_fractions(self._params, s))
                self._model_record = replace(self._memory0, alpha=float(a), beta=float(b), g=g)
        model = self._model
        self._cur_reference = replace(self._reference, model=model)
        self._problem = self._bound(model, self.transcription)
        if self._prev is None:  # the cold solver only makes the first plan
            self._problem_cold = (self._bound(model, self._cold) if self.transcription.warm_start
                                  else self._problem)
        k1 = min(k + self._n_applied, self._n)
        if self._mem is not None:  # the window from the filter's internal states; u_ff with them
            self._mem_window, uff = self._mem.window(k // self._per, model, self._model_record,
                                                     memory_plant_state(self._params, s)[2:], k, k1)
            if self.transcription.feedforward:
                self._uff[k:k1] = uff
        elif self.transcription.feedforward:  # Eq. 1 on the model: feedforward_force(self._cur_reference, t_mid)
            self._uff[k:k1] = self._kin.feedforward(k, k1, model)

    def _estimate(self, y, ref=None) -> np.ndarray:
        return self._joint_estimate(y)

    def _bound(self, model, options: TranscriptionOptions):
        """The collocation problem on ``model``: this run's built structure for ``options`` re-bound
        to the model's values (``CollocationProblem.bind``: no rebuild, no cache lookup per re-plan)."""
        core = self._cores.get(options)
        if core is None:
            core = self._cores[options] = problem(self._belief, self._weights, self.n_intervals, options,
                                                  self._memory0)
        if self._memory0 is not None:
            return core.bind(model, self._model_record)
        return core if model == self._belief else core.bind(model)

    def _ref_window(self, k: int):
        """The reference over the horizon from sample k with u_r (Eq. 5), u_ff (Eq. 1) of the current model.

        On the mesh of t = 0 (phase 0) from the run's kinematic tables, as ``mpc``'s windows are
        read from its table; other phases (t_a < h) sampled at k dt.
        """
        if getattr(self, "_cur_reference", None) is None:
            return super()._ref_window(k)
        if self._mem_window is not None:
            return self._mem_window
        phase, j = k % self._per, k // self._per
        if phase:
            return self._problem.reference_samples(self._cur_reference, k * self._dt)
        return self._kin.window(j, self.n_intervals, self._model)

    def _plan(self, k: int, t: float, y) -> None:
        self._update_model(k, y)  # before MPC's _plan picks the problem and the reference window
        super()._plan(k, t, y)
        m = self._model
        self.solves[-1]["model"] = {"alpha": m.alpha, "beta": m.beta, "damping": m.damping}
        if self._memory0 is not None:
            self.solves[-1]["relaxation"] = list(self._model_record.g)

    def resolve(self, i: int, *, solver: str = "ipopt"):
        """Solve recorded problem ``i`` again, cold, on the model it was solved on (see :meth:`MPC.resolve`)."""
        rec = self.solves[i]
        model = replace(self._belief, **rec["model"])
        ref = replace(self._reference, model=model)
        opts = TranscriptionOptions(**{**asdict(self.transcription), "warm_start": False, "solver": solver,
                                       "codegen": "off"})
        if self._memory0 is not None:  # the window from the internal states the plan started from
            record = replace(self._memory0, alpha=model.alpha, beta=model.beta, g=tuple(rec["relaxation"]))
            pr = problem(model, self._weights, self.n_intervals, opts, record)
            k = rec["k"]
            window, _ = self._mem.window(k // self._per, model, record, rec["x0"][2:], k, k + 1)
        else:
            pr = problem(model, self._weights, self.n_intervals, opts)
            window = pr.reference_samples(ref, rec["k"] * self._dt)
        return pr.solve(rec["x0"], window, t0=rec["t"],
                        x_final=self._terminal_reference(rec["t"]), terminal_weights=self.terminal_weights,
                        input_limit=self.input_limit)

    def act(self, k, t, y) -> float:
        if k == self._next:
            self._plan(k, t, y)
        return self._joint_act(k, y)

    def trace(self) -> dict[str, np.ndarray]:
        k1 = self.n_intervals + 1
        out = {
            "plan_time": np.array([s["t"] for s in self.solves], dtype=float),
            "plan_index": np.array([i for i, _ in self.plan_states], dtype=np.int64),
            "plan_state": np.array([x for _, x in self.plan_states], dtype=float).reshape(-1, k1, 3),
        }
        return self._joint_trace(out)

    def info(self) -> dict[str, Any]:
        out = super().info()
        out["adapt"] = self.adapt
        return self._joint_info(out)
