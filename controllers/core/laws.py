"""Scalar control laws shared by the plain loop and the compiled loop.

Every function here is plain Python on floats and 1-D float64 arrays, marked
``register_jitable``: the plain path calls them as they are, and
:mod:`graspsim.fastloop` compiles these very functions with numba. :data:`LAWS` is the one table of them.

``params`` is the packed array of the law's typed record (:mod:`graspsim.controllers.core.lawparams`),
read by the record's field offsets (``params[PID_AT.kp]``): :data:`LAWS` names each kind's
function and record, and :class:`graspsim.controllers.core.base.CompiledLaw` refuses any other.

The compiled loop (:mod:`graspsim.fastloop`) is compiled once per plant and law kind, and calls its
one law directly: a loop compiles only the law it runs. The three light laws (table, PID, FLDB) are
inlined into it, whose few operations per sample would otherwise pay a call. The laws that run an
estimator (an EKF, the joint EKF, the grid RLS) are compiled once per process as functions and
called: numba types an ``inline="always"`` callee again at every call site, so inlining them (and
the tissue models under them) into every plant's loop would compile them again for each plant,
with the same numbers (the calls change no floating-point operation) and no measurable loss per
sample beside the estimator's own work.
"""

from __future__ import annotations

from numba.extending import register_jitable

from graspsim.controllers.core.lawparams import (
    FLDB_ADAPTIVE_AT,
    FLDB_AT,
    FLDB_TISSUE_AT,
    PID_AT,
    EstimatorParams,
    FLDBAdaptiveParams,
    FLDBParams,
    FLDBTissueParams,
    LinearPolicyParams,
    PIDParams,
    TableParams,
)
from graspsim.controllers.estimation.identification import ident_correct, ident_parameters, ident_predict, ident_state
from graspsim.controllers.estimation.state_ekf import ekf_correct, ekf_n_correct, ekf_n_predict, ekf_predict
from graspsim.controllers.policy.linear import linear_policy_law
from graspsim.tissues import dispatch
from graspsim.tissues.exponential import inverse_dynamics

TABLE = 0
"""u_k = table[k, 0]: feedforward, optimal open loop, one MPC plan."""
PID = 1
"""PID on the position error (:mod:`graspsim.controllers.feedback.pid`)."""
FLDB = 2
"""Feedback linearization + deadbeat, Eq. 8 (:mod:`graspsim.controllers.feedback.fldb`)."""
TABLE_EKF = 3
"""u_k = table[k, 0] while an EKF (:mod:`graspsim.controllers.estimation.state_ekf`) tracks the state:
MPC with estimator="ekf"."""
FLDB_ADAPTIVE = 4
"""Eq. 8 with the current estimates of an online estimator (:mod:`graspsim.controllers.feedback.fldb_adaptive`)."""
FLDB_TISSUE = 5
"""FLDB on any believed tissue model, with an open-loop observer of its internal states (:func:`fldb_tissue_law`)."""
TABLE_EKF_TISSUE = 6
"""TABLE_EKF with the n-state EKF of any believed tissue model (:func:`table_ekf_tissue_law`)."""
TABLE_IDENT = 7
"""u_k = table[k, 0] while an online estimator of the state and the tissue runs: ``mpc-adaptive``."""
LINEAR_POLICY = 8
"""A linear policy on the observation, held over each control period (:mod:`graspsim.controllers.policy.linear`)."""


@register_jitable(inline="always")
def table_law(params, state, row, y1, y2):
    """The planned force of this sample, in [N]."""
    return row[0]


