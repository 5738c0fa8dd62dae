"""The joint EKF of the state and the exponential law's parameters (``estimator="joint_ekf"``).

State z = (x1, x2, ln alpha, ln beta [, ln d]). Model over one sample under the held command u:

* mean: the plant's RK4 step of Eq. 3 (:func:`graspsim.integrator.rk4_step`) with the current
  parameters; the log-parameters are random walks, ln theta_{k+1} = ln theta_k + w_theta,
  w_theta ~ N(0, q_theta^2 dt), q_theta the settable ``walk_std`` [1/sqrt(s)];
* covariance: P <- F P F^T + Q with F = I + A dt + (A dt)^2/2 and A the Jacobian of the
  augmented dynamics: only row 2 (x2' = (u - d x2 - alpha (e^{beta x1} - 1))/m) is not trivial,
  dx2'/d ln alpha = -alpha (e^{beta x1} - 1)/m, dx2'/d ln beta = -alpha beta x1 e^{beta x1}/m,
  dx2'/d ln d = -d x2/m. The input noise (std sigma_w, held over the sample) is process noise
  sigma_w^2 G G^T, G = (dt^2/(2m), dt/m, 0, ...);
* measurement: y1 = x1 + v_p and, when measured, y2 = x2 + v_v, processed one after the other
  (independent noises: the same as a joint update), by the one scalar update of every EKF here
  (:func:`graspsim.controllers.estimation.kalman.scalar_update`).

Why log-parameters. (1) alpha, beta, d > 0 is the model: a Gaussian on ln theta cannot put
mass on a negative stiffness or a softening law, and the filter never inverts the law through
beta <= 0 (along the hold's unobservable curve alpha (e^{beta p0} - 1) = F0, alpha -> infinity
as beta -> 0). (2) A random walk in ln theta is a relative drift, the same statement for the
liver and for a tissue three times stiffer, and so are the prior's std and the +-2 sigma bands.
(3) The linearisation error is relative too: a 20 % step in beta moves the Jacobian by 20 %,
wherever beta is. The log-parameters are kept in a box ln theta_0 +- ln 100 (a guard against a
numerical blow-up, far outside any tissue).

The functions are ``register_jitable`` on the flat arrays of :class:`JointEKFParams` and
:data:`STATE`, so the same code runs in Python and in the compiled loop;
:mod:`graspsim.controllers.estimation.identification` dispatches to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.estimation.common import noise_levels, require_pd
from graspsim.controllers.estimation.kalman import scalar_update
from graspsim.controllers.estimation.layout import EstimatorHead, layout
from graspsim.controllers.estimation.memory_ekf import check_basis, memory_ekf_params
from graspsim.controllers.estimation.state_ekf import EKFSettings
from graspsim.errors import ConfigError, require_nonnegative, require_positive
from graspsim.integrator import rk4_step

KIND = 1.0
"""``params[0]`` (``kind``) of the joint EKF."""
NMAX = 5
"""The largest state: x1, x2, ln alpha, ln beta, ln d."""


@dataclass(frozen=True, eq=False)
class JointEKFParams(EstimatorHead):
    """The joint EKF's parameters (after the common head): noise variances and the log-parameters'
    random walks and box."""

    q_w: float
    """Input noise variance sigma_w^2 [N^2] (process noise)."""
    r_p: float
    """Position noise variance sigma_p^2 [m^2]."""
    r_v: float
    """Velocity noise variance sigma_v^2 [m^2/s^2]."""
    use_velocity: float
    """1: correct with the measured velocity too; 0: the position alone."""
    walk_ln_alpha: float
    """Random-walk variance of ln alpha per second [1/s] (0: learning off)."""
    walk_ln_beta: float
    """Random-walk variance of ln beta per second [1/s]."""
    walk_ln_d: float
    """Random-walk variance of ln d per second [1/s]."""
    ln_alpha_lo: float
    """The box of ln alpha (and below, of ln beta and ln d): ln theta_0 -+ ln 100."""
    ln_alpha_hi: float
    ln_beta_lo: float
    ln_beta_hi: float
    ln_d_lo: float
    ln_d_hi: float


AT = JointEKFParams.at()
"""Offsets of :class:`JointEKFParams` in the packed parameters."""
STATE = layout("JointEKFState", z=NMAX, P=NMAX * NMAX, M=NMAX * NMAX, A=NMAX, F0=NMAX, F1=NMAX, C=2 * NMAX)
"""The state array: z (NMAX), P (NMAX x NMAX, row-major), then scratch: M = F P, A (row 2 of the
Jacobian), rows 0 and 1 of F, and the columns (or the row) of the update."""


@register_jitable
def joint_ekf_parameters(ep, s):
    """The current estimate (alpha [N], beta [1/m], d [kg/s]); d is the model's when not estimated."""
    a = np.exp(s[2])
    b = np.exp(s[3])
    d = np.exp(s[4]) if ep[AT.n_params] > 2.5 else ep[AT.d]
    return a, b, d


