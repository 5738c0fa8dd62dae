"""The joint EKF with memory: the jaw's state and a Prony relaxation's fractions on a fixed basis.

The believed tissue is Fung's QLV (:mod:`graspsim.tissues.qlv`) with the belief's elastic law
alpha, beta, time constants tau_i fixed on a basis (``JointEKFSettings.relaxation_basis``, e.g.
0.1, 1, 10 s: log-spaced) and fractions g_i that are learned. Write the internal states as
zeta_i = F_e(p) - r_i I_i with r_i = 1/tau_i and I_i' = F_e(p) - r_i I_i, the elastic force's
history low-passed at r_i (the QLV rate zeta_i' = F_e'(p) v - r_i zeta_i is that form's
derivative). Then F = g_inf F_e + sum_i g_i zeta_i = F_e(p) - sum_i g_i r_i I_i: the force is
affine in the fractions, with regressors r_i I_i that depend on the jaw's past alone (which the
Fisher information of :mod:`graspsim.experiments.prony` says the paper's grasp tells apart at 5 %
noise, within about 0.01 each on five terms from 0.1 to 10 s).

The filter's state is q = (x1, x2, g_1..g_n) with its covariance; the memory (zeta_i, held as the
plant's own internal states) is a deterministic function of the estimated trajectory, outside
the covariance. Treating the internal states as filtered states instead (their covariance
coupled to the fractions') let the noise drive them and, through them, the fractions: on the
exponential truth at 5 % noise the fractions went to their bound within 1 s and the plans' J
came out 20x the twin's. Model over one sample under the held command u:

* mean: one classical RK4 step of the QLV plant (x1, x2, zeta) with the current fractions
  (:func:`graspsim.tissues.dispatch.rk4_step`, the physics layer's own step); the fractions are
  random walks, g_{k+1} = g_k + w, w ~ N(0, q_g^2 dt) (``relaxation_walk_std``);
* covariance: P <- F P F^T + Q, F = I + A dt + (A dt)^2 / 2 with the Jacobian A of
  (x1' = x2, x2' = (u - d x2 - F)/m, g' = 0) at the prior mean, the history I held:
  dF/dx1 = alpha beta e^{beta x1} (g_inf + sum g_i = 1), dF/dg_i = zeta_i - F_e(x1); only rows
  x1, x2 of F differ from the identity. Q = sigma_w^2 G G^T for the held input noise,
  G = (dt^2/(2m), dt/m, 0...), plus the walks on the diagonal;
* measurement: y1 = x1 + v_p and, where measured, y2 = x2 + v_v, one scalar update each
  (:func:`graspsim.controllers.estimation.kalman.scalar_update`); a correction of x1 moves each
  zeta_i by F_e(x1_new) - F_e(x1_old) (the history I_i stays);
* constraints, after each correction: each g_i >= 0, a fraction below 0 conditioned on g_i = 0
  (a noiseless pseudo-measurement, which moves the correlated fractions with it; clipping it
  alone let the two fractions of the basis, correlated -0.999 on the paper's hold, run along
  their weak direction to the bound within 0.1 s even noise-free; the price is a lag, as the
  conditioned fraction's variance collapses and the random walk then limits how fast it is
  learned again: noise-free on the truth's own basis the fractions end 0.05 from the truth after
  20 s), and sum g_i <=
  ``relaxation_max`` (all scaled down together): a QLV with g_inf < 0 would push back harder the
  longer it is held.

With every fraction held at zero (prior std and walk zero) this is the state EKF of
:mod:`graspsim.controllers.estimation.state_ekf` with the velocity. alpha and beta are not
learned here: a term faster than the motion has zeta_i ~ 0, so it scales the force as alpha does
(F ~ (1 - g_i) F_e), and alpha, beta and the fast fractions drift together along one direction
(measured with them learned too: alpha 25 -> 0.5 N, beta 15 -> 80 1/m on a QLV truth at 5 %
noise). The functions are ``register_jitable`` on flat arrays (:class:`MemoryEKFParams`,
:data:`STATE`), dispatched by :mod:`graspsim.controllers.estimation.identification` (kind
:data:`KIND`), so the same code runs in Python and in the compiled loop (the law
:data:`graspsim.controllers.core.laws.TABLE_IDENT`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.estimation.common import noise_levels
from graspsim.controllers.estimation.kalman import scalar_update
from graspsim.controllers.estimation.layout import EstimatorHead, layout
from graspsim.errors import ConfigError
from graspsim.tissues import dispatch
from graspsim.tissues.qlv import NAME as QLV

KIND = 3.0
"""``params[0]`` (``kind``) of the joint EKF with memory."""
NBASIS = 5
"""The most Prony terms on the basis."""
NQ = 2 + NBASIS
"""The largest filtered state: x1, x2, g (NBASIS)."""


@dataclass(frozen=True, eq=False)
class MemoryEKFParams(EstimatorHead):
    """The parameters after the common head: noise variances, the fractions' walk and bound, the basis' rates."""

    ARRAY_FIELD = "rates"

    q_w: float
    """Input noise variance sigma_w^2 [N^2] (process noise)."""
    r_p: float
    """Position noise variance sigma_p^2 [m^2]."""
    r_v: float
    """Velocity noise variance sigma_v^2 [m^2/s^2]."""
    use_velocity: float
    """1: correct with the measured velocity too; 0: the position alone."""
    walk_g: float
    """Random-walk variance of each g_i per second [1/s]."""
    g_max: float
    """The most relaxation believed: sum g_i <= g_max."""
    model: float
    """The QLV model's index in :mod:`graspsim.tissues.dispatch` (the mean's RK4)."""
    n_terms: float
    """n, the Prony terms on the basis."""
    rates: np.ndarray
    """1/tau_i [1/s] of the basis (n values)."""


AT = MemoryEKFParams.at()
"""Offsets of :class:`MemoryEKFParams` in the packed parameters."""
STATE = layout("MemoryEKFState", q=NQ, P=NQ * NQ, zeta=NBASIS, M=2 * NQ, F=2 * NQ, C=NQ,
               prm=3 + 2 * NBASIS, x=2 + NBASIS, work=5 * (2 + NBASIS))
"""The state array: q = (x1, x2, g) (nq = 2 + n used), P (nq x nq, row-major, stride nq), the
internal states zeta (n) [N], then scratch: rows x1, x2 of F P and of F, the update's row, the QLV
values of the mean's step (``QLVParams.packed()``'s layout), the plant state (x1, x2, zeta) and
the RK4's work."""


