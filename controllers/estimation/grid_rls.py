"""Grid recursive least squares on the filtered Eq. 1 (``estimator="rls"``): alpha, beta [, d], no state.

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
Bias compensation (``regressor_correction``): the measured position y = p + n sits inside the
exponential, and for Gaussian n of std sigma_p, E[e^{beta y}] = e^{beta p} e^{beta^2 sigma_p^2 / 2}; the
regressor is built from e^{beta_j y - beta_j^2 sigma_p^2 / 2} - 1, whose mean is the noise-free one.
Excitation gates: V_j learns only while the filtered speed |s H[p]| is above the noise
(``excitation_threshold``), because holding still the measured motion is the loop's reaction to
its own measurement noise, which biases the profile (errors in variables); alpha_j, d_j learn
while the regressor H[e^{beta_j p} - 1] is above its noise (not at rest, where it is noise).
Covariance management: forgetting in (0, 1]; P is kept between a floor (``min_relative_std``:
never collapses, the estimator stays alert) and its prior (trace(P) <= trace(P_0): never winds
up when nothing excites, as during the hold).


The functions are ``register_jitable`` on the flat arrays of :class:`RLSParams`, :data:`STATE`
and :data:`POINT`, so the same code runs in Python and in the compiled loop;
:mod:`graspsim.controllers.estimation.identification` dispatches to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.estimation.common import noise_levels, require_pd
from graspsim.controllers.estimation.layout import EstimatorHead, layout
from graspsim.errors import ConfigError, require_nonnegative, require_positive

KIND = 2.0
"""``params[0]`` (``kind``) of the grid RLS."""


@dataclass(frozen=True, eq=False)
class RLSParams(EstimatorHead):
    """The grid RLS's parameters (after the common head)."""

    ARRAY_FIELD: ClassVar[str] = "ln_beta_grid"
    forgetting: float
    """lambda_f, the forgetting factor per update."""
    sigma_e2: float
    """sigma_e^2 [N^2], the filtered equation error's variance per update."""
    update_every: float
    """Samples between RLS updates."""
    grid_points: float
    """G, the points of the beta grid."""
    beta_prior_var: float
    """s_beta^2, the prior variance of ln beta."""
    trace_p0: float
    """trace(P_0): the upper limit of trace(P) (no wind-up)."""
    paa_min: float
    """The floor of P_aa [N^2]."""
    pdd_min: float
    """The floor of P_dd [kg^2/s^2]."""
    phi_00: float
    """Phi, the filter H's transition over one sample (row-major, 3 x 3)."""
    phi_01: float
    phi_02: float
    phi_10: float
    phi_11: float
    phi_12: float
    phi_20: float
    phi_21: float
    phi_22: float
    gamma_0: float
    """Gamma, the filter H's input column for a held input (3)."""
    gamma_1: float
    gamma_2: float
    bandwidth: float
    """lambda of H(s) = lambda^3/(s + lambda)^3 [rad/s]."""
    v_min: float
    """The excitation gate's filtered speed [m/s]."""
    c_phi: float
    """The regressor gate [m]: phi_j learns above c_phi beta_j."""
    position_var: float
    """sigma_p^2 [m^2] of the measured position inside the regressor's exponential (0: no correction)."""
    ln_beta_grid: np.ndarray
    """ln beta_j of the grid (G), log-spaced."""


AT = RLSParams.at()
"""Offsets of :class:`RLSParams` in the packed parameters."""
STATE = layout("RLSState", samples=1, last_position=1, alpha=1, beta=1, damping=1, c_aa=1, c_ab=1, c_bb=1,
               c_dd=1, c_ad=1, c_bd=1, h_u=3, h_p=3, grid=0)
"""The state array: samples seen, the last position, the estimate (alpha, beta, d) and its
covariance (aa, ab, bb, dd, ad, bd), H[u] and H[p] (w, w', w''), then one :data:`POINT` per
grid point from ``grid`` on."""
POINT = layout("RLSPoint", h_phi=3, alpha=1, d=1, paa=1, pad=1, pdd=1, v=1)
"""One grid point's block: H[e^{beta_j p} - 1] (3), alpha_j, d_j, their covariance (aa, ad, dd)
and V_j, the forgotten chi-square of beta_j."""