@register_jitable
def joint_ekf_correct(ep, s, y1, y2):
    """Correct z and P with the measured position ``y1`` [m] (and velocity ``y2`` [m/s] if used)."""
    n = 2 + int(ep[AT.n_params])
    scalar_update(s, STATE.z, STATE.P, NMAX, n, 0, y1, ep[AT.r_p], STATE.C)
    if ep[AT.use_velocity] > 0.5 and not np.isnan(y2):
        scalar_update(s, STATE.z, STATE.P, NMAX, n, 1, y2, ep[AT.r_v], STATE.C)
    for i in range(2, n):
        lo = ep[AT.ln_alpha_lo + 2 * (i - 2)]
        hi = ep[AT.ln_alpha_hi + 2 * (i - 2)]
        s[i] = min(max(s[i], lo), hi)


@register_jitable
def _ekf_predict4(ep, s, u):
    """:func:`joint_ekf_predict` for z = (x1, x2, ln alpha, ln beta), on scalars (the same algebra).

    With F = [[F_xx, F_xt], [0, I]]: P'_tt = P_tt, P'_xt = rows 0, 1 of F P, P'_xx = (F P) F^T.
    """
    m, dt, umax = ep[AT.m], ep[AT.dt], ep[AT.peak_force]
    ua = min(max(u, -umax), umax)
    x1, x2 = s[0], s[1]
    a = np.exp(s[2])
    b = np.exp(s[3])
    d = ep[AT.d]
    e = np.exp(b * x1)
    im = 1.0 / m
    A0 = -a * b * e * im
    A1 = -d * im
    A2 = -a * (e - 1.0) * im
    A3 = -a * b * x1 * e * im
    h2 = 0.5 * dt * dt
    f00 = 1.0 + h2 * A0
    f01 = dt + h2 * A1
    f02 = h2 * A2
    f03 = h2 * A3
    f10 = dt * A0 + h2 * A1 * A0
    f11 = 1.0 + dt * A1 + h2 * (A0 + A1 * A1)
    f12 = dt * A2 + h2 * A1 * A2
    f13 = dt * A3 + h2 * A1 * A3
    N = NMAX
    p00, p01, p02, p03 = s[STATE.P], s[STATE.P + 1], s[STATE.P + 2], s[STATE.P + 3]
    p11, p12, p13 = s[STATE.P + N + 1], s[STATE.P + N + 2], s[STATE.P + N + 3]
    p22, p23, p33 = s[STATE.P + 2 * N + 2], s[STATE.P + 2 * N + 3], s[STATE.P + 3 * N + 3]
    m00 = f00 * p00 + f01 * p01 + f02 * p02 + f03 * p03
    m01 = f00 * p01 + f01 * p11 + f02 * p12 + f03 * p13
    m02 = f00 * p02 + f01 * p12 + f02 * p22 + f03 * p23
    m03 = f00 * p03 + f01 * p13 + f02 * p23 + f03 * p33
    m10 = f10 * p00 + f11 * p01 + f12 * p02 + f13 * p03
    m11 = f10 * p01 + f11 * p11 + f12 * p12 + f13 * p13
    m12 = f10 * p02 + f11 * p12 + f12 * p22 + f13 * p23
    m13 = f10 * p03 + f11 * p13 + f12 * p23 + f13 * p33
    g1 = h2 * im
    g2 = dt * im
    qw = ep[AT.q_w]
    q00 = m00 * f00 + m01 * f01 + m02 * f02 + m03 * f03 + qw * g1 * g1
    q01 = m00 * f10 + m01 * f11 + m02 * f12 + m03 * f13 + qw * g1 * g2
    q11 = m10 * f10 + m11 * f11 + m12 * f12 + m13 * f13 + qw * g2 * g2
    s[STATE.P] = q00
    s[STATE.P + 1] = q01
    s[STATE.P + N] = q01
    s[STATE.P + N + 1] = q11
    s[STATE.P + 2] = m02
    s[STATE.P + 2 * N] = m02
    s[STATE.P + 3] = m03
    s[STATE.P + 3 * N] = m03
    s[STATE.P + N + 2] = m12
    s[STATE.P + 2 * N + 1] = m12
    s[STATE.P + N + 3] = m13
    s[STATE.P + 3 * N + 1] = m13
    s[STATE.P + 2 * N + 2] = p22 + ep[AT.walk_ln_alpha] * dt
    s[STATE.P + 3 * N + 3] = p33 + ep[AT.walk_ln_beta] * dt
    x1n, x2n = rk4_step(x1, x2, ua, dt, m, d, a, b)
    s[0] = x1n
    s[1] = x2n


