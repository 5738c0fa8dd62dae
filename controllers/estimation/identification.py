"""Online identification of the tissue while grasping: a joint EKF and a grid RLS.

Two estimators of the exponential law's parameters (alpha, beta and optionally the damping d)
from what a feedback controller has: the measured position (and velocity, where the scenario
measures it, ``conventions.measurement``) and the force it commanded. The mass m is the model's
(a jaw mass is weighed, a tissue is not). Each is a pair of ``register_jitable`` functions on
flat float64 arrays, ``correct(params, state, y1, y2)`` then ``predict(params, state, u)`` once
per sample, so the same code runs in Python and inside the compiled loop
(:data:`graspsim.controllers.core.laws.FLDB_ADAPTIVE`), and any controller can carry one:
:func:`ident_correct`, :func:`ident_predict`, :func:`ident_parameters`, :func:`ident_covariance`
dispatch on ``params[0]`` (:data:`KIND_EKF`, :data:`KIND_RLS`). The Python face is
:class:`OnlineEstimator` (``OnlineEstimator(name, scenario, ekf=..., rls=...)``), and :func:`replay` runs
an estimator over a recorded run, compiled, giving the estimate the controller had at every
sample.

Joint EKF (``"joint_ekf"``)
---------------------------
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
  (independent noises: the same as a joint update).

Why log-parameters. (1) alpha, beta, d > 0 is the model: a Gaussian on ln theta cannot put
mass on a negative stiffness or a softening law, and the filter never inverts the law through
beta <= 0 (along the hold's unobservable curve alpha (e^{beta p0} - 1) = F0, alpha -> infinity
as beta -> 0). (2) A random walk in ln theta is a relative drift, the same statement for the
liver and for a tissue three times stiffer, and so are the prior's std and the +-2 sigma bands.
(3) The linearisation error is relative too: a 20 % step in beta moves the Jacobian by 20 %,
wherever beta is. The log-parameters are kept in a box ln theta_0 +- ln 100 (a guard against a
numerical blow-up, far outside any tissue).

Regression with forgetting (``"rls"``)
--------------------------------------
Eq. 1, u = m p'' + d p' + alpha (e^{beta p} - 1), is linear in (alpha, d) for a fixed beta.
Differentiating the noisy measured position twice is not an option, so both sides go through
the same stable filter H(s) = lambda^3/(s + lambda)^3 (``filter_bandwidth`` lambda), from rest
(the run starts at p = 0, u = 0, so no initial transient is lost):

    H[u] - m s^2 H[p] = alpha H[e^{beta p} - 1] + d s H[p]

s H[p] and s^2 H[p] are states of the filter of p (strictly proper: the high-frequency noise
gain of s^2 H falls as lambda^3/omega), and H is discretised exactly for a held input
(the command is held; the position is treated as held over one sample, an O(omega dt) error,
1e-4 relative here). For each beta_j of a grid (log-spaced, ``beta_grid`` times the model's
beta, ``grid_points``) this is an exactly linear regression y = phi_j^T theta_j with
y = H[u] - m s^2 H[p] (- d s H[p] when d is known), phi_j = (H[e^{beta_j p} - 1] [, s H[p]]),
theta_j = (alpha_j [, d_j]), solved by recursive least squares with forgetting factor lambda_f
every ``update_every`` samples:

    P^- = P/lambda_f;  S = sigma_e^2 + phi^T P^- phi;  K = P^- phi/S;  eps = y - phi^T theta
    theta += K eps;  P = P^- - K phi^T P^-;  V = lambda_f V + eps^2/S

P is the covariance of theta_j (N^2; sigma_e the equation error's std, derived from the noise
levels through the filter, inflated for the correlation between updates) and V the minimised
(forgotten) chi-square of beta_j. beta is then the minimiser of the profile
W_j = V_j + (ln beta_j - ln beta_0)^2 / s_beta^2 (the prior ``beta_prior_std`` keeps it defined
before any data and where the data cannot tell), refined by a parabola through the three grid
points around the minimum, and alpha, d are interpolated there. The covariance is the Laplace
approximation of that profile: var(ln beta) = 2 / W'', cov(alpha, ln beta) = (d alpha_j/d ln beta) var(ln beta),
var(alpha) = P_alpha + (d alpha_j/d ln beta)^2 var(ln beta) (the Schur complement of the joint
Hessian).

Why this form and not a Taylor series of e^{beta p} (linear in alpha beta^k / k!): the series
must be truncated where beta p reaches 1.1 (the peak force), and the least-squares fit then
folds the missing terms into the kept ones, a bias in beta of several per cent that no amount
of data removes; the grid is exact at its points and its resolution is a setting.
Excitation gates: V_j learns only while the filtered speed |s H[p]| is above the noise
(``excitation_threshold``), because holding still the measured motion is the loop's reaction to
its own measurement noise, which biases the profile (errors in variables); alpha_j, d_j learn
while the regressor H[e^{beta_j p} - 1] is above its noise (not at rest, where it is noise).
Covariance management: forgetting in (0, 1]; P is kept between a floor (``min_relative_std``:
never collapses, the estimator stays alert) and its prior (trace(P) <= trace(P_0): never winds
up when nothing excites, as during the hold).

Identifiability. During the hold p = p0, so only F0 = alpha (e^{beta p0} - 1)
is observed: for the EKF the (ln alpha, ln beta) block of P stretches along the curve
d ln alpha / d ln beta = -beta p0 e^{beta p0} / (e^{beta p0} - 1) (correlation -> -1, the large
eigenvalue's eigenvector along that tangent) and the random walk lets it grow; for the RLS every
alpha_j adapts to F0 / (e^{beta_j p0} - 1), so every beta_j fits the hold equally, the gate
stops V (beta stays where the ramp put it) and the profile's curvature, hence var(beta), is
the ramp's, while var(alpha_j) shrinks: the correlation tends to -1 too. Without the gate the
noise-driven motion slides (alpha, beta) along the curve to the grid's edge. :class:`ProbeSettings` adds a small probing
signal on the reference or on the input that makes beta observable during the hold, at a cost
in J that the identification study reports (:mod:`graspsim.experiments.identify`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.estimation.state_ekf import EKFSettings
from graspsim.errors import ConfigError, require_choice, require_nonnegative, require_positive
from graspsim.integrator import rk4_step

KIND_EKF = 1.0
"""``params[0]`` of the joint EKF."""
KIND_RLS = 2.0
"""``params[0]`` of the grid RLS."""
ESTIMATORS = ("joint_ekf", "rls")
"""Names of the estimators of this module (:mod:`graspsim.controllers.estimation.registry`)."""

# -- common head of every estimator's params ---------------------------------------------------
# [0] kind, [1] m, [2] d (the model's; used when d is not estimated), [3] dt, [4] peak force,
# [5] alpha_0, [6] beta_0 (the model's: the prior mean), [7] number of parameters (2 or 3)
HEAD = 8

# -- joint EKF: params[8:] = q_w, r_p, r_v, use_velocity, q_lna, q_lnb, q_lnd (variance per s),
#    then (lo, hi) of ln alpha, ln beta, ln d; state = z (5), P (5x5), scratch
NMAX = 5
_P = 5
_M = 30
_A = 55
_F0 = 60
_F1 = 65
_C = 70
EKF_STATE = 80
"""Length of the joint EKF's state array: z (5), P (5 x 5, row-major), scratch."""
EKF_PARAMS = 21