@register_jitable
def _filt3(ep, s, i0, x):
    """Advance the 3-state filter H at ``s[i0:i0+3]`` over one sample with the held input ``x``."""
    f0, f1, f2 = s[i0], s[i0 + 1], s[i0 + 2]
    s[i0] = ep[AT.phi_00] * f0 + ep[AT.phi_01] * f1 + ep[AT.phi_02] * f2 + ep[AT.gamma_0] * x
    s[i0 + 1] = ep[AT.phi_10] * f0 + ep[AT.phi_11] * f1 + ep[AT.phi_12] * f2 + ep[AT.gamma_1] * x
    s[i0 + 2] = ep[AT.phi_20] * f0 + ep[AT.phi_21] * f1 + ep[AT.phi_22] * f2 + ep[AT.gamma_2] * x


@register_jitable
def _rls_update(ep, s):
    """One RLS step at every grid point on the filtered signals of this sample."""
    m, dknown = ep[AT.m], ep[AT.d]
    est_d = ep[AT.n_params] > 2.5
    v = s[STATE.h_p + 1]
    y = s[STATE.h_u] - m * s[STATE.h_p + 2]
    if not est_d:
        y -= dknown * v
    lam = ep[AT.forgetting]
    r = ep[AT.sigma_e2]
    pmax = ep[AT.trace_p0]
    G = int(ep[AT.grid_points])
    excited = abs(v) >= ep[AT.v_min]
    for j in range(G):
        b = STATE.grid + POINT.size * j
        phi = s[b + POINT.h_phi]
        if abs(phi) < ep[AT.c_phi] * np.exp(ep[AT.ln_beta_grid + j]):
            continue  # at rest the regressor is noise: nothing to learn, nothing to forget
        paa = s[b + POINT.paa] / lam
        pad = s[b + POINT.pad] / lam
        pdd = s[b + POINT.pdd] / lam
        if est_d:
            g1 = paa * phi + pad * v
            g2 = pad * phi + pdd * v
            S = r + phi * g1 + v * g2
            eps = y - s[b + POINT.alpha] * phi - s[b + POINT.d] * v
            k1 = g1 / S
            k2 = g2 / S
            s[b + POINT.alpha] += k1 * eps
            s[b + POINT.d] += k2 * eps
            paa -= k1 * g1
            pad -= k1 * g2
            pdd -= k2 * g2
            tr = paa + pdd
        else:
            g1 = paa * phi
            S = r + phi * g1
            eps = y - s[b + POINT.alpha] * phi
            k1 = g1 / S
            s[b + POINT.alpha] += k1 * eps
            paa -= k1 * g1
            tr = paa
        if excited:
            s[b + POINT.v] = lam * s[b + POINT.v] + eps * eps / S
        # covariance management: never above the prior (no wind-up), never below the floor
        if tr > pmax:
            f = pmax / tr
            paa *= f
            pad *= f
            pdd *= f
        paa = max(paa, ep[AT.paa_min])
        if est_d and pdd < ep[AT.pdd_min]:
            pdd = ep[AT.pdd_min]
        s[b + POINT.paa] = paa
        s[b + POINT.pad] = pad
        s[b + POINT.pdd] = pdd


