"""The joint EKF as an MPC's state estimator: one component for ``mpc-adaptive`` and ``mpc-robust``.

The joint EKF of :mod:`graspsim.controllers.estimation.identification` (state x1, x2, ln alpha, ln beta
[, ln d]) runs at every sample in both loops through the law
:data:`graspsim.controllers.core.laws.TABLE_IDENT`: corrected with the measurement, predicted under
the applied force (the plan's, per sample). At a re-plan sample its corrected estimate
x_hat_{c|c} gives the plan's initial state; ``mpc-adaptive`` also plans on its (alpha, beta [, d]).

Why a plan on a fixed model wants it: the state EKF of ``mpc`` predicts with the belief's force
law, so on tissue softer than believed it explains the missing force by a velocity
(x_hat2 ~ -1.4 m/s during the hold at 0.57x the belief's alpha, beta), and every plan starts from
a state the jaw is not in. The joint filter lets the force law's parameters move instead.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from graspsim.controllers.core import laws
from graspsim.controllers.core.lawparams import EstimatorParams
from graspsim.controllers.estimation.identification import (
    KIND_MEMORY,
    JointEKFSettings,
    estimate_report,
    ident_correct,
    joint_ekf_params,
)
from graspsim.controllers.estimation.memory_ekf import memory_plant_state


class JointEKFEstimate:
    """Mixin for an :class:`~graspsim.controllers.mpc.nominal.MPC`: the joint EKF in place of the state EKF.

    The host calls :meth:`_joint_reset` in its ``reset`` (after ``MPC.reset``) and sets
    ``self.joint_ekf`` (:class:`JointEKFSettings`); :meth:`_joint_estimate` is the plan's x0.
    """

    joint_ekf: JointEKFSettings

    def _joint_reset(self, scenario) -> None:
        self._kind = laws.TABLE_IDENT
        ep, s0 = joint_ekf_params(scenario, self.joint_ekf)
        self._params, self._state = np.ascontiguousarray(ep), s0.copy()
        self._record = EstimatorParams(self._params)
        self._estimator_params, self._initial = ep.copy(), s0.copy()

    def _corrected(self, y) -> np.ndarray:
        """The joint EKF's state corrected by y at this sample (a copy: the law applies this very correction)."""
        s = self._state.copy()
        y2 = float(y[1]) if len(y) > 1 else float("nan")
        ident_correct(self._params, s, float(y[0]), y2)
        return s

    def _joint_estimate(self, y) -> np.ndarray:
        """x_hat_{c|c} = (x1, x2), the plan's initial state; with memory (x1, x2, zeta_1..zeta_n)."""
        s = self._corrected(y)
        return memory_plant_state(self._params, s) if self._params[0] == KIND_MEMORY else s[:2].copy()

    def _joint_act(self, k, y) -> float:
        return laws.table_ident_law(self._params, self._state, self._table[k], float(y[0]), float(y[1]))

    @property
    def estimator_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(params, initial state) of the joint EKF of the last reset: for :func:`identification.replay`."""
        return self._estimator_params.copy(), self._initial.copy()

    def _joint_trace(self, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self._estimator_params.size:
            out["estimator_params"] = self._estimator_params.copy()
            out["estimator_initial"] = self._initial.copy()
        return out

    def _joint_info(self, out: dict[str, Any]) -> dict[str, Any]:
        out["estimator"] = "joint_ekf"
        out["ekf"] = asdict(self.joint_ekf)
        if self._estimator_params.size:
            out["estimates"] = estimate_report(self._params, self._state, "joint_ekf")
        return out