@register_jitable(inline="always")
def pid_law(params, state, row, y1, y2):
    """PID on the position error; see :mod:`graspsim.controllers.feedback.pid` for params and state layout.

    params = a packed :class:`~graspsim.controllers.core.lawparams.PIDParams`;
    state  = (integral, previous y1, filtered derivative, started)
    row    = (x1r, x2r)
    """
    kp, ki, kd, dt = params[PID_AT.kp], params[PID_AT.ki], params[PID_AT.kd], params[PID_AT.dt]
    mode, fa = params[PID_AT.derivative_mode], params[PID_AT.filter_alpha]
    aw, umax = params[PID_AT.anti_windup], params[PID_AT.u_max]
    e = row[0] - y1
    if mode == 0.0:
        # derivative of the error from the measured velocity: e' = x2r - y2
        de = row[1] - y2
    else:
        # derivative on the measurement by backward difference (zero on the first sample)
        dy = 0.0 if state[3] == 0.0 else (y1 - state[1]) * params[PID_AT.inv_dt]
        de = row[1] - dy
    # first-order low-pass on the derivative; fa = 0 is no filter
    state[2] = fa * state[2] + (1.0 - fa) * de if state[3] != 0.0 else de
    u_unsat = kp * e + ki * state[0] + kd * state[2]
    # conditional integration: stop integrating while saturated and the error drives further out
    if aw == 0.0 or (abs(u_unsat) < umax or e * u_unsat < 0.0):
        state[0] += e * dt
    state[1] = y1
    state[3] = 1.0
    return u_unsat


@register_jitable(inline="always")
def fldb_law(params, state, row, y1, y2):
    """Eq. 8: u = m (a1 x1 + a2 x2 + a3 r) + d x2 + alpha exp(beta x1) - alpha.

    params = a packed :class:`~graspsim.controllers.core.lawparams.FLDBParams`; row = (r,)
    """
    m, d, alpha, beta = params[FLDB_AT.m], params[FLDB_AT.d], params[FLDB_AT.alpha], params[FLDB_AT.beta]
    a1, a2, a3 = params[FLDB_AT.a1], params[FLDB_AT.a2], params[FLDB_AT.a3]
    v = a1 * y1 + a2 * y2 + a3 * row[0]
    return inverse_dynamics(y1, y2, v, m, d, alpha, beta)


@register_jitable
def table_ekf_law(params, state, row, y1, y2):
    """The planned force, with the EKF corrected by y1 and predicted under that force.

    params: a packed :class:`~graspsim.controllers.core.lawparams.EstimatorParams`, the filter's array of
    :mod:`graspsim.controllers.estimation.state_ekf` (the record's one field, at offset 0); state: the filter's.
    """
    ekf_correct(params, state, y1, y2)
    u = row[0]
    ekf_predict(params, state, u)
    return u


@register_jitable
def fldb_adaptive_law(params, state, row, y1, y2):
    """Eq. 8 by certainty equivalence: the estimator corrected by y, the law on its (alpha, beta, d).

    params = a packed :class:`~graspsim.controllers.core.lawparams.FLDBAdaptiveParams`, whose
    state_feedback 1 feeds back the estimator's state (x1, x2) and 0 the measurement;
    state = the estimator's state (:mod:`graspsim.controllers.estimation.identification`);
    row = (r + reference probe, input probe [N]). The estimator is then predicted under the
    commanded force, probe included.
    """
    ep = params[FLDB_ADAPTIVE_AT.estimator:]
    ident_correct(ep, state, y1, y2)
    a, b, d = ident_parameters(ep, state)
    x1, x2 = y1, y2
    if params[FLDB_ADAPTIVE_AT.state_feedback] > 0.5:
        x1, x2 = ident_state(ep, state, y1, y2)
    v = params[FLDB_ADAPTIVE_AT.a1] * x1 + params[FLDB_ADAPTIVE_AT.a2] * x2 + params[FLDB_ADAPTIVE_AT.a3] * row[0]
    u = inverse_dynamics(x1, x2, v, params[FLDB_ADAPTIVE_AT.m], d, a, b) + row[1]
    ident_predict(ep, state, u)
    return u