@register_jitable
def _rls_estimate(ep, s):
    """(alpha, beta, d) and their covariance from the grid's profile, into the state's ``alpha`` .. ``c_bd``."""
    G = int(ep[AT.grid_points])
    x0 = np.log(ep[AT.beta0])
    sb2 = ep[AT.beta_prior_var]
    h = ep[AT.ln_beta_grid + 1] - ep[AT.ln_beta_grid]
    jmin = 0
    wmin = np.inf
    for j in range(G):
        dx = ep[AT.ln_beta_grid + j] - x0
        w = s[STATE.grid + POINT.size * j + POINT.v] + dx * dx / sb2
        if w < wmin:
            wmin = w
            jmin = j
    jc = min(max(jmin, 1), G - 2)
    bm = STATE.grid + POINT.size * (jc - 1)
    b0 = STATE.grid + POINT.size * jc
    bp = STATE.grid + POINT.size * (jc + 1)
    xm = ep[AT.ln_beta_grid + jc - 1] - x0
    xc = ep[AT.ln_beta_grid + jc] - x0
    xp = ep[AT.ln_beta_grid + jc + 1] - x0
    wm = s[bm + POINT.v] + xm * xm / sb2
    w0 = s[b0 + POINT.v] + xc * xc / sb2
    wp = s[bp + POINT.v] + xp * xp / sb2
    c2 = (wp - 2.0 * w0 + wm) / (h * h)
    c1 = (wp - wm) / (2.0 * h)
    if c2 > 0.0:
        delta = min(max(-c1 / c2, -h), h)
        var_x = min(2.0 / c2, sb2)
    else:
        delta = (jmin - jc) * h
        var_x = sb2
    t = delta / h
    fm, f0, fp = s[bm + POINT.alpha], s[b0 + POINT.alpha], s[bp + POINT.alpha]
    alpha = f0 + 0.5 * t * (fp - fm) + 0.5 * t * t * (fp - 2.0 * f0 + fm)
    slope_a = (0.5 * (fp - fm) + t * (fp - 2.0 * f0 + fm)) / h
    jn = jc + int(np.floor(t + 0.5))
    bn = STATE.grid + POINT.size * jn
    beta = np.exp(ep[AT.ln_beta_grid + jc] + delta)
    s[STATE.alpha] = alpha
    s[STATE.beta] = beta
    s[STATE.c_aa] = s[bn + POINT.paa] + slope_a * slope_a * var_x
    s[STATE.c_ab] = beta * slope_a * var_x
    s[STATE.c_bb] = beta * beta * var_x
    if ep[AT.n_params] > 2.5:
        gm, g0, gp = s[bm + POINT.d], s[b0 + POINT.d], s[bp + POINT.d]
        s[STATE.damping] = g0 + 0.5 * t * (gp - gm) + 0.5 * t * t * (gp - 2.0 * g0 + gm)
        slope_d = (0.5 * (gp - gm) + t * (gp - 2.0 * g0 + gm)) / h
        s[STATE.c_dd] = s[bn + POINT.pdd] + slope_d * slope_d * var_x
        s[STATE.c_ad] = s[bn + POINT.pad] + slope_a * slope_d * var_x
        s[STATE.c_bd] = beta * slope_d * var_x
    else:
        s[STATE.damping] = ep[AT.d]
        s[STATE.c_dd] = 0.0
        s[STATE.c_ad] = 0.0
        s[STATE.c_bd] = 0.0


@register_jitable
def rls_correct(ep, s, y1, y2):
    """Take the measured position ``y1`` [m]; every ``update_every`` samples, an RLS step and new estimates."""
    s[STATE.last_position] = y1
    k = int(s[STATE.samples])
    every = int(ep[AT.update_every])
    if k > 0 and k % every == 0:
        _rls_update(ep, s)
        _rls_estimate(ep, s)


@register_jitable
def rls_predict(ep, s, u):
    """Advance the regression filters over one sample with the command ``u`` [N] and the last position."""
    umax = ep[AT.peak_force]
    ua = min(max(u, -umax), umax)
    _filt3(ep, s, STATE.h_u, ua)
    p = s[STATE.last_position]
    _filt3(ep, s, STATE.h_p, p)
    G = int(ep[AT.grid_points])
    for j in range(G):
        bj = np.exp(ep[AT.ln_beta_grid + j])
        # E[e^{b (p + n)}] = e^{b p} e^{b^2 sigma_p^2 / 2} for Gaussian n: the correction makes the
        # regressor's mean the noise-free e^{b p} - 1 (exactly 0 when position_var is 0)
        _filt3(ep, s, STATE.grid + POINT.size * j, np.exp(bj * p - 0.5 * bj * bj * ep[AT.position_var]) - 1.0)
    s[STATE.samples] += 1.0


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
    regressor_correction: bool = True
    """Correct the regressor for the position noise inside its exponential: with y = p + n and n
    Gaussian of std sigma_p (the scenario's, as the filter assumes), E[e^{beta y}] = e^{beta p}
    e^{beta^2 sigma_p^2 / 2}, so e^{beta_j y - beta_j^2 sigma_p^2 / 2} - 1 has the noise-free mean
    (bias compensation of the errors in variables); false: the raw e^{beta_j y} - 1."""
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
        if not isinstance(self.regressor_correction, bool):
            raise ConfigError("rls.regressor_correction", self.regressor_correction, "allowed: true or false")
        if self.equation_error_std is not None:
            require_positive("rls.equation_error_std", self.equation_error_std)
        require_positive("rls.min_equation_error_std", self.min_equation_error_std)
        for i, v in enumerate(self.initial_relative_std):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"rls.initial_relative_std[{i}]", v,
                                  "allowed: a finite number > 0 (the initial covariance must be positive definite)")
        if self.initial_covariance is not None:
            require_pd("rls.initial_covariance", self.initial_covariance, 2 if self.estimate_damping else 1)
        require_positive("rls.beta_prior_std", self.beta_prior_std)
        require_positive("rls.min_relative_std", self.min_relative_std)
        require_nonnegative("rls.excitation_threshold", self.excitation_threshold)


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
    sw, sp, _ = noise_levels(scenario)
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
    _, sp, _ = noise_levels(scenario)
    if settings.excitation_threshold == 0.0 or sp == 0.0:
        return 0.0
    resp = _impulse_responses(settings.filter_bandwidth, scenario.conventions.sample_period)
    return settings.excitation_threshold * sp * math.sqrt(float(np.sum(resp[:, 1] ** 2)))