@register_jitable
def joint_ekf_predict(ep, s, u):
    """Predict z and P over one sample under the commanded force ``u`` [N] (limited to the actuator's)."""
    n = 2 + int(ep[AT.n_params])
    if n == 4:
        _ekf_predict4(ep, s, u)
        return
    m, dt, umax = ep[AT.m], ep[AT.dt], ep[AT.peak_force]
    ua = min(max(u, -umax), umax)
    x1, x2 = s[0], s[1]
    a, b, d = joint_ekf_parameters(ep, s)
    e = np.exp(b * x1)
    im = 1.0 / m
    # row 2 of A (the others are trivial: x1' = x2, theta' = 0)
    s[STATE.A + 0] = -a * b * e * im
    s[STATE.A + 1] = -d * im
    s[STATE.A + 2] = -a * (e - 1.0) * im
    s[STATE.A + 3] = -a * b * x1 * e * im
    s[STATE.A + 4] = -d * x2 * im
    a21 = s[STATE.A + 0]
    a22 = s[STATE.A + 1]
    h2 = 0.5 * dt * dt
    # rows 0, 1 of F = I + A dt + A^2 dt^2/2 (rows >= 2 are the identity's)
    for j in range(n):
        d0 = 1.0 if j == 0 else 0.0
        d1 = 1.0 if j == 1 else 0.0
        s[STATE.F0 + j] = d0 + dt * d1 + h2 * s[STATE.A + j]
        s[STATE.F1 + j] = d1 + dt * s[STATE.A + j] + h2 * (a21 * d1 + a22 * s[STATE.A + j])
    # M = F P
    for j in range(n):
        m0 = 0.0
        m1 = 0.0
        for k in range(n):
            m0 += s[STATE.F0 + k] * s[STATE.P + k * NMAX + j]
            m1 += s[STATE.F1 + k] * s[STATE.P + k * NMAX + j]
        s[STATE.M + j] = m0
        s[STATE.M + NMAX + j] = m1
    for i in range(2, n):
        for j in range(n):
            s[STATE.M + i * NMAX + j] = s[STATE.P + i * NMAX + j]
    # columns 0, 1 of M F^T
    for i in range(n):
        c0 = 0.0
        c1 = 0.0
        for k in range(n):
            c0 += s[STATE.M + i * NMAX + k] * s[STATE.F0 + k]
            c1 += s[STATE.M + i * NMAX + k] * s[STATE.F1 + k]
        s[STATE.C + 2 * i] = c0
        s[STATE.C + 2 * i + 1] = c1
    for i in range(n):
        for j in range(n):
            s[STATE.P + i * NMAX + j] = s[STATE.C + 2 * i + j] if j < 2 else s[STATE.M + i * NMAX + j]
    for i in range(n):  # symmetric to round-off: make it exactly so
        for j in range(i + 1, n):
            v = 0.5 * (s[STATE.P + i * NMAX + j] + s[STATE.P + j * NMAX + i])
            s[STATE.P + i * NMAX + j] = v
            s[STATE.P + j * NMAX + i] = v
    # process noise: the held input noise, and the parameters' random walks
    g1 = h2 * im
    g2 = dt * im
    qw = ep[AT.q_w]
    s[STATE.P + 0] += qw * g1 * g1
    s[STATE.P + 1] += qw * g1 * g2
    s[STATE.P + NMAX] += qw * g1 * g2
    s[STATE.P + NMAX + 1] += qw * g2 * g2
    for i in range(2, n):
        s[STATE.P + i * NMAX + i] += ep[AT.walk_ln_alpha + (i - 2)] * dt
    x1n, x2n = rk4_step(x1, x2, ua, dt, m, d, a, b)
    s[0] = x1n
    s[1] = x2n


