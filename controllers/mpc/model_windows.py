"""Reference windows and feedforward of a re-plan on a model that changes from plan to plan.

An MPC that plans on a learned model (``mpc-adaptive``, ``mpc-robust`` with ``adapt``) needs at
each re-plan the reference over the horizon with the model's u_r (Eq. 5) and u_ff (Eq. 1), and
the feedforward u_ff of Eq. 1 at the applied samples' midpoints. The kinematics x1r, x2r, x1r''
do not depend on the model, so :class:`KinematicTables` samples them once per run: at the
samples' midpoints (the feedforward) and at the collocation points and mesh of the re-plans on
the mesh of t = 0 (the windows); a re-plan evaluates only Eq. 5 and Eq. 1 on its model
(:func:`~graspsim.tissues.exponential.steady_input`,
:func:`~graspsim.tissues.exponential.inverse_dynamics`). These equal the
model's :meth:`CollocationProblem.reference_table` windows and
:func:`~graspsim.controllers.feedback.feedforward.feedforward_force` to round-off (``tests/test_mpc_adaptive.py``).
"""

from __future__ import annotations

import numpy as np

from graspsim.controllers.optimal.transcription import ReferenceWindow
from graspsim.tissues.exponential import inverse_dynamics, steady_input


class KinematicTables:
    """x1r, x2r, x1r'' of one run, at the samples' midpoints and on the re-plan mesh of phase 0.

    Args:
        reference: the task's reference (its ``evaluate(t)`` gives x1r, x2r, x1r'').
        pr: a collocation problem of the run's structure (its mesh step ``h`` and points ``tau``).
        n_mesh: mesh intervals a window may reach (the run's, as ``MPC._n_mesh``).
        t_mid: the samples' midpoints [s] (clipped to t_final).
    """

    def __init__(self, reference, pr, n_mesh: int, t_mid: np.ndarray) -> None:
        tf = reference.spec.t_final
        k = np.arange(n_mesh + 1)
        self.mid = reference.evaluate(t_mid)
        self.points = reference.evaluate(np.minimum((k[:-1, None] + pr.tau[None, 1:]) * pr.h, tf))
        self.mesh = reference.evaluate(np.minimum(k * pr.h, tf))

    @staticmethod
    def _columns(kin, sl, model) -> np.ndarray:
        p, v, a = (x[sl] for x in kin)
        return np.stack([p, v, steady_input(p, model.alpha, model.beta),
                         inverse_dynamics(p, v, a, model.mass, model.damping, model.alpha, model.beta)], axis=-1)

    def window(self, j: int, n_intervals: int, model) -> ReferenceWindow:
        """The window of intervals j..j+K-1 (a re-plan on the mesh of t = 0) on ``model``."""
        return ReferenceWindow(self._columns(self.points, slice(j, j + n_intervals), model),
                               self._columns(self.mesh, slice(j, j + n_intervals + 1), model))

    def feedforward(self, k: int, k1: int, model) -> np.ndarray:
        """u_ff of Eq. 1 on ``model`` at the midpoints of samples k..k1-1 [N]."""
        p, v, a = (x[k:k1] for x in self.mid)
        return inverse_dynamics(p, v, a, model.mass, model.damping, model.alpha, model.beta)