def regressor_floor(scenario, settings: RLSSettings) -> float:
    """c_phi [m]: ``excitation_threshold`` stds of the position noise through H; phi_j = H[e^{beta_j p} - 1]
    learns only above c_phi beta_j (the noise's size in it near p = 0)."""
    _, sp, _ = noise_levels(scenario)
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
    """(params, initial state) of the grid RLS for ``scenario`` (:class:`RLSParams`, :data:`STATE`, :data:`POINT`)."""
    st = settings
    m, d, a, b, peak = scenario.belief.as_array()
    dt = scenario.conventions.sample_period
    npar = 3 if st.estimate_damping else 2
    G = st.grid_points
    grid = np.linspace(math.log(b * st.beta_grid[0]), math.log(b * st.beta_grid[1]), G)
    se = equation_error_std(scenario, st)
    if st.initial_covariance is not None:
        P0 = require_pd("rls.initial_covariance", st.initial_covariance, npar - 1)
    else:
        P0 = np.diag(np.square(np.array([st.initial_relative_std[0] * a, st.initial_relative_std[1] * d])[: npar - 1]))
    Phi, Gamma = filter_matrices(st.filter_bandwidth, dt)
    phi = {f"phi_{i}{j}": Phi[i, j] for i in range(3) for j in range(3)}
    ep = RLSParams(kind=KIND, m=m, d=d, dt=dt, peak_force=peak, alpha0=a, beta0=b, n_params=npar,
                   forgetting=st.forgetting, sigma_e2=se * se, update_every=st.update_every, grid_points=G,
                   beta_prior_var=st.beta_prior_std**2, trace_p0=float(np.trace(P0)),
                   paa_min=(st.min_relative_std * a) ** 2, pdd_min=(st.min_relative_std * d) ** 2, **phi,
                   gamma_0=Gamma[0], gamma_1=Gamma[1], gamma_2=Gamma[2], bandwidth=st.filter_bandwidth,
                   v_min=excitation_speed(scenario, st), c_phi=regressor_floor(scenario, st),
                   position_var=noise_levels(scenario)[1] ** 2 if st.regressor_correction else 0.0,
                   ln_beta_grid=grid).pack()
    s = np.zeros(STATE.grid + POINT.size * G)
    s[STATE.alpha:STATE.damping + 1] = (a, b, d)
    s[STATE.c_aa] = P0[0, 0]
    s[STATE.c_bb] = b * b * st.beta_prior_std**2
    if npar == 3:
        s[STATE.c_dd] = P0[1, 1]
        s[STATE.c_ad] = 0.0
    for j in range(G):
        o = STATE.grid + POINT.size * j
        s[o + POINT.alpha] = a
        s[o + POINT.d] = d
        s[o + POINT.paa] = P0[0, 0]
        if npar == 3:
            s[o + POINT.pad] = P0[0, 1]
            s[o + POINT.pdd] = P0[1, 1]
    return ep, s