# -- grid RLS: params[8:] = lambda_f, sigma_e^2, update_every, G, s_beta^2, trace(P0), Paa_min,
#    Pdd_min, Phi (3x3), Gamma (3), lambda (filter), v_min (excitation gate), c_phi (regressor
#    gate: phi_j must exceed c_phi beta_j), ln beta_j (G)
_R_GRID = 31
_R_HEAD = 20
_R_STRIDE = 9
"""State of the RLS: [0] samples seen, [1] last position, [2:5] alpha, beta, d estimates,
[5:11] their covariance (aa, ab, bb, dd, ad, bd), [11:14] H[u], [14:17] H[p] (w, w', w''),
then per grid point j at 20 + 9 j: H[phi_j] (3), alpha_j, d_j, P_aa, P_ad, P_dd, V_j."""


# =============================================================================================
# joint EKF
# =============================================================================================


@register_jitable
def _ekf_theta(ep, s):
    a = np.exp(s[2])
    b = np.exp(s[3])
    d = np.exp(s[4]) if ep[7] > 2.5 else ep[2]
    return a, b, d


@register_jitable
def _ekf_scalar_update(s, n, i, y, r):
    """Measurement update with h = e_i (y = z_i + noise of variance r), in place."""
    S = s[_P + i * NMAX + i] + r
    if not (S > 0.0):
        return
    e = y - s[i]
    for j in range(n):
        s[_C + j] = s[_P + j * NMAX + i]
    for j in range(n):
        kj = s[_C + j] / S
        s[j] += kj * e
        for l in range(n):
            s[_P + j * NMAX + l] -= kj * s[_C + l]


@register_jitable
def joint_ekf_correct(ep, s, y1, y2):
    """Correct z and P with the measured position ``y1`` [m] (and velocity ``y2`` [m/s] if used)."""
    n = 2 + int(ep[7])
    _ekf_scalar_update(s, n, 0, y1, ep[9])
    if ep[11] > 0.5 and not np.isnan(y2):
        _ekf_scalar_update(s, n, 1, y2, ep[10])
    for i in range(2, n):
        lo = ep[15 + 2 * (i - 2)]
        hi = ep[16 + 2 * (i - 2)]
        s[i] = min(max(s[i], lo), hi)


@register_jitable
def _ekf_predict4(ep, s, u):
    """:func:`joint_ekf_predict` for z = (x1, x2, ln alpha, ln beta), on scalars (the same algebra).

    With F = [[F_xx, F_xt], [0, I]]: P'_tt = P_tt, P'_xt = rows 0, 1 of F P, P'_xx = (F P) F^T.
    """
    m, dt, umax = ep[1], ep[3], ep[4]
    ua = min(max(u, -umax), umax)
    x1, x2 = s[0], s[1]
    a = np.exp(s[2])
    b = np.exp(s[3])
    d = ep[2]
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
    p00, p01, p02, p03 = s[_P], s[_P + 1], s[_P + 2], s[_P + 3]
    p11, p12, p13 = s[_P + N + 1], s[_P + N + 2], s[_P + N + 3]
    p22, p23, p33 = s[_P + 2 * N + 2], s[_P + 2 * N + 3], s[_P + 3 * N + 3]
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
    qw = ep[8]
    q00 = m00 * f00 + m01 * f01 + m02 * f02 + m03 * f03 + qw * g1 * g1
    q01 = m00 * f10 + m01 * f11 + m02 * f12 + m03 * f13 + qw * g1 * g2
    q11 = m10 * f10 + m11 * f11 + m12 * f12 + m13 * f13 + qw * g2 * g2
    s[_P] = q00
    s[_P + 1] = q01
    s[_P + N] = q01
    s[_P + N + 1] = q11
    s[_P + 2] = m02
    s[_P + 2 * N] = m02
    s[_P + 3] = m03
    s[_P + 3 * N] = m03
    s[_P + N + 2] = m12
    s[_P + 2 * N + 1] = m12
    s[_P + N + 3] = m13
    s[_P + 3 * N + 1] = m13
    s[_P + 2 * N + 2] = p22 + ep[12] * dt
    s[_P + 3 * N + 3] = p33 + ep[13] * dt
    x1n, x2n = rk4_step(x1, x2, ua, dt, m, d, a, b)
    s[0] = x1n
    s[1] = x2n


