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

from graspsim.controllers.feedback.feedforward import model_input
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


MEMORY_STEP = 1e-3
"""Node spacing [s] of the learned memory's integration along the reference (a tenth of MPC's
10-ms interval; each node-to-node step is Simpson's rule, error O(step^5) per step)."""


def _memory_step(Ea, Em, Eb, rd):
    """integral_a^b e^{-r (b - s)} dE/ds ds over one step of length d (``rd`` = r d), from E at
    a, the midpoint and b: E(b) - e^{-r d} E(a) - r integral_a^b e^{-r (b-s)} E ds, the last by
    Simpson's rule (:class:`MemoryTables`)."""
    e1, eh = np.exp(-rd), np.exp(-0.5 * rd)
    return Eb - e1 * Ea - rd / 6.0 * (e1 * Ea + 4.0 * eh * Em + Eb)


class MemoryTables:
    """Reference windows and feedforward on a QLV model whose fractions are learned (the joint
    EKF with memory), re-planned on the mesh of t = 0.

    The plan's reference state x_r = (x1r, x2r, zeta_r) needs the model's internal states along
    the reference. A memory learned from the jaw's real past is not the reference's: each window
    starts zeta_r at the filter's estimate zeta_hat(t_c) and drives it along x_r over the horizon,
    zeta_ri(t) = e^{-(t - t_c)/tau_i} zeta_hat_i + alpha W_i(t), with
    W_i(t) = integral_{t_c}^t e^{-(t - s)/tau_i} dE/ds ds, E = e^{beta x1r} (the QLV internal rate
    alpha beta e^{beta p} v is alpha dE/ds). So x_r obeys the model's dynamics under
    u_ff = m x1r'' + d x2r + F(x_r) (Eq. 1 with the QLV force), the deviation form's premise, and
    the plan's initial internal deviation is zero. Integrated by parts, each step of W is
    E(b) - e^{-r (b-a)} E(a) - r integral_a^b e^{-r (b-s)} E(s) ds (r = 1/tau_i), the integral by
    Simpson's rule; W runs on nodes :data:`MEMORY_STEP` apart (a linear recursion, scipy's
    ``lfilter``) and reaches each collocation point, mesh point and sample midpoint by one step
    from the node below. u_r is Eq. 5 of the model's alpha, beta, as the other windows'.

    Args:
        reference: the task's reference.
        pr: a collocation problem of the run's structure (``h``, ``tau``, ``K``).
        n_mesh: mesh intervals a window may reach.
        t_mid: the samples' midpoints [s] (clipped to t_final).
        rates: 1/tau_i [1/s] of the basis.
    """

    def __init__(self, reference, pr, n_mesh: int, t_mid: np.ndarray, rates) -> None:
        self.kin = KinematicTables(reference, pr, n_mesh, t_mid)
        tf = reference.spec.t_final
        self.h, self.K = pr.h, pr.K
        self.per_node = max(1, int(round(pr.h / MEMORY_STEP)))
        self.step = step = pr.h / self.per_node
        self.rates = np.asarray(rates, dtype=float)
        n_nodes = (n_mesh + 1) * self.per_node + 1
        tn = np.arange(n_nodes) * step
        self.node_p = reference.evaluate(np.minimum(tn, tf))[0]
        self.node_pm = reference.evaluate(np.minimum(tn[:-1] + 0.5 * step, tf))[0]
        k = np.arange(n_mesh + 1)
        self._queries = {}
        for name, t in (("points", (k[:-1, None] + pr.tau[None, 1:]) * pr.h), ("mesh", k * pr.h),
                        ("mid", np.asarray(t_mid, dtype=float))):
            node = np.minimum(np.floor(t / step + 1e-9).astype(np.int64), n_nodes - 1)
            tq = np.maximum(t - node * step, 0.0)
            pm = reference.evaluate(np.minimum(node * step + 0.5 * tq, tf))[0]
            self._queries[name] = (node, tq, pm)

    def _zeta(self, name: str, sl, t0: float, j0: int, record, zeta0, W) -> np.ndarray:
        """zeta_r (..., n) at the query set ``name``'s entries ``sl`` of a window from node j0 (t0 [s])."""
        node, tq, pm = (q[sl] for q in self._queries[name])
        p = getattr(self.kin, name)[0][sl]
        b, r = record.beta, self.rates
        En, Em, Eq = np.exp(b * self.node_p[node]), np.exp(b * pm), np.exp(b * p)
        dq = tq[..., None] * r
        w = np.exp(-dq) * W[node - j0] + _memory_step(En[..., None], Em[..., None], Eq[..., None], dq)
        t = node * self.step + tq
        return np.exp(-(t - t0)[..., None] * r) * np.asarray(zeta0, float) + record.alpha * w

    def window(self, j: int, model, record, zeta0, k: int, k1: int):
        """The window of intervals j..j+K-1 on (``model`` jaw, ``record`` QLV) from the internal
        states ``zeta0`` [N] at t_c = j h, and u_ff of Eq. 1 at the midpoints of samples k..k1-1.

        Returns (:class:`~graspsim.controllers.optimal.transcription.ReferenceWindow`, u_ff (k1 - k,))."""
        from scipy.signal import lfilter

        K, per = self.K, self.per_node
        j0, j1 = j * per, (j + K) * per
        b, r, dt = record.beta, self.rates, self.step
        En = np.exp(b * self.node_p[j0:j1 + 1])
        Em = np.exp(b * self.node_pm[j0:j1])
        e1 = np.exp(-dt * r)
        inc = _memory_step(En[:-1, None], Em[:, None], En[1:, None], dt * r)
        W = np.zeros((j1 - j0 + 1, r.size))
        for i in range(r.size):  # W_{q+1} = e1_i W_q + inc_q, W_0 = 0
            W[1:, i] = lfilter([1.0], [1.0, -e1[i]], inc[:, i])
        t0 = j * self.h
        cols = []
        for name, sl in (("points", slice(j, j + K)), ("mesh", slice(j, j + K + 1)), ("mid", slice(k, k1))):
            z = self._zeta(name, sl, t0, j0, record, zeta0, W)
            p, v, a = (x[sl] for x in getattr(self.kin, name))
            uff = model_input(p, v, a, z, model.mass, model.damping, record)  # Eq. 1 with the QLV force
            cols.append((p, v, steady_input(p, record.alpha, record.beta), uff, z))
        (pp, vp, urp, ufp, zp), (pm, vm, urm, ufm, zm), (_, _, _, uff, _) = cols
        window = ReferenceWindow(np.concatenate([np.stack([pp, vp, urp, ufp], axis=-1), zp], axis=-1),
                                 np.concatenate([np.stack([pm, vm, urm, ufm], axis=-1), zm], axis=-1))
        return window, uff