@register_jitable
def fldb_tissue_law(params, state, row, y1, y2):
    """Eq. 8 on any tissue model: u = m (a1 x1 + a2 x2 + a3 r) + d x2 + F(x1, x2, z_hat).

    params = a packed :class:`~graspsim.controllers.core.lawparams.FLDBTissueParams` (model of
    :data:`graspsim.tissues.dispatch.INDEXED`, nx = 2 + n, prm its packed values); state = (z_hat (n), x (nx),
    RK4 work (5 nx)); row = (r,). z_hat, the model's internal states, is an open-loop observer
    of the tissue's memory: after the force is chosen, one RK4 step of the model's n-state
    plant from (y1, y2, z_hat) under the applied force (limited to +-peak) over the sample
    period gives the next z_hat (:func:`graspsim.tissues.dispatch.rk4_step`, the plant's source).
    """
    at = FLDB_TISSUE_AT
    m, d, a1, a2, a3 = params[at.m], params[at.d], params[at.a1], params[at.a2], params[at.a3]
    umax, dt, model = params[at.peak_force], params[at.dt], params[at.model]
    nx = int(params[at.nx])
    n = nx - 2
    prm = params[at.tissue:]
    v = a1 * y1 + a2 * y2 + a3 * row[0]
    u = m * v + d * y2 + dispatch.force(model, y1, y2, state[0:n], prm)
    if n > 0:
        x = state[n:n + nx]
        x[0] = y1
        x[1] = y2
        for i in range(n):
            x[2 + i] = state[i]
        ua = min(max(u, -umax), umax)
        dispatch.rk4_step(model, nx, x, ua, dt, m, d, prm, state[n + nx:n + 6 * nx])
        for i in range(n):
            state[i] = x[2 + i]
    return u


@register_jitable
def table_ekf_tissue_law(params, state, row, y1, y2):
    """The planned force, with the n-state EKF corrected by y1 and predicted under that force."""
    ekf_n_correct(params, state, y1, y2)
    u = row[0]
    ekf_n_predict(params, state, u)
    return u


@register_jitable
def table_ident_law(params, state, row, y1, y2):
    """The planned force, with the online estimator (the joint EKF) corrected by y and predicted under it.

    params: a packed :class:`~graspsim.controllers.core.lawparams.EstimatorParams` (the estimator's array of
    :mod:`graspsim.controllers.estimation.identification`); state: the estimator's.
    """
    ident_correct(params, state, y1, y2)
    u = row[0]
    ident_predict(params, state, u)
    return u


LAWS = {
    TABLE: ("TABLE", table_law, TableParams),
    PID: ("PID", pid_law, PIDParams),
    FLDB: ("FLDB", fldb_law, FLDBParams),
    TABLE_EKF: ("TABLE_EKF", table_ekf_law, EstimatorParams),
    FLDB_ADAPTIVE: ("FLDB_ADAPTIVE", fldb_adaptive_law, FLDBAdaptiveParams),
    FLDB_TISSUE: ("FLDB_TISSUE", fldb_tissue_law, FLDBTissueParams),
    TABLE_EKF_TISSUE: ("TABLE_EKF_TISSUE", table_ekf_tissue_law, EstimatorParams),
    TABLE_IDENT: ("TABLE_IDENT", table_ident_law, EstimatorParams),
    LINEAR_POLICY: ("LINEAR_POLICY", linear_policy_law, LinearPolicyParams),
}
"""Every law kind :func:`evaluate` knows: (name, function, parameter record type)."""

KINDS = {k: v[0] for k, v in LAWS.items()}
"""Every law kind :func:`evaluate` knows, by number."""

ALLOWED_KINDS = "allowed: " + ", ".join(f"{k} ({v})" for k, v in KINDS.items())

UNKNOWN_KIND = "unknown law kind; " + ALLOWED_KINDS
"""The error of :func:`evaluate` and of :func:`graspsim.fastloop.segment` (the runner names the
offending kind and the controller before the loop starts, :func:`graspsim.runner.run`)."""


def evaluate(kind, params, state, row, y1, y2):
    """The law ``kind`` (one of :data:`KINDS`) on one sample, from Python: the row of :data:`LAWS`
    that the compiled loop runs too.

    Raises:
        ValueError: ``kind`` is not a known law (never a NaN force).
    """
    if kind not in LAWS:
        raise ValueError(UNKNOWN_KIND)
    return LAWS[kind][1](params, state, row, y1, y2)