@register_jitable
def joint_ekf_predict(ep, s, u):
    """Predict z and P over one sample under the commanded force ``u`` [N] (limited to the actuator's)."""
    n = 2 + int(ep[7])
    if n == 4:
        _ekf_predict4(ep, s, u)
        return
    m, dt, umax = ep[1], ep[3], ep[4]
    ua = min(max(u, -umax), umax)
    x1, x2 = s[0], s[1]
    a, b, d = _ekf_theta(ep, s)
    e = np.exp(b * x1)
    im = 1.0 / m
    # row 2 of A (the others are trivial: x1' = x2, theta' = 0)
    s[_A + 0] = -a * b * e * im
    s[_A + 1] = -d * im
    s[_A + 2] = -a * (e - 1.0) * im
    s[_A + 3] = -a * b * x1 * e * im
    s[_A + 4] = -d * x2 * im
    a21 = s[_A + 0]
    a22 = s[_A + 1]
    h2 = 0.5 * dt * dt
    # rows 0, 1 of F = I + A dt + A^2 dt^2/2 (rows >= 2 are the identity's)
    for j in range(n):
        d0 = 1.0 if j == 0 else 0.0
        d1 = 1.0 if j == 1 else 0.0
        s[_F0 + j] = d0 + dt * d1 + h2 * s[_A + j]
        s[_F1 + j] = d1 + dt * s[_A + j] + h2 * (a21 * d1 + a22 * s[_A + j])
    # M = F P
    for j in range(n):
        m0 = 0.0
        m1 = 0.0
        for k in range(n):
            m0 += s[_F0 + k] * s[_P + k * NMAX + j]
            m1 += s[_F1 + k] * s[_P + k * NMAX + j]
        s[_M + j] = m0
        s[_M + NMAX + j] = m1
    for i in range(2, n):
        for j in range(n):
            s[_M + i * NMAX + j] = s[_P + i * NMAX + j]
    # columns 0, 1 of M F^T
    for i in range(n):
        c0 = 0.0
        c1 = 0.0
        for k in range(n):
            c0 += s[_M + i * NMAX + k] * s[_F0 + k]
            c1 += s[_M + i * NMAX + k] * s[_F1 + k]
        s[_C + 2 * i] = c0
        s[_C + 2 * i + 1] = c1
    for i in range(n):
        for j in range(n):
            s[_P + i * NMAX + j] = s[_C + 2 * i + j] if j < 2 else s[_M + i * NMAX + j]
    for i in range(n):  # symmetric to round-off: make it exactly so
        for j in range(i + 1, n):
            v = 0.5 * (s[_P + i * NMAX + j] + s[_P + j * NMAX + i])
            s[_P + i * NMAX + j] = v
            s[_P + j * NMAX + i] = v
    # process noise: the held input noise, and the parameters' random walks
    g1 = h2 * im
    g2 = dt * im
    qw = ep[8]
    s[_P + 0] += qw * g1 * g1
    s[_P + 1] += qw * g1 * g2
    s[_P + NMAX] += qw * g1 * g2
    s[_P + NMAX + 1] += qw * g2 * g2
    for i in range(2, n):
        s[_P + i * NMAX + i] += ep[12 + (i - 2)] * dt
    x1n, x2n = rk4_step(x1, x2, ua, dt, m, d, a, b)
    s[0] = x1n
    s[1] = x2n


@register_jitable
def _ekf_covariance(ep, s, out):
    n = 2 + int(ep[7])
    a, b, d = _ekf_theta(ep, s)
    scale = (a, b, d)
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    for i in range(2, n):
        for j in range(2, n):
            out[i - 2, j - 2] = s[_P + i * NMAX + j] * scale[i - 2] * scale[j - 2]


# =============================================================================================
# grid RLS
# =============================================================================================


@register_jitable
def _filt3(ep, s, i0, x):
    """Advance the 3-state filter H at ``s[i0:i0+3]`` over one sample with the held input ``x``."""
    f0, f1, f2 = s[i0], s[i0 + 1], s[i0 + 2]
    s[i0] = ep[16] * f0 + ep[17] * f1 + ep[18] * f2 + ep[25] * x
    s[i0 + 1] = ep[19] * f0 + ep[20] * f1 + ep[21] * f2 + ep[26] * x
    s[i0 + 2] = ep[22] * f0 + ep[23] * f1 + ep[24] * f2 + ep[27] * x


@register_jitable
def _rls_update(ep, s):
    """One RLS step at every grid point on the filtered signals of this sample."""
    m, dknown = ep[1], ep[2]
    est_d = ep[7] > 2.5
    v = s[15]
    y = s[11] - m * s[16]
    if not est_d:
        y -= dknown * v
    lam = ep[8]
    r = ep[9]
    pmax = ep[13]
    G = int(ep[11])
    excited = abs(v) >= ep[29]
    for j in range(G):
        b = _R_HEAD + _R_STRIDE * j
        phi = s[b]
        if abs(phi) < ep[30] * np.exp(ep[_R_GRID + j]):
            continue  # at rest the regressor is noise: nothing to learn, nothing to forget
        paa = s[b + 5] / lam
        pad = s[b + 6] / lam
        pdd = s[b + 7] / lam
        if est_d:
            g1 = paa * phi + pad * v
            g2 = pad * phi + pdd * v
            S = r + phi * g1 + v * g2
            eps = y - s[b + 3] * phi - s[b + 4] * v
            k1 = g1 / S
            k2 = g2 / S
            s[b + 3] += k1 * eps
            s[b + 4] += k2 * eps
            paa -= k1 * g1
            pad -= k1 * g2
            pdd -= k2 * g2
            tr = paa + pdd
        else:
            g1 = paa * phi
            S = r + phi * g1
            eps = y - s[b + 3] * phi
            k1 = g1 / S
            s[b + 3] += k1 * eps
            paa -= k1 * g1
            tr = paa
        if excited:
            s[b + 8] = lam * s[b + 8] + eps * eps / S
        # covariance management: never above the prior (no wind-up), never below the floor
        if tr > pmax:
            f = pmax / tr
            paa *= f
            pad *= f
            pdd *= f
        paa = max(paa, ep[14])
        if est_d and pdd < ep[15]:
            pdd = ep[15]
        s[b + 5] = paa
        s[b + 6] = pad
        s[b + 7] = pdd