@register_jitable
def joint_ekf_covariance(ep, s, out):
    """The covariance of (alpha, beta, d) into ``out`` (3, 3), from that of the log-parameters to
    first order (the delta method: C_ij = P_ij theta_i theta_j); zero rows for what is not estimated."""
    n = 2 + int(ep[AT.n_params])
    a, b, d = joint_ekf_parameters(ep, s)
    scale = (a, b, d)
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    for i in range(2, n):
        for j in range(2, n):
            out[i - 2, j - 2] = s[STATE.P + i * NMAX + j] * scale[i - 2] * scale[j - 2]


@dataclass(frozen=True)
class JointEKFSettings:
    """The joint EKF of (x1, x2, ln alpha, ln beta [, ln d]): noise it assumes, random walks, prior."""

    input_std: float | None = None
    """sigma_w: input (force) noise in [N], as process noise; None: the scenario's input noise level."""
    position_std: float | None = None
    """sigma_p: position measurement noise in [m]; None: the scenario's output noise level."""
    velocity_std: float | None = None
    """sigma_v: velocity measurement noise in [m/s]; None: the scenario's output noise level."""
    min_input_std: float = 0.05
    """Floor on sigma_w in [N] (0.1 % of 50 N)."""
    min_position_std: float = 1e-6
    """Floor on sigma_p in [m]: keeps the innovation variance positive without noise."""
    min_velocity_std: float = 1e-6
    """Floor on sigma_v in [m/s]."""
    estimate_damping: bool = False
    """Also estimate d (state ln d); otherwise d is the model's."""
    walk_std: tuple[float, float, float] = (0.003, 0.003, 0.003)
    """Random-walk std of ln alpha, ln beta, ln d in [1/sqrt(s)] (relative drift per sqrt(s)). The
    default is the calibrated one: with each seed's belief drawn from the prior about the truth
    (``graspsim identify --prior-draws --noise 1,5 --seeds 20``), its average NEES of the state
    and the parameters is about their dimension, 4, at 1 % and at 5 % noise; 0.01 was
    over-confident at 1 %, 0.03 diverges."""
    initial_std: tuple[float, float, float, float, float] = (1e-6, 1e-6, 0.7, 0.7, 0.7)
    """Prior std of x1 [m], x2 [m/s], ln alpha, ln beta, ln d (Sec. V starts at rest, known;
    0.7 in ln: a factor 2 is one sigma, the 1/3..3 mismatch grid within 1.6 sigma)."""
    initial_covariance: tuple[float, ...] | None = None
    """The prior covariance of the log-parameters (2x2, or 3x3 with d), row-major; None: from initial_std."""
    relaxation_basis: tuple[float, ...] = ()
    """The time constants tau_i [s] of a Prony relaxation whose fractions g_i are learned instead of
    alpha, beta (the joint EKF with memory, :mod:`graspsim.controllers.estimation.memory_ekf`), e.g.
    (0.1, 1, 10); empty (the default): the exponential law's alpha, beta, no memory."""
    relaxation_initial_std: float = 0.1
    """Prior std of each g_i (the prior mean is 0: no relaxation, the exponential belief). It
    matters little: the first time a fraction meets g_i >= 0 it is conditioned on it and its
    variance collapses (measured: 0.1 and 0.3 learn the same fractions to 3 decimals)."""
    relaxation_walk_std: float = 0.01
    """Random-walk std of each g_i in [1/sqrt(s)]."""
    relaxation_max: float = 0.95
    """The most relaxation believed: sum g_i <= this (< 1: some force always stays)."""
    learn: bool = True
    """False: learning off, the parameters' prior covariance and random walk are zero, so the
    parameters stay at the model's and the filter is the state EKF of
    :mod:`graspsim.controllers.estimation.state_ekf` with the velocity (a learner's known-model twin)."""

    def __post_init__(self) -> None:
        for name in ("input_std", "position_std", "velocity_std"):
            if getattr(self, name) is not None:
                require_nonnegative(f"ekf.{name}", getattr(self, name))
        for name in ("min_input_std", "min_position_std", "min_velocity_std"):
            require_positive(f"ekf.{name}", getattr(self, name))
        if not isinstance(self.learn, bool):
            raise ConfigError("ekf.learn", self.learn, "allowed: true or false")
        if not isinstance(self.estimate_damping, bool):
            raise ConfigError("ekf.estimate_damping", self.estimate_damping, "allowed: true or false")
        for i, v in enumerate(self.walk_std):
            require_nonnegative(f"ekf.walk_std[{i}]", v)
        for i, v in enumerate(self.initial_std):
            # a zero std is a singular (not positive-definite) initial covariance
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ekf.initial_std[{i}]", v,
                                  "allowed: a finite number > 0 (the initial covariance must be positive definite)")
        if self.initial_covariance is not None:
            require_pd("ekf.initial_covariance", self.initial_covariance, self.n_parameters)
        object.__setattr__(self, "relaxation_basis", check_basis(self.relaxation_basis))
        require_nonnegative("ekf.relaxation_initial_std", self.relaxation_initial_std)
        require_nonnegative("ekf.relaxation_walk_std", self.relaxation_walk_std)
        if not (isinstance(self.relaxation_max, (int, float)) and 0.0 < self.relaxation_max < 1.0):
            raise ConfigError("ekf.relaxation_max", self.relaxation_max, "allowed: a number in (0, 1)")
        if self.relaxation_basis and (self.estimate_damping or self.initial_covariance is not None):
            raise ConfigError("ekf.relaxation_basis", list(self.relaxation_basis),
                              "allowed: () with estimate_damping or initial_covariance (the joint EKF "
                              "with memory learns the fractions; alpha, beta and d are the model's)")

    @property
    def n_parameters(self) -> int:
        return 3 if self.estimate_damping else 2

    def state_filter(self) -> EKFSettings:
        """The state EKF that this filter is with learning off: the same assumed noise levels,
        floors and initial state std, correcting with the velocity wherever it is measured."""
        return EKFSettings(input_std=self.input_std, position_std=self.position_std, velocity_std=self.velocity_std,
                           min_input_std=self.min_input_std, min_position_std=self.min_position_std,
                           min_velocity_std=self.min_velocity_std, initial_std=tuple(self.initial_std[:2]))