@register_jitable
def memory_sizes(ep):
    """(n, nx = 2 + n the believed plant's state, nq = 2 + n the filtered state)."""
    n = int(ep[AT.n_terms])
    return n, 2 + n, 2 + n


@register_jitable
def memory_parameters(ep, s):
    """(alpha [N], beta [1/m], d [kg/s]): the belief's (not learned here)."""
    return ep[AT.alpha0], ep[AT.beta0], ep[AT.d]


@register_jitable
def memory_correct(ep, s, y1, y2):
    """Correct q and P with the measured position ``y1`` [m] (and velocity ``y2`` [m/s] if used),
    carry the position's correction into the memory, then keep the fractions feasible."""
    n, _, nq = memory_sizes(ep)
    a, b = ep[AT.alpha0], ep[AT.beta0]
    x1_old = s[0]
    scalar_update(s, STATE.q, STATE.P, nq, nq, 0, y1, ep[AT.r_p], STATE.C)
    if ep[AT.use_velocity] > 0.5 and not np.isnan(y2):
        scalar_update(s, STATE.q, STATE.P, nq, nq, 1, y2, ep[AT.r_v], STATE.C)
    shift = a * (math.exp(b * s[0]) - math.exp(b * x1_old))  # F_e(x1_new) - F_e(x1_old)
    for i in range(n):
        s[STATE.zeta + i] += shift
    # g_i >= 0: a fraction below it is conditioned on g_i = 0 (a noiseless pseudo-measurement), so
    # that the others move along their correlation with it instead of running along a direction
    # the clipped one can no longer follow
    for _ in range(2):
        for i in range(n):
            if s[2 + i] < 0.0:
                scalar_update(s, STATE.q, STATE.P, nq, nq, 2 + i, 0.0, 0.0, STATE.C)
    total = 0.0
    for i in range(n):
        s[2 + i] = max(s[2 + i], 0.0)
        total += s[2 + i]
    if total > ep[AT.g_max]:
        scale = ep[AT.g_max] / total
        for i in range(n):
            s[2 + i] *= scale