@register_jitable
def _rls_estimate(ep, s):
    """(alpha, beta, d) and their covariance from the grid's profile, into ``s[2:11]``."""
    G = int(ep[11])
    x0 = np.log(ep[6])
    sb2 = ep[12]
    h = ep[_R_GRID + 1] - ep[_R_GRID]
    jmin = 0
    wmin = np.inf
    for j in range(G):
        dx = ep[_R_GRID + j] - x0
        w = s[_R_HEAD + _R_STRIDE * j + 8] + dx * dx / sb2
        if w < wmin:
            wmin = w
            jmin = j
    jc = min(max(jmin, 1), G - 2)
    bm = _R_HEAD + _R_STRIDE * (jc - 1)
    b0 = _R_HEAD + _R_STRIDE * jc
    bp = _R_HEAD + _R_STRIDE * (jc + 1)
    xm = ep[_R_GRID + jc - 1] - x0
    xc = ep[_R_GRID + jc] - x0
    xp = ep[_R_GRID + jc + 1] - x0
    wm = s[bm + 8] + xm * xm / sb2
    w0 = s[b0 + 8] + xc * xc / sb2
    wp = s[bp + 8] + xp * xp / sb2
    c2 = (wp - 2.0 * w0 + wm) / (h * h)
    c1 = (wp - wm) / (2.0 * h)
    if c2 > 0.0:
        delta = min(max(-c1 / c2, -h), h)
        var_x = min(2.0 / c2, sb2)
    else:
        delta = (jmin - jc) * h
        var_x = sb2
    t = delta / h
    fm, f0, fp = s[bm + 3], s[b0 + 3], s[bp + 3]
    alpha = f0 + 0.5 * t * (fp - fm) + 0.5 * t * t * (fp - 2.0 * f0 + fm)
    slope_a = (0.5 * (fp - fm) + t * (fp - 2.0 * f0 + fm)) / h
    jn = jc + int(np.floor(t + 0.5))
    bn = _R_HEAD + _R_STRIDE * jn
    beta = np.exp(ep[_R_GRID + jc] + delta)
    s[2] = alpha
    s[3] = beta
    s[5] = s[bn + 5] + slope_a * slope_a * var_x
    s[6] = beta * slope_a * var_x
    s[7] = beta * beta * var_x
    if ep[7] > 2.5:
        gm, g0, gp = s[bm + 4], s[b0 + 4], s[bp + 4]
        s[4] = g0 + 0.5 * t * (gp - gm) + 0.5 * t * t * (gp - 2.0 * g0 + gm)
        slope_d = (0.5 * (gp - gm) + t * (gp - 2.0 * g0 + gm)) / h
        s[8] = s[bn + 7] + slope_d * slope_d * var_x
        s[9] = s[bn + 6] + slope_a * slope_d * var_x
        s[10] = beta * slope_d * var_x
    else:
        s[4] = ep[2]
        s[8] = 0.0
        s[9] = 0.0
        s[10] = 0.0


@register_jitable
def rls_correct(ep, s, y1, y2):
    """Take the measured position ``y1`` [m]; every ``update_every`` samples, an RLS step and new estimates."""
    s[1] = y1
    k = int(s[0])
    every = int(ep[10])
    if k > 0 and k % every == 0:
        _rls_update(ep, s)
        _rls_estimate(ep, s)


@register_jitable
def rls_predict(ep, s, u):
    """Advance the regression filters over one sample with the command ``u`` [N] and the last position."""
    umax = ep[4]
    ua = min(max(u, -umax), umax)
    _filt3(ep, s, 11, ua)
    p = s[1]
    _filt3(ep, s, 14, p)
    G = int(ep[11])
    for j in range(G):
        bj = np.exp(ep[_R_GRID + j])
        _filt3(ep, s, _R_HEAD + _R_STRIDE * j, np.exp(bj * p) - 1.0)
    s[0] += 1.0


# =============================================================================================
# dispatch: what a controller calls
# =============================================================================================


@register_jitable
def ident_correct(ep, s, y1, y2):
    """Measurement update of the estimator ``ep[0]`` with (y1 [m], y2 [m/s] or NaN)."""
    if ep[0] == KIND_EKF:
        joint_ekf_correct(ep, s, y1, y2)
    else:
        rls_correct(ep, s, y1, y2)


@register_jitable
def ident_predict(ep, s, u):
    """Time update of the estimator ``ep[0]`` under the commanded force ``u`` [N] of this sample."""
    if ep[0] == KIND_EKF:
        joint_ekf_predict(ep, s, u)
    else:
        rls_predict(ep, s, u)


@register_jitable
def ident_parameters(ep, s):
    """The current estimate (alpha [N], beta [1/m], d [kg/s]); d is the model's when not estimated."""
    if ep[0] == KIND_EKF:
        return _ekf_theta(ep, s)
    return s[2], s[3], s[4]


@register_jitable
def ident_state(ep, s, y1, y2):
    """The state (x1, x2) a controller should feed back: the EKF's x_hat_{k|k}, else the measurement."""
    if ep[0] == KIND_EKF:
        return s[0], s[1]
    return y1, y2


@register_jitable
def ident_covariance(ep, s, out):
    """The covariance of (alpha, beta, d) into ``out`` (3, 3); zero rows for what is not estimated."""
    if ep[0] == KIND_EKF:
        _ekf_covariance(ep, s, out)
    else:
        out[0, 0] = s[5]
        out[0, 1] = s[6]
        out[1, 0] = s[6]
        out[1, 1] = s[7]
        out[2, 2] = s[8]
        out[0, 2] = s[9]
        out[2, 0] = s[9]
        out[1, 2] = s[10]
        out[2, 1] = s[10]


# =============================================================================================
# settings
# =============================================================================================


