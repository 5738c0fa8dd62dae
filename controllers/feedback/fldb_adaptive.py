"""Adaptive FLDB: feedback linearization + deadbeat on the tissue as it is being learned.

Certainty equivalence: at every sample t_k the online estimator of
:mod:`graspsim.controllers.estimation.identification` (the joint EKF or the grid RLS) is corrected with the
measurement y_k, and Eq. 8 is evaluated with its current estimate (alpha_k, beta_k, d_k) in
place of the model's,

    u_k = m (a1 x1 + a2 x2 + a3 r_k) + d_k x2 + alpha_k (e^{beta_k x1} - 1)         (Eq. 8, 11)

then the estimator is predicted under u_k. (x1, x2) is the measurement (as in ``fldb``) or, with
``state_feedback="estimate"``, the joint EKF's x_hat_{k|k} (which also runs FLDB on a
position-only sensor). The deadbeat coefficients a1, a2, a3 are Eq. 11's for ``settling_time``;
m is the model's. The estimator starts at the model, so at k = 0 the law is ``fldb``'s.

An optional probe (:class:`~graspsim.controllers.estimation.probe.ProbeSettings`) is added to the
reference r_k or to the command u_k, to make beta observable during the hold.

The law is :func:`graspsim.controllers.core.laws.fldb_adaptive_law` on both paths (plain and compiled)
and both backends. Layout handed to it: ``params = (m, a1, a2, a3, 0, state_feedback, 0, 0,
*estimator params)``, state = the estimator's state, row = (r_k + reference probe, input probe).
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import FLDBAdaptiveParams
from graspsim.controllers.estimation.identification import (
    JointEKFSettings,
    RLSSettings,
    estimate_report,
    estimator_arrays,
)
from graspsim.controllers.estimation.probe import ProbeSettings
from graspsim.controllers.estimation.registry import require_estimator
from graspsim.controllers.feedback.fldb import deadbeat_coefficients
from graspsim.errors import ConfigError, require_choice, require_positive

STATE_FEEDBACK = ("measurement", "estimate")


@register("fldb-adaptive")
class AdaptiveFLDB(Controller):
    """Eq. 8 with the online estimates of alpha, beta (and d): certainty-equivalence adaptive FLDB."""

    has_compiled = True

    def __init__(
        self,
        *,
        settling_time: float = 0.1,
        estimator: str = "joint_ekf",
        ekf: JointEKFSettings = JointEKFSettings(),
        rls: RLSSettings = RLSSettings(),
        probe: ProbeSettings = ProbeSettings(),
        state_feedback: str = "measurement",
    ):
        """
        Args:
            settling_time: ts of Eq. 11 in [s] (Sec. V: 0.1 s).
            estimator: ``"joint_ekf"`` or ``"rls"`` (grid RLS with forgetting;
                :mod:`graspsim.controllers.estimation.registry`).
            ekf: settings of the joint EKF.
            rls: settings of the RLS.
            probe: optional probing signal on the reference or the input.
            state_feedback: ``"measurement"`` (as ``fldb``) or ``"estimate"`` (the EKF's state).
        """
        require_positive("settling_time", settling_time)
        require_estimator("fldb-adaptive", estimator)
        records = (("ekf", ekf, JointEKFSettings), ("rls", rls, RLSSettings), ("probe", probe, ProbeSettings))
        for name, value, cls in records:
            if not isinstance(value, cls):
                raise ConfigError(name, value, f"allowed: a {cls.__name__}")
        if ekf.relaxation_basis:
            raise ConfigError("ekf.relaxation_basis", list(ekf.relaxation_basis),
                              "allowed: () for fldb-adaptive (Eq. 8 inverts the exponential law; "
                              "mpc-adaptive learns a relaxation)")
        require_choice("state_feedback", state_feedback, STATE_FEEDBACK)
        if state_feedback == "estimate" and estimator != "joint_ekf":
            raise ConfigError("state_feedback", state_feedback,
                              'allowed: "measurement" with estimator="rls" (the RLS estimates no state)')
        self.settling_time = float(settling_time)
        self.estimator = estimator
        self.ekf = ekf
        self.rls = rls
        self.probe = probe
        self.state_feedback = state_feedback
        self._record = FLDBAdaptiveParams(*np.zeros(5))
        self._params = self._record.pack()
        self._state = np.zeros(1)
        self._table = np.zeros((0, 2))
        self._estimator_params = np.zeros(0)
        self._initial = np.zeros(0)

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """(a1, a2, a3) of Eq. 11."""
        return deadbeat_coefficients(self.settling_time)

    def known_model_twin(self) -> Controller:
        """Learning off, the same information: with the measured state fed back, ``fldb`` at the
        same settling time (Eq. 8 on the model; the estimator's only job was the parameters);
        with the EKF's state, this controller with the joint EKF's learning off and no probe."""
        if self.state_feedback == "measurement":
            from graspsim.controllers.feedback.fldb import FLDB

            return FLDB(settling_time=self.settling_time)
        return AdaptiveFLDB(settling_time=self.settling_time, estimator="joint_ekf", ekf=replace(self.ekf, learn=False),
                            state_feedback=self.state_feedback)

    def check(self, scenario) -> None:
        conv = scenario.conventions
        if conv.measurement != "position_velocity" and self.state_feedback == "measurement":
            raise ConfigError("measurement", conv.measurement,
                              'allowed: "position_velocity" for fldb-adaptive with state_feedback="measurement" '
                              '(Eq. 8 feeds back x2); or state_feedback="estimate" with the EKF')
        estimator_arrays(self.estimator, scenario, ekf=self.ekf, rls=self.rls)  # refuses bad settings
        if scenario.model_tissue is not None:  # it learns alpha, beta of the exponential law
            raise ConfigError("--model-tissue", scenario.model_tissue.model,
                              "allowed: exponential for fldb-adaptive (it identifies alpha, beta of Eq. 1)")

    def reset(self, scenario) -> None:
        self.check(scenario)
        n = scenario.n_samples
        dt = scenario.conventions.sample_period
        t = np.arange(n) * dt
        probe = self.probe.samples(t, scenario.reference_spec)
        r = scenario.reference_samples().x1r[:n].copy()
        up = np.zeros(n)
        if self.probe.signal == "reference":
            r += probe
        elif self.probe.signal == "input":
            up = probe
        self._table = np.ascontiguousarray(np.column_stack([r, up]))
        ep, s0 = estimator_arrays(self.estimator, scenario, ekf=self.ekf, rls=self.rls)
        self._estimator_params = ep
        self._initial = s0
        m = scenario.belief.mass  # the model, never the plant (presets)
        a1, a2, a3 = self.coefficients
        self._record = FLDBAdaptiveParams(m=m, a1=a1, a2=a2, a3=a3,
                                          state_feedback=1.0 if self.state_feedback == "estimate" else 0.0,
                                          estimator=ep)
        self._params = self._record.pack()
        self._state = s0.copy()

    def act(self, k, t, y) -> float:
        return laws.fldb_adaptive_law(self._params, self._state, self._table[k], float(y[0]), float(y[1]))

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(laws.FLDB_ADAPTIVE, self._record, self._state, self._table, self._table.shape[0])

    @property
    def estimator_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(params, initial state) of the estimator of the last reset: for :func:`identification.replay`."""
        return self._estimator_params.copy(), self._initial.copy()

    def info(self) -> dict:
        a1, a2, a3 = self.coefficients
        out = {"name": self.name, "settling_time": self.settling_time, "a1": a1, "a2": a2, "a3": a3,
               "estimator": self.estimator, "state_feedback": self.state_feedback,
               "settings": asdict(self.ekf if self.estimator == "joint_ekf" else self.rls), "probe": asdict(self.probe)}
        if self._estimator_params.size:
            out["estimates"] = estimate_report(self._estimator_params, self._state, self.estimator)
        return out

    def trace(self) -> dict[str, np.ndarray]:
        """The estimator's arrays, to replay it over the run (:func:`identification.replay`)."""
        if not self._estimator_params.size:
            return {}
        return {"estimator_params": self._estimator_params.copy(), "estimator_initial": self._initial.copy()}