@register_jitable
def memory_predict(ep, s, u):
    """Predict q, P and the memory over one sample under the commanded force ``u`` [N] (limited to
    the actuator's)."""
    n, nx, nq = memory_sizes(ep)
    m, d, dt, umax = ep[AT.m], ep[AT.d], ep[AT.dt], ep[AT.peak_force]
    a, b = ep[AT.alpha0], ep[AT.beta0]
    ua = min(max(u, -umax), umax)
    x1 = s[0]
    e = math.exp(b * x1)
    fe = a * (e - 1.0)
    im = 1.0 / m
    # row x2' of A: dF/dx1 = k, dF/dx2 = 0 (plus the damping), dF/dg_i = zeta_i - F_e
    a21 = -a * b * e * im
    a22 = -d * im
    h2 = 0.5 * dt * dt
    F, M, P = STATE.F, STATE.M, STATE.P
    # rows x1, x2 of F = I + A dt + A^2 dt^2 / 2 (A's rows of g are zero; A^2 sums over x1, x2)
    for j in range(nq):
        a2j = a21 if j == 0 else (a22 if j == 1 else -(s[STATE.zeta + j - 2] - fe) * im)
        d0 = 1.0 if j == 0 else 0.0
        d1 = 1.0 if j == 1 else 0.0
        s[F + j] = d0 + dt * d1 + h2 * a2j
        s[F + nq + j] = d1 + dt * a2j + h2 * (a21 * d1 + a22 * a2j)
    # rows x1, x2 of F P
    for r in range(2):
        for j in range(nq):
            v = 0.0
            for q in range(nq):
                v += s[F + r * nq + q] * s[P + q * nq + j]
            s[M + r * nq + j] = v
    # P' = F P F^T: block (x, x) from M and F, (x, g) is M (F is the identity on g), (g, g) unchanged
    g1 = h2 * im
    g2 = dt * im
    qw = ep[AT.q_w]
    for r in range(2):
        gr = g1 if r == 0 else g2
        for c in range(r, 2):
            gc = g1 if c == 0 else g2
            v = 0.0
            for q in range(nq):
                v += s[M + r * nq + q] * s[F + c * nq + q]
            v += qw * gr * gc
            s[P + r * nq + c] = v
            s[P + c * nq + r] = v
        for j in range(2, nq):
            v = s[M + r * nq + j]
            s[P + r * nq + j] = v
            s[P + j * nq + r] = v
    for i in range(n):
        s[P + (2 + i) * nq + 2 + i] += ep[AT.walk_g] * dt
    # the mean: one RK4 step of the QLV plant with the current fractions (QLVParams.packed()'s layout)
    ginf = 1.0
    for i in range(n):
        ginf -= s[2 + i]
    X, prm = STATE.x, STATE.prm
    s[prm] = a
    s[prm + 1] = b
    s[prm + 2] = ginf
    s[X] = s[0]
    s[X + 1] = s[1]
    for i in range(n):
        s[prm + 3 + i] = s[2 + i]
        s[prm + 3 + n + i] = ep[AT.rates + i]
        s[X + 2 + i] = s[STATE.zeta + i]
    dispatch.rk4_step(ep[AT.model], nx, s[X:X + nx], ua, dt, m, d, s[prm:prm + 3 + 2 * n],
                      s[STATE.work:STATE.work + 5 * nx])
    s[0] = s[X]
    s[1] = s[X + 1]
    for i in range(n):
        s[STATE.zeta + i] = s[X + 2 + i]