def _require_pd(field: str, value, n: int) -> np.ndarray:
    """A symmetric positive-definite (n, n) matrix from ``value`` (n*n numbers, row-major)."""
    allowed = (f"allowed: a symmetric positive-definite {n}x{n} matrix, {n * n} comma-separated "
               "numbers row by row")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, value, allowed) from None
    if a.size != n * n or not np.all(np.isfinite(a)):
        raise ConfigError(field, value, allowed)
    a = a.reshape(n, n)
    if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
        raise ConfigError(field, value, allowed)
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ConfigError(field, value, allowed) from None
    return a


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
    walk_std: tuple[float, float, float] = (0.01, 0.01, 0.01)
    """Random-walk std of ln alpha, ln beta, ln d in [1/sqrt(s)] (relative drift per sqrt(s))."""
    initial_std: tuple[float, float, float, float, float] = (1e-6, 1e-6, 0.7, 0.7, 0.7)
    """Prior std of x1 [m], x2 [m/s], ln alpha, ln beta, ln d (Sec. V starts at rest, known;
    0.7 in ln: a factor 2 is one sigma, the 1/3..3 mismatch grid within 1.6 sigma)."""
    initial_covariance: tuple[float, ...] | None = None
    """The prior covariance of the log-parameters (2x2, or 3x3 with d), row-major; None: from initial_std."""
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
            _require_pd("ekf.initial_covariance", self.initial_covariance, self.n_parameters)

    @property
    def n_parameters(self) -> int:
        return 3 if self.estimate_damping else 2

    def state_filter(self) -> EKFSettings:
        """The state EKF that this filter is with learning off: the same assumed noise levels,
        floors and initial state std, correcting with the velocity wherever it is measured."""
        return EKFSettings(input_std=self.input_std, position_std=self.position_std, velocity_std=self.velocity_std,
                           min_input_std=self.min_input_std, min_position_std=self.min_position_std,
                           min_velocity_std=self.min_velocity_std, initial_std=tuple(self.initial_std[:2]))


@dataclass(frozen=True)
class RLSSettings:
    """The grid RLS on the filtered Eq. 1: forgetting, covariance limits, filter, grid, prior."""

    forgetting: float = 0.9998
    """lambda_f in (0, 1] per update (1: no forgetting); memory about update_every dt / (1 - lambda_f)
    (5 s at the defaults)."""
    update_every: int = 10
    """Samples between RLS updates (10: 1 kHz at 0.1 ms; the filters run every sample)."""
    filter_bandwidth: float = 20.0
    """lambda of H(s) = lambda^3/(s + lambda)^3 in [rad/s]."""
    beta_grid: tuple[float, float] = (0.25, 4.0)
    """The beta grid's range as multiples of the model's beta (covers the 1/3..3 mismatch grid)."""
    grid_points: int = 33
    """Points of the (log-spaced) beta grid."""
    estimate_damping: bool = False
    """Also regress d; otherwise d is the model's."""
    equation_error_std: float | None = None
    """sigma_e of the filtered equation in [N]; None: derived from the noise levels through H."""
    min_equation_error_std: float = 0.01
    """Floor on sigma_e in [N]."""
    initial_relative_std: tuple[float, float] = (1.0, 1.0)
    """Prior std of alpha_j and d_j as fractions of the model's alpha and d."""
    initial_covariance: tuple[float, ...] | None = None
    """The prior covariance of (alpha_j [, d_j]) in N^2 (1x1, or 2x2 with d), row-major; None: from
    initial_relative_std. It is also the upper limit of P."""
    beta_prior_std: float = 0.7
    """s_beta: prior std of ln beta (the profile's regulariser)."""
    min_relative_std: float = 1e-3
    """Floor of P: std of alpha_j (and d_j) at least this fraction of the model's value."""
    excitation_threshold: float = 5.0
    """The profile over beta (V_j) learns only while the filtered speed |s H[p]| exceeds this many
    stds of its noise (0: always). Holding still, the measured motion is the loop's reaction to
    its own measurement noise (below the loop's bandwidth the jaw moves by -n while the measured
    position stays on the reference): an errors-in-variables bias that would slide beta along the
    hold's curve to the grid's edge. alpha_j (and d_j) learn while |H[e^{beta_j p} - 1]| exceeds this
    many stds of the position noise in it (beta_j sigma_p through H): at rest it is noise."""

    def __post_init__(self) -> None:
        f = self.forgetting
        if not (isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f) and 0.0 < f <= 1.0):
            raise ConfigError("rls.forgetting", f, "allowed: a forgetting factor in (0, 1]")
        if not isinstance(self.update_every, int) or isinstance(self.update_every, bool) or self.update_every < 1:
            raise ConfigError("rls.update_every", self.update_every, "allowed: an integer >= 1")
        require_positive("rls.filter_bandwidth", self.filter_bandwidth)
        lo, hi = self.beta_grid
        require_positive("rls.beta_grid[0]", lo)
        if not (isinstance(hi, (int, float)) and math.isfinite(hi) and hi > lo):
            raise ConfigError("rls.beta_grid[1]", hi, f"allowed: a finite number > beta_grid[0] = {lo:g}")
        n = self.grid_points
        if not isinstance(n, int) or isinstance(n, bool) or not 3 <= n <= 401:
            raise ConfigError("rls.grid_points", self.grid_points, "allowed: an integer in [3, 401]")
        if not isinstance(self.estimate_damping, bool):
            raise ConfigError("rls.estimate_damping", self.estimate_damping, "allowed: true or false")
        if self.equation_error_std is not None:
            require_positive("rls.equation_error_std", self.equation_error_std)
        require_positive("rls.min_equation_error_std", self.min_equation_error_std)
        for i, v in enumerate(self.initial_relative_std):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"rls.initial_relative_std[{i}]", v,
                                  "allowed: a finite number > 0 (the initial covariance must be positive definite)")
        if self.initial_covariance is not None:
            _require_pd("rls.initial_covariance", self.initial_covariance, 2 if self.estimate_damping else 1)
        require_positive("rls.beta_prior_std", self.beta_prior_std)
        require_positive("rls.min_relative_std", self.min_relative_std)
        require_nonnegative("rls.excitation_threshold", self.excitation_threshold)


PROBE_SIGNALS = ("none", "reference", "input")