def joint_ekf_params(scenario, settings: JointEKFSettings = JointEKFSettings()) -> tuple[np.ndarray, np.ndarray]:
    """(params, initial state) of the joint EKF for ``scenario`` (:class:`JointEKFParams`, :data:`STATE`),
    or of the joint EKF with memory when ``settings.relaxation_basis`` is set
    (:func:`~graspsim.controllers.estimation.memory_ekf.memory_ekf_params`)."""
    st = settings
    if st.relaxation_basis:
        return memory_ekf_params(scenario, st)
    sw0, sp0, sv0 = noise_levels(scenario)
    sw = max(st.input_std if st.input_std is not None else sw0, st.min_input_std)
    sp = max(st.position_std if st.position_std is not None else sp0, st.min_position_std)
    sv = max(st.velocity_std if st.velocity_std is not None else sv0, st.min_velocity_std)
    m, d, a, b, peak = scenario.belief.as_array()
    npar = st.n_parameters
    use_v = 1.0 if scenario.conventions.measurement == "position_velocity" else 0.0
    walk = np.square(st.walk_std) if st.learn else np.zeros(3)
    box = math.log(100.0)
    lo = [math.log(v) - box for v in (a, b, d)]
    hi = [math.log(v) + box for v in (a, b, d)]
    ep = JointEKFParams(kind=KIND, m=m, d=d, dt=scenario.conventions.sample_period, peak_force=peak, alpha0=a,
                        beta0=b, n_params=npar, q_w=sw * sw, r_p=sp * sp, r_v=sv * sv, use_velocity=use_v,
                        walk_ln_alpha=walk[0], walk_ln_beta=walk[1], walk_ln_d=walk[2],
                        ln_alpha_lo=lo[0], ln_alpha_hi=hi[0], ln_beta_lo=lo[1], ln_beta_hi=hi[1],
                        ln_d_lo=lo[2], ln_d_hi=hi[2]).pack()
    s = np.zeros(STATE.size)
    s[2:5] = (math.log(a), math.log(b), math.log(d))
    P = np.zeros((NMAX, NMAX))
    P[0, 0] = st.initial_std[0] ** 2
    P[1, 1] = st.initial_std[1] ** 2
    if not st.learn:
        pass  # the parameters known: no prior spread, no walk
    elif st.initial_covariance is not None:
        P[2:2 + npar, 2:2 + npar] = require_pd("ekf.initial_covariance", st.initial_covariance, npar)
    else:
        for i in range(npar):
            P[2 + i, 2 + i] = st.initial_std[2 + i] ** 2
    s[STATE.P:STATE.P + NMAX * NMAX] = P.ravel()
    return ep, s