@register_jitable
def memory_covariance(ep, s, out):
    """The covariance of (alpha, beta, d) into ``out`` (3, 3): zero (none is estimated here)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0


def check_basis(basis) -> tuple[float, ...]:
    """The basis as a tuple of time constants [s], or a ConfigError naming what is allowed."""
    try:
        taus = tuple(float(t) for t in basis)
    except (TypeError, ValueError):
        raise ConfigError("ekf.relaxation_basis", basis, "allowed: time constants in s, e.g. [0.1, 1, 10]") from None
    if len(taus) > NBASIS or not all(math.isfinite(t) and t > 0 for t in taus) or len(set(taus)) != len(taus):
        raise ConfigError("ekf.relaxation_basis", list(basis),
                          f"allowed: up to {NBASIS} distinct time constants > 0 in s (none: no memory)")
    return taus


def memory_ekf_params(scenario, settings) -> tuple[np.ndarray, np.ndarray]:
    """(params, initial state) of the joint EKF with memory for ``scenario`` and the
    :class:`~graspsim.controllers.estimation.joint_ekf.JointEKFSettings` ``settings`` (its
    ``relaxation_*`` fields): the prior is the tissue at rest with no relaxation (g = 0)."""
    st = settings
    taus = check_basis(st.relaxation_basis)
    n = len(taus)
    sw0, sp0, sv0 = noise_levels(scenario)
    sw = max(st.input_std if st.input_std is not None else sw0, st.min_input_std)
    sp = max(st.position_std if st.position_std is not None else sp0, st.min_position_std)
    sv = max(st.velocity_std if st.velocity_std is not None else sv0, st.min_velocity_std)
    m, d, a, b, peak = scenario.belief.as_array()
    use_v = 1.0 if scenario.conventions.measurement == "position_velocity" else 0.0
    learn = 1.0 if st.learn else 0.0
    ep = MemoryEKFParams(
        kind=KIND, m=m, d=d, dt=scenario.conventions.sample_period, peak_force=peak, alpha0=a, beta0=b,
        n_params=0, q_w=sw * sw, r_p=sp * sp, r_v=sv * sv, use_velocity=use_v,
        walk_g=learn * st.relaxation_walk_std ** 2, g_max=st.relaxation_max,
        model=float(dispatch.INDEXED.index(QLV)), n_terms=float(n), rates=np.array([1.0 / t for t in taus]),
    ).pack()
    nq = 2 + n
    s = np.zeros(STATE.size)
    std = np.concatenate([st.initial_std[:2], np.full(n, learn * st.relaxation_initial_std)])
    s[STATE.P:STATE.P + nq * nq] = np.diag(std ** 2).ravel()
    return ep, s


def memory_covariance_matrix(ep: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The filter's covariance (nq, nq) of q = (x1, x2, g_1..g_n)."""
    _, _, nq = memory_sizes(ep)
    return s[STATE.P:STATE.P + nq * nq].reshape(nq, nq).copy()


def memory_fractions(ep: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The current g_i (n,)."""
    n = int(ep[AT.n_terms])
    return s[2:2 + n].copy()


def memory_plant_state(ep: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The believed plant's state (x1 [m], x2 [m/s], zeta_1..zeta_n [N]): an MPC plan's x0."""
    n = int(ep[AT.n_terms])
    return np.concatenate([s[0:2], s[STATE.zeta:STATE.zeta + n]])


def memory_basis(ep: np.ndarray) -> tuple[float, ...]:
    """The basis' time constants tau_i [s]."""
    n = int(ep[AT.n_terms])
    return tuple(float(1.0 / r) for r in ep[AT.rates:AT.rates + n])