@dataclass(frozen=True)
class ProbeSettings:
    """An optional probing signal that makes beta observable during the hold.

    A sine of ``amplitude`` at ``frequency`` on the reference position (``"reference"``, [m]) or
    on the commanded force (``"input"``, [N]), over [start, end] (default: the hold), faded in
    and out over ``taper`` seconds (a sin^2 window) so that it starts and ends smoothly. Its
    cost in J is measured, never assumed (:mod:`graspsim.experiments.identify`).
    """

    signal: str = "none"
    """Where the probe goes: ``"none"``, ``"reference"`` (amplitude in m) or ``"input"`` (in N)."""
    amplitude: float = 0.0
    """Amplitude in [m] (reference) or [N] (input)."""
    frequency: float = 1.0
    """Frequency in [Hz]."""
    start: float | None = None
    """Start time in [s]; None: the reference's hold start."""
    end: float | None = None
    """End time in [s]; None: the reference's hold end."""
    taper: float = 0.25
    """Fade-in and fade-out time in [s]."""

    def __post_init__(self) -> None:
        require_choice("probe.signal", self.signal, PROBE_SIGNALS)
        require_nonnegative("probe.amplitude", self.amplitude)
        require_positive("probe.frequency", self.frequency)
        for name in ("start", "end"):
            if getattr(self, name) is not None:
                require_nonnegative(f"probe.{name}", getattr(self, name))
        require_nonnegative("probe.taper", self.taper)

    def samples(self, t: np.ndarray, reference_spec) -> np.ndarray:
        """The probe at the times ``t`` [s] (N,), in its own unit; zero outside [start, end]."""
        t = np.asarray(t, float)
        if self.signal == "none" or self.amplitude == 0.0:
            return np.zeros_like(t)
        t0 = reference_spec.hold_start if self.start is None else self.start
        t1 = reference_spec.hold_end if self.end is None else self.end
        if t1 <= t0:
            return np.zeros_like(t)
        tau = np.clip(t - t0, 0.0, None)
        w = np.ones_like(t)
        if self.taper > 0:
            up = np.clip((t - t0) / self.taper, 0.0, 1.0)
            down = np.clip((t1 - t) / self.taper, 0.0, 1.0)
            w = np.sin(0.5 * np.pi * np.minimum(up, down)) ** 2
        w[(t < t0) | (t > t1)] = 0.0
        return self.amplitude * w * np.sin(2.0 * np.pi * self.frequency * tau)


# =============================================================================================
# building an estimator for a scenario
# =============================================================================================


def _noise_levels(scenario):
    """(sigma_w [N], sigma_p [m], sigma_v [m/s]) of the scenario's noise, scaled on the belief."""
    tis = scenario.belief  # the controllers' model, never the plant (presets)
    n = scenario.noise
    return (n.input_pct / 100 * tis.peak_force, n.output_pct / 100 * tis.max_position,
            n.output_pct / 100 * tis.max_velocity)


def joint_ekf_params(scenario, settings: JointEKFSettings = JointEKFSettings()) -> tuple[np.ndarray, np.ndarray]:
    """(params, initial state) of the joint EKF for ``scenario`` (layouts in the module docstring)."""
    st = settings
    sw0, sp0, sv0 = _noise_levels(scenario)
    sw = max(st.input_std if st.input_std is not None else sw0, st.min_input_std)
    sp = max(st.position_std if st.position_std is not None else sp0, st.min_position_std)
    sv = max(st.velocity_std if st.velocity_std is not None else sv0, st.min_velocity_std)
    m, d, a, b, peak = scenario.belief.as_array()
    npar = st.n_parameters
    use_v = 1.0 if scenario.conventions.measurement == "position_velocity" else 0.0
    ep = np.zeros(EKF_PARAMS)
    ep[:HEAD] = (KIND_EKF, m, d, scenario.conventions.sample_period, peak, a, b, npar)
    ep[8:12] = (sw * sw, sp * sp, sv * sv, use_v)
    ep[12:15] = np.square(st.walk_std) if st.learn else 0.0
    box = math.log(100.0)
    for i, v in enumerate((a, b, d)):
        ep[15 + 2 * i] = math.log(v) - box
        ep[16 + 2 * i] = math.log(v) + box
    s = np.zeros(EKF_STATE)
    s[2:5] = (math.log(a), math.log(b), math.log(d))
    P = np.zeros((NMAX, NMAX))
    P[0, 0] = st.initial_std[0] ** 2
    P[1, 1] = st.initial_std[1] ** 2
    if not st.learn:
        pass  # the parameters known: no prior spread, no walk
    elif st.initial_covariance is not None:
        P[2:2 + npar, 2:2 + npar] = _require_pd("ekf.initial_covariance", st.initial_covariance, npar)
    else:
        for i in range(npar):
            P[2 + i, 2 + i] = st.initial_std[2 + i] ** 2
    s[_P:_P + NMAX * NMAX] = P.ravel()
    return ep, s


def filter_matrices(bandwidth: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi (3, 3), Gamma (3,)) of H(s) = lambda^3/(s + lambda)^3, state (w, w', w''), exact for a held input."""
    from scipy.linalg import expm

    lam = bandwidth
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-lam**3, -3 * lam**2, -3 * lam]])
    Phi = expm(A * dt)
    # held input x: the steady state is (x, 0, 0), so x_{k+1} = Phi x_k + (I - Phi) (x, 0, 0)
    Gamma = (np.eye(3) - Phi)[:, 0]
    return Phi, Gamma


def equation_error_std(scenario, settings: RLSSettings) -> float:
    """sigma_e [N]: std of the filtered equation's error from the noise levels, per update.

    The input noise (white, held, std sigma_w) reaches y through H, the position noise (sigma_p)
    through m s^2 H (+ d s H when d is known); their variances are the noise variances times the
    sum of the squared impulse responses of the discretised filters. Consecutive updates are
    ``update_every`` samples apart while the filtered noise is correlated over about 3/lambda,
    so the variance is multiplied by the integrated autocorrelation at that lag (the RLS treats
    updates as independent; without this its covariance would be over-confident by that factor).
    The errors in the regressor H[e^{beta p} - 1] (noise inside a nonlinearity) are neglected.
    """
    if settings.equation_error_std is not None:
        return max(settings.equation_error_std, settings.min_equation_error_std)
    resp = _impulse_responses(settings.filter_bandwidth, scenario.conventions.sample_period)
    m, d = scenario.belief.mass, scenario.belief.damping
    sw, sp, _ = _noise_levels(scenario)
    h_u = resp[:, 0]
    h_p = m * resp[:, 2] + (0.0 if settings.estimate_damping else d * resp[:, 1])
    # per stream: variance times its integrated autocorrelation at lag multiples of update_every
    # (the input noise through the low-pass H is correlated over many updates; the position noise
    # through the band-pass m s^2 H sums to about zero over lags, floored at its own variance)
    var = (sw**2 * np.sum(h_u**2) * _autocorr(h_u, settings.update_every)
           + sp**2 * np.sum(h_p**2) * _autocorr(h_p, settings.update_every))
    if var <= 0.0:
        return settings.min_equation_error_std
    return max(math.sqrt(var), settings.min_equation_error_std)


def _impulse_responses(bandwidth: float, dt: float) -> np.ndarray:
    """(n, 3) responses (w, w', w'') of the discretised H to a unit sample held over one period."""
    Phi, Gamma = filter_matrices(bandwidth, dt)
    n = int(min(max(20.0 / (bandwidth * dt), 100), 2_000_000))
    x = Gamma.copy()
    resp = np.zeros((n, 3))
    for k in range(n):
        resp[k] = x
        x = Phi @ x
    return resp


def excitation_speed(scenario, settings: RLSSettings) -> float:
    """v_min [m/s]: ``excitation_threshold`` stds of the position noise seen through s H."""
    _, sp, _ = _noise_levels(scenario)
    if settings.excitation_threshold == 0.0 or sp == 0.0:
        return 0.0
    resp = _impulse_responses(settings.filter_bandwidth, scenario.conventions.sample_period)
    return settings.excitation_threshold * sp * math.sqrt(float(np.sum(resp[:, 1] ** 2)))


def regressor_floor(scenario, settings: RLSSettings) -> float:
    """c_phi [m]: ``excitation_threshold`` stds of the position noise through H; phi_j = H[e^{beta_j p} - 1]
    learns only above c_phi beta_j (the noise's size in it near p = 0)."""
    _, sp, _ = _noise_levels(scenario)
    if settings.excitation_threshold == 0.0 or sp == 0.0:
        return 0.0
    resp = _impulse_responses(settings.filter_bandwidth, scenario.conventions.sample_period)
    return settings.excitation_threshold * sp * math.sqrt(float(np.sum(resp[:, 0] ** 2)))


def _autocorr(h: np.ndarray, lag: int) -> float:
    """1 + 2 sum_{l >= 1} rho(l lag) of white noise filtered by impulse response ``h`` (>= 1)."""
    e = float(np.sum(h * h))
    tot = 1.0
    lag_k = lag
    while lag_k < h.shape[0]:
        r = float(np.sum(h[:-lag_k] * h[lag_k:])) / e
        tot += 2.0 * r
        lag_k += lag
    return max(tot, 1.0)


def rls_params(scenario, settings: RLSSettings = RLSSettings()) -> tuple[np.ndarray, np.ndarray]:
    """(params, initial state) of the grid RLS for ``scenario`` (layouts in the module docstring)."""
    st = settings
    m, d, a, b, peak = scenario.belief.as_array()
    dt = scenario.conventions.sample_period
    npar = 3 if st.estimate_damping else 2
    G = st.grid_points
    grid = np.linspace(math.log(b * st.beta_grid[0]), math.log(b * st.beta_grid[1]), G)
    se = equation_error_std(scenario, st)
    if st.initial_covariance is not None:
        P0 = _require_pd("rls.initial_covariance", st.initial_covariance, npar - 1)
    else:
        P0 = np.diag(np.square(np.array([st.initial_relative_std[0] * a, st.initial_relative_std[1] * d])[: npar - 1]))
    Phi, Gamma = filter_matrices(st.filter_bandwidth, dt)
    ep = np.zeros(_R_GRID + G)
    ep[:HEAD] = (KIND_RLS, m, d, dt, peak, a, b, npar)
    ep[8:16] = (st.forgetting, se * se, st.update_every, G, st.beta_prior_std**2, float(np.trace(P0)),
                (st.min_relative_std * a) ** 2, (st.min_relative_std * d) ** 2)
    ep[16:25] = Phi.ravel()
    ep[25:28] = Gamma
    ep[28] = st.filter_bandwidth
    ep[29] = excitation_speed(scenario, st)
    ep[30] = regressor_floor(scenario, st)
    ep[_R_GRID:] = grid
    s = np.zeros(_R_HEAD + _R_STRIDE * G)
    s[2:5] = (a, b, d)
    s[5] = P0[0, 0]
    s[7] = b * b * st.beta_prior_std**2
    if npar == 3:
        s[8] = P0[1, 1]
        s[9] = 0.0
    for j in range(G):
        o = _R_HEAD + _R_STRIDE * j
        s[o + 3] = a
        s[o + 4] = d
        s[o + 5] = P0[0, 0]
        if npar == 3:
            s[o + 6] = P0[0, 1]
            s[o + 7] = P0[1, 1]
    return ep, s


def check_estimator(name: str, field: str = "estimator") -> str:
    """Refuse an estimator name that does not exist (:class:`ConfigError`)."""
    require_choice(field, name, ESTIMATORS)
    return name


def estimator_arrays(name: str, scenario, *, ekf: JointEKFSettings = JointEKFSettings(),
                     rls: RLSSettings = RLSSettings()) -> tuple[np.ndarray, np.ndarray]:
    """(params, initial state) of estimator ``name`` (``"joint_ekf"`` or ``"rls"``) for ``scenario``."""
    check_estimator(name)
    return joint_ekf_params(scenario, ekf) if name == "joint_ekf" else rls_params(scenario, rls)


class OnlineEstimator:
    """An estimator of (alpha, beta, d) for any feedback controller: ``correct(y)``, then ``predict(u)``."""

    def __init__(self, name: str, scenario, *, ekf: JointEKFSettings = JointEKFSettings(),
                 rls: RLSSettings = RLSSettings()) -> None:
        self.name = check_estimator(name)
        self.settings = ekf if name == "joint_ekf" else rls
        self.params, self.initial = estimator_arrays(name, scenario, ekf=ekf, rls=rls)
        self.state = self.initial.copy()

    def reset(self) -> None:
        self.state[:] = self.initial

    def correct(self, y1: float, y2: float = float("nan")) -> None:
        """Measurement update with the position [m] and the velocity [m/s] (NaN: not measured)."""
        ident_correct(self.params, self.state, float(y1), float(y2))

    def predict(self, u: float) -> None:
        """Time update under the commanded force ``u`` [N] held over one sample."""
        ident_predict(self.params, self.state, float(u))

    @property
    def parameters(self) -> tuple[float, float, float]:
        """The current (alpha [N], beta [1/m], d [kg/s])."""
        a, b, d = ident_parameters(self.params, self.state)
        return float(a), float(b), float(d)

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of (alpha, beta, d), (3, 3), in SI units squared."""
        out = np.zeros((3, 3))
        ident_covariance(self.params, self.state, out)
        return out

    @property
    def log_covariance(self) -> np.ndarray:
        """The EKF's covariance of the full state (x1, x2, ln alpha, ln beta [, ln d]), (n, n)."""
        if self.params[0] != KIND_EKF:
            raise ValueError("log_covariance is the joint EKF's; the RLS has no state covariance")
        n = 2 + int(self.params[7])
        return self.state[_P:_P + NMAX * NMAX].reshape(NMAX, NMAX)[:n, :n].copy()

    def report(self) -> dict:
        """The final estimates with their sigma: JSON-ready."""
        return estimate_report(self.params, self.state, self.name)


def estimate_report(params: np.ndarray, state: np.ndarray, name: str) -> dict:
    """{"alpha", "beta", "damping", "sigma": {...}, "covariance", "correlation_alpha_beta"} of an estimator state."""
    a, b, d = ident_parameters(params, state)
    C = np.zeros((3, 3))
    ident_covariance(params, state, C)
    sig = np.sqrt(np.clip(np.diag(C), 0.0, None))
    corr = float(C[0, 1] / (sig[0] * sig[1])) if sig[0] > 0 and sig[1] > 0 else 0.0
    out = {"estimator": name, "alpha": float(a), "beta": float(b), "damping": float(d),
           "damping_estimated": bool(params[7] > 2.5),
           "sigma": {"alpha": float(sig[0]), "beta": float(sig[1]), "damping": float(sig[2])},
           "covariance": C.tolist(), "correlation_alpha_beta": corr}
    if params[0] == KIND_EKF:
        n = 2 + int(params[7])
        P = state[_P:_P + NMAX * NMAX].reshape(NMAX, NMAX)[:n, :n]
        out["log_sigma"] = {"alpha": float(math.sqrt(max(P[2, 2], 0.0))), "beta": float(math.sqrt(max(P[3, 3], 0.0)))}
    return out


# =============================================================================================
# replay over a recorded run
# =============================================================================================


def _replay_py(ep, s, y, u, est, cov, xh, states):
    c = np.zeros((3, 3))
    keep = states.shape[0] > 0
    for k in range(y.shape[0]):
        ident_correct(ep, s, y[k, 0], y[k, 1])
        a, b, d = ident_parameters(ep, s)
        est[k, 0] = a
        est[k, 1] = b
        est[k, 2] = d
        x1, x2 = ident_state(ep, s, y[k, 0], y[k, 1])
        xh[k, 0] = x1
        xh[k, 1] = x2
        ident_covariance(ep, s, c)
        for i in range(3):
            for j in range(3):
                cov[k, i, j] = c[i, j]
        if keep:
            for i in range(s.shape[0]):
                states[k, i] = s[i]
        ident_predict(ep, s, u[k])


_replay_jit = None


def replay(params: np.ndarray, initial: np.ndarray, y: np.ndarray, u: np.ndarray, *,
           keep_state: bool = False) -> dict[str, np.ndarray]:
    """Run an estimator over a recorded run, compiled: what it knew at every sample.

    Args:
        params, initial: the estimator's arrays (:func:`estimator_arrays`).
        y: measurements (position [m], velocity [m/s] or NaN), (N, 2); ``Rollout.y``.
        u: commanded forces [N], (N,); ``Rollout.u_cmd``.
        keep_state: also return the raw state after each correction (N, len(initial)).

    Returns:
        dict: ``{"estimate": (N, 3) alpha, beta, d after the correction at t_k; "covariance": (N, 3, 3);
        "state": (N, 2) the state estimate fed back; "raw": (N, len) or (0, len)}``. The same
        correct/predict functions on the same inputs as the closed loop's law.
    """
    global _replay_jit
    if _replay_jit is None:
        from numba import njit

        from graspsim import jitcache

        jitcache.install()
        _replay_jit = njit(cache=True)(_replay_py)
    y = np.ascontiguousarray(y, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    n = y.shape[0]
    est = np.zeros((n, 3))
    cov = np.zeros((n, 3, 3))
    xh = np.zeros((n, 2))
    s = np.array(initial, dtype=float)
    raw = np.zeros((n if keep_state else 0, s.shape[0]))
    _replay_jit(np.asarray(params, float), s, y, u, est, cov, xh, raw)
    return {"estimate": est, "covariance": cov, "state": xh, "raw": raw}


def log_covariances(raw: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The joint EKF's full covariances from :func:`replay`'s ``raw`` states, (N, n, n)."""
    n = 2 + int(params[7])
    return raw[:, _P:_P + NMAX * NMAX].reshape(-1, NMAX, NMAX)[:, :n, :n]


def settings_dict(settings) -> dict:
    return asdict(settings)
