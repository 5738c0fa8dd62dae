"""An extended Kalman filter of the jaw state from what the scenario measures (Eq. 2-3).

Model, discretised at the sample period dt (the control is held over it):

* mean: one classical RK4 step of Eq. 3 (:func:`graspsim.integrator.rk4_step`, the
  plant's own integrator) under the commanded force, limited to +-peak force;
* covariance: P <- F P F^T + Q with F = I + A dt + (A dt)^2 / 2 the transition of the
  linearisation A(x1) = [[0, 1], [-k(x1)/m, -d/m]], k = alpha beta exp(beta x1)
  (:func:`graspsim.tissues.exponential.tissue_stiffness`), and Q = sigma_w^2 G G^T for a force
  disturbance of std sigma_w held over the period, G = (dt^2 / (2m), dt/m);
* measurement: y1 = x1 + v_p, v_p ~ N(0, sigma_p^2) and, where the scenario measures it (the
  ``position_velocity`` convention, the paper's), y2 = x2 + v_v, v_v ~ N(0, sigma_v^2), processed
  one after the other (two scalar updates, :func:`graspsim.controllers.estimation.kalman.scalar_update`:
  the noises are independent). The velocity is used
  by default wherever it is measured (``EKFSettings.use_velocity``): a filter that throws it away
  is a handicapped baseline beside the joint EKF, which uses it. With learning off (zero prior
  covariance and random walk of the parameters) the joint EKF of
  :mod:`graspsim.controllers.estimation.identification` is this filter.

Each sample the filter first corrects with y_k (giving x_hat_{k|k}), then predicts
with u_k (x_hat_{k+1|k}). The filter state is the flat float64 array
``(x1, x2, P (2 x 2, row-major), scratch (2))`` (:data:`STATE`) and its parameters the packed
:class:`EKFParams` (read through :data:`AT`), so the same
``register_jitable`` functions run in Python and inside the compiled loop
(:data:`graspsim.controllers.core.laws.TABLE_EKF`).

**Any believed tissue model**: :func:`ekf_n_correct` and
:func:`ekf_n_predict` are the same filter on the n-state model x = (x1, x2, z_1..z_n) of a
belief of :mod:`graspsim.tissues` (n = ``n_internal``; law
:data:`graspsim.controllers.core.laws.TABLE_EKF_TISSUE`). The mean is one classical RK4 step of the
model's dynamics (:func:`graspsim.tissues.dispatch.rk4_step`, the model's own force and
internal rates, the physics layer's source). The covariance transition is, as above,
F = I + A dt + (A dt)^2 / 2 with A the Jacobian of the continuous dynamics at the prior mean:
its jaw rows analytic from Eq. 1 (dx1'/dx = e_2; dx2'/dx = -(dF/dx + d e_2)/m), dF/dx and the
internal rates' rows by central finite differences of the model's functions (step
1e-6 max(1, |x_j|); the models give no derivatives, and complex steps do not pass through
Hunt-Crossley's |x|). This is the 2-state filter's own transition, so on the exponential law
the generic filter is the specialised one up to the difference error of dF/dx1 (~1e-11
relative; ``tests/test_belief.py`` checks 1e-9); it differs from the exact Jacobian of the
RK4 step by O((A dt)^3) (~1e-10 at 0.1 ms). Q = sigma_w^2 G G^T, G = (dt^2/(2m), dt/m,
dt^2/(2m) dz_i'/dx2): the held force disturbance enters x2, x1 through it, and each z_i
through its rate's dependence on x2. Filter state ``(x (nx), P (nx^2, row-major), scratch)``
(:func:`ekf_n_layout`), parameters the packed :class:`EKFNParams` (:data:`N_AT`). The
exponential belief keeps the specialised 2-state filter (its numbers bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.core.lawparams import LawParams
from graspsim.controllers.estimation.kalman import scalar_update
from graspsim.controllers.estimation.layout import layout
from graspsim.errors import ConfigError, require_nonnegative, require_positive
from graspsim.integrator import rk4_step
from graspsim.tissues import dispatch
from graspsim.tissues.exponential import tissue_stiffness


@dataclass(frozen=True, eq=False)
class EKFParams(LawParams):
    """The 2-state filter's parameters: the believed plant, the sample period and the noise it assumes."""

    m: float
    """The model's jaw mass [kg]."""
    d: float
    """The model's damping [kg/s]."""
    alpha: float
    """The model's alpha [N] (Eq. 1)."""
    beta: float
    """The model's beta [1/m] (Eq. 1)."""
    dt: float
    """Sample period [s]."""
    q_w: float
    """Input noise variance sigma_w^2 [N^2] (process noise)."""
    r_p: float
    """Position noise variance sigma_p^2 [m^2]."""
    peak_force: float
    """The actuator's limit [N]: the command is clipped to it, as the plant does."""
    r_v: float
    """Velocity noise variance sigma_v^2 [m^2/s^2]."""
    use_velocity: float
    """1: correct with the measured velocity too; 0: the position alone."""


AT = EKFParams.at()
"""Offsets of :class:`EKFParams` in the packed parameters."""

STATE = layout("EKFState", x=2, P=4, row=2)
"""The 2-state filter's state: x1, x2, P (2 x 2, row-major), the update's scratch row."""
N_STATE = STATE.size
"""Length of the filter state."""


@register_jitable(inline="always")
def ekf_correct(params, state, y1, y2):
    """Measurement update with the position ``y1`` [m] and, if used and not NaN, the velocity
    ``y2`` [m/s], in place (two scalar updates: the noises are independent); returns nothing."""
    scalar_update(state, STATE.x, STATE.P, 2, 2, 0, y1, params[AT.r_p], STATE.row)
    if params[AT.use_velocity] > 0.5 and not np.isnan(y2):
        scalar_update(state, STATE.x, STATE.P, 2, 2, 1, y2, params[AT.r_v], STATE.row)


@register_jitable(inline="always")
def ekf_predict(params, state, u):
    """Time update over one sample under the held force ``u`` [N], in place."""
    m, d, alpha, beta = params[AT.m], params[AT.d], params[AT.alpha], params[AT.beta]
    dt, qw, umax = params[AT.dt], params[AT.q_w], params[AT.peak_force]
    ua = min(max(u, -umax), umax)
    x1, x2 = state[0], state[1]
    p11, p12, p22 = state[STATE.P], state[STATE.P + 1], state[STATE.P + 3]
    # F = I + A dt + (A dt)^2/2 with A = [[0, 1], [a21, a22]]
    a21 = -tissue_stiffness(x1, alpha, beta) / m
    a22 = -d / m
    h2 = 0.5 * dt * dt
    f11 = 1.0 + h2 * a21
    f12 = dt + h2 * a22
    f21 = dt * a21 + h2 * a22 * a21
    f22 = 1.0 + dt * a22 + h2 * (a21 + a22 * a22)
    # FP
    b11 = f11 * p11 + f12 * p12
    b12 = f11 * p12 + f12 * p22
    b21 = f21 * p11 + f22 * p12
    b22 = f21 * p12 + f22 * p22
    g1 = h2 / m
    g2 = dt / m
    q12 = b11 * f21 + b12 * f22 + qw * g1 * g2
    state[STATE.P] = b11 * f11 + b12 * f12 + qw * g1 * g1
    state[STATE.P + 1] = q12
    state[STATE.P + 2] = q12
    state[STATE.P + 3] = b21 * f21 + b22 * f22 + qw * g2 * g2
    x1n, x2n = rk4_step(x1, x2, ua, dt, m, d, alpha, beta)
    state[0] = x1n
    state[1] = x2n


@dataclass(frozen=True)
class EKFSettings:
    """Noise levels the filter assumes (standard deviations, SI units)."""

    input_std: float | None = None
    """sigma_w: force disturbance in [N]; None: the scenario's input noise level."""
    position_std: float | None = None
    """sigma_p: position measurement noise in [m]; None: the scenario's output noise level."""
    velocity_std: float | None = None
    """sigma_v: velocity measurement noise in [m/s]; None: the scenario's output noise level."""
    use_velocity: bool | None = None
    """Correct with the measured velocity too; None: wherever the scenario measures it
    (``position_velocity``); False: the position alone (the filter before the velocity was used)."""
    min_input_std: float = 0.05
    """Floor on sigma_w in [N] (0.1 % of 50 N): keeps the gain from collapsing to zero."""
    min_position_std: float = 1e-6
    """Floor on sigma_p in [m]: keeps the innovation variance positive without noise."""
    min_velocity_std: float = 1e-6
    """Floor on sigma_v in [m/s]."""
    initial_std: tuple[float, float] = (1e-6, 1e-6)
    """Std of the initial estimate (x1 [m], x2 [m/s]): Sec. V starts at rest at x(0) = 0, known."""

    def __post_init__(self) -> None:
        if self.input_std is not None:
            require_nonnegative("ekf.input_std", self.input_std)
        if self.position_std is not None:
            require_nonnegative("ekf.position_std", self.position_std)
        if self.velocity_std is not None:
            require_nonnegative("ekf.velocity_std", self.velocity_std)
        if self.use_velocity is not None and not isinstance(self.use_velocity, bool):
            raise ConfigError("ekf.use_velocity", self.use_velocity,
                              "allowed: true, false or null (wherever the scenario measures it)")
        require_positive("ekf.min_input_std", self.min_input_std)
        require_positive("ekf.min_position_std", self.min_position_std)
        require_positive("ekf.min_velocity_std", self.min_velocity_std)
        require_positive("ekf.initial_std[0]", self.initial_std[0])
        require_positive("ekf.initial_std[1]", self.initial_std[1])

    def resolve(self, scenario) -> tuple[float, float, float, bool]:
        """(sigma_w [N], sigma_p [m], sigma_v [m/s], use the velocity) for ``scenario``."""
        tis = scenario.belief  # noise scales of the model (its peak force is the actuator's)
        n = scenario.noise
        sw = self.input_std if self.input_std is not None else n.input_pct / 100 * tis.peak_force
        sp = self.position_std if self.position_std is not None else n.output_pct / 100 * tis.max_position
        sv = self.velocity_std if self.velocity_std is not None else n.output_pct / 100 * tis.max_velocity
        measured = scenario.conventions.measurement == "position_velocity"
        use_v = measured if self.use_velocity is None else self.use_velocity
        if use_v and not measured:
            raise ConfigError("ekf.use_velocity", True,
                              f"allowed: false when the scenario measures {scenario.conventions.measurement!r}")
        return (max(sw, self.min_input_std), max(sp, self.min_position_std),
                max(sv, self.min_velocity_std), bool(use_v))


def initial_state(settings: EKFSettings, x0=(0.0, 0.0)) -> np.ndarray:
    """The filter state (:data:`STATE`) at the start: x0 with the settings' initial std."""
    s1, s2 = settings.initial_std
    return np.array([x0[0], x0[1], s1 * s1, 0.0, 0.0, s2 * s2, 0.0, 0.0])


def ekf_params(scenario, settings: EKFSettings = EKFSettings()) -> np.ndarray:
    """The filter's packed :class:`EKFParams` for ``scenario``."""
    sw, sp, sv, use_v = settings.resolve(scenario)
    m, d, a, b, peak = scenario.belief.as_array()  # the model, never the plant (presets)
    return EKFParams(m=m, d=d, alpha=a, beta=b, dt=scenario.conventions.sample_period, q_w=sw**2, r_p=sp**2,
                     peak_force=peak, r_v=sv**2, use_velocity=float(use_v)).pack()


class _Filter:
    """correct / predict / update of a filter whose arrays are ``params`` and ``state``: the same
    functions the closed loop's law calls (``_correct``, ``_predict``); its estimate is ``state[:nx]``."""

    nx = 2
    _correct = _predict = None  # the filter's register_jitable functions, set by each subclass

    def correct(self, y1: float, y2: float = float("nan")) -> np.ndarray:
        """Measurement update with the position ``y1`` [m] (and the velocity ``y2`` [m/s], used if
        the filter uses it and it is not NaN); returns x_hat_{k|k} (nx,)."""
        type(self)._correct(self.params, self.state, float(y1), float(y2))
        return self.state[: self.nx].copy()

    def predict(self, u: float) -> None:
        """Time update under the commanded force ``u`` [N] held over one sample."""
        type(self)._predict(self.params, self.state, float(u))

    def update(self, y1: float, u: float, y2: float = float("nan")) -> np.ndarray:
        """correct(y1, y2) then predict(u); returns the filtered estimate x_hat_{k|k} (nx,)."""
        x = self.correct(y1, y2)
        self.predict(u)
        return x


class ExtendedKalmanFilter(_Filter):
    """EKF of (x1, x2) from the position: ``reset(x0, P0)``, then ``update(y1, u)`` each sample."""

    _correct, _predict = staticmethod(ekf_correct), staticmethod(ekf_predict)

    def __init__(self, scenario, settings: EKFSettings = EKFSettings()) -> None:
        self.settings = settings
        self.params = ekf_params(scenario, settings)
        self.state = np.zeros(N_STATE)
        self.reset()

    def reset(self, x0=(0.0, 0.0), P0=None) -> None:
        """Start at ``x0`` (m, m/s) with covariance ``P0`` (2, 2); default from ``settings.initial_std``."""
        if P0 is None:
            P0 = np.diag(np.square(self.settings.initial_std))
        P0 = np.asarray(P0, float)
        p12 = 0.5 * (P0[0, 1] + P0[1, 0])
        self.state[:] = (x0[0], x0[1], P0[0, 0], p12, p12, P0[1, 1], 0.0, 0.0)

    @property
    def covariance(self) -> np.ndarray:
        return self.state[STATE.P:STATE.P + 4].reshape(2, 2).copy()

    def filter(self, y1: np.ndarray, u: np.ndarray, y2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Run over a record: (x_hat_{k|k} (N, 2), P_{k|k} (N, 2, 2)) from positions, commands and
        (optionally) velocities (N,)."""
        n = len(y1)
        xs = np.zeros((n, 2))
        Ps = np.zeros((n, 2, 2))
        _filter_loop(self.params, self.state, np.asarray(y1, float), _velocities(y2, n), np.asarray(u, float),
                     xs, Ps)
        return xs, Ps


def _velocities(y2, n: int) -> np.ndarray:
    return np.full(n, np.nan) if y2 is None else np.asarray(y2, float)


def filter_record(
    params: np.ndarray, initial: np.ndarray, y1: np.ndarray, u: np.ndarray, y2: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Replay a filter over a recorded run: (x_hat_{k|k} (N, 2), P_{k|k} (N, 2, 2)).

    ``params`` and ``initial`` are the filter's parameter array and its state at k = 0 (layout in
    the module docstring), ``y1`` the measured positions [m], ``u`` the commands [N] and ``y2`` the
    measured velocities [m/s] (None: not measured), (N,). The
    same correct/predict functions on the same inputs as the closed loop's law: the estimate the
    controller had at every sample.
    """
    n = len(y1)
    xs = np.zeros((n, 2))
    Ps = np.zeros((n, 2, 2))
    _filter_loop(np.asarray(params, float), np.array(initial, float), np.asarray(y1, float), _velocities(y2, n),
                 np.asarray(u, float), xs, Ps)
    return xs, Ps


def _filter_loop_py(params, state, y1, y2, u, xs, Ps):
    for k in range(y1.shape[0]):
        ekf_correct(params, state, y1[k], y2[k])
        xs[k, 0] = state[0]
        xs[k, 1] = state[1]
        Ps[k, 0, 0] = state[STATE.P]
        Ps[k, 0, 1] = state[STATE.P + 1]
        Ps[k, 1, 0] = state[STATE.P + 2]
        Ps[k, 1, 1] = state[STATE.P + 3]
        ekf_predict(params, state, u[k])


def _filter_loop(*args):
    global _filter_loop_jit
    if _filter_loop_jit is None:
        from numba import njit

        from graspsim import jitcache

        jitcache.install()  # cached under the digest of every source it may inline, so edits recompile
        _filter_loop_jit = njit(cache=True)(_filter_loop_py)
    return _filter_loop_jit(*args)


_filter_loop_jit = None


# ----------------------------------------------------------------------------- n-state filter

FD_STEP = 1e-6
"""Relative step of the central differences of the model's force and rates (module docstring)."""
INITIAL_INTERNAL_STD = 1e-6
"""Std of the initial internal states (their units, N for QLV): the tissue starts at rest, known."""


@dataclass(frozen=True, eq=False)
class EKFNParams(LawParams):
    """The n-state filter's parameters: the believed jaw, the noise it assumes and the believed
    tissue model (its registry index and packed values)."""

    ARRAY_FIELD = "prm"

    m: float
    """The model's jaw mass [kg]."""
    d: float
    """The model's damping [kg/s]."""
    dt: float
    """Sample period [s]."""
    q_w: float
    """Input noise variance sigma_w^2 [N^2] (process noise)."""
    r_p: float
    """Position noise variance sigma_p^2 [m^2]."""
    peak_force: float
    """The actuator's limit [N]."""
    model: float
    """The belief's index in :mod:`graspsim.tissues.dispatch`."""
    nx: float
    """State dimension 2 + n_internal."""
    fd_step: float
    """Relative step of the central differences (:data:`FD_STEP`)."""
    r_v: float
    """Velocity noise variance sigma_v^2 [m^2/s^2]."""
    use_velocity: float
    """1: correct with the measured velocity too; 0: the position alone."""
    prm: np.ndarray
    """The belief's packed tissue values (:meth:`graspsim.tissues.base.TissueRecord.packed`)."""


N_AT = EKFNParams.at()
"""Offsets of :class:`EKFNParams` in the packed parameters."""


def ekf_n_layout(nx: int) -> int:
    """Length of the n-state filter's state: x (nx), P (nx^2), then scratch (7 nx + 3 nx^2)."""
    return 8 * nx + 4 * nx * nx


@register_jitable
def ekf_n_correct(params, state, y1, y2):
    """Measurement update of the n-state filter with the position ``y1`` [m] and, if used and not
    NaN, the velocity ``y2`` [m/s], in place."""
    nx = int(params[N_AT.nx])
    row = nx + nx * nx + 5 * nx + 3 * nx * nx  # scratch (ekf_n_layout)
    scalar_update(state, 0, nx, nx, nx, 0, y1, params[N_AT.r_p], row)
    if params[N_AT.use_velocity] > 0.5 and not np.isnan(y2):
        scalar_update(state, 0, nx, nx, nx, 1, y2, params[N_AT.r_v], row)


@register_jitable
def ekf_n_predict(params, state, u):
    """Time update of the n-state filter over one sample under the held force ``u`` [N], in place."""
    m, d, dt, qw, umax = params[N_AT.m], params[N_AT.d], params[N_AT.dt], params[N_AT.q_w], params[N_AT.peak_force]
    model = params[N_AT.model]
    nx = int(params[N_AT.nx])
    step = params[N_AT.fd_step]
    prm = params[N_AT.prm:]
    ua = min(max(u, -umax), umax)
    n2 = nx * nx
    po = nx
    wo = nx + n2  # RK4 work (5 nx)
    ao = wo + 5 * nx  # A, then F (nx^2 each)
    fo = ao + n2
    bo = fo + n2  # F P
    xo = bo + n2  # perturbed state (nx)
    ro = xo + nx  # rates at +step (nx), at -step (nx)
    # A: the Jacobian of the continuous dynamics at the prior mean (module docstring)
    for j in range(nx):
        for i in range(nx):
            state[xo + i] = state[i]
        e = step * max(1.0, abs(state[j]))
        state[xo + j] = state[j] + e
        zp = state[xo + 2:xo + nx]
        fp = dispatch.force(model, state[xo], state[xo + 1], zp, prm)
        for i in range(nx - 2):
            state[ro + i] = dispatch.internal_rate(model, i, state[xo], state[xo + 1], zp, prm)
        state[xo + j] = state[j] - e
        fm = dispatch.force(model, state[xo], state[xo + 1], zp, prm)
        state[ao + j] = 1.0 if j == 1 else 0.0
        state[ao + nx + j] = -((fp - fm) / (2.0 * e) + (d if j == 1 else 0.0)) / m
        for i in range(nx - 2):
            rm = dispatch.internal_rate(model, i, state[xo], state[xo + 1], zp, prm)
            state[ao + (2 + i) * nx + j] = (state[ro + i] - rm) / (2.0 * e)
    # F = I + A dt + (A dt)^2 / 2
    h2 = 0.5 * dt * dt
    for i in range(nx):
        for j in range(nx):
            a2 = 0.0
            for k in range(nx):
                a2 += state[ao + i * nx + k] * state[ao + k * nx + j]
            state[fo + i * nx + j] = (1.0 if i == j else 0.0) + dt * state[ao + i * nx + j] + h2 * a2
    # B = F P, then P = B F^T + qw G G^T (upper triangle, mirrored)
    for i in range(nx):
        for j in range(nx):
            b = 0.0
            for k in range(nx):
                b += state[fo + i * nx + k] * state[po + k * nx + j]
            state[bo + i * nx + j] = b
    g0 = h2 / m
    for i in range(nx):
        gi = g0 if i == 0 else (dt / m if i == 1 else g0 * state[ao + i * nx + 1])
        for j in range(i, nx):
            gj = g0 if j == 0 else (dt / m if j == 1 else g0 * state[ao + j * nx + 1])
            p = 0.0
            for k in range(nx):
                p += state[bo + i * nx + k] * state[fo + j * nx + k]
            p = p + qw * gi * gj
            state[po + i * nx + j] = p
            state[po + j * nx + i] = p
    # the mean: one RK4 step of the model under the applied force
    dispatch.rk4_step(model, nx, state[0:nx], ua, dt, m, d, prm, state[wo:wo + 5 * nx])


def ekf_n_params(scenario, settings: EKFSettings = EKFSettings()) -> np.ndarray:
    """The n-state filter's parameters for ``scenario``'s belief (any :mod:`graspsim.tissues` model)."""
    sw, sp, sv, use_v = settings.resolve(scenario)
    rec = scenario.belief_record
    m, d, _, _, peak = scenario.belief.as_array()  # the model, never the plant (presets)
    return EKFNParams(m=m, d=d, dt=scenario.conventions.sample_period, q_w=sw**2, r_p=sp**2, peak_force=peak,
                      model=float(dispatch.index_of(rec)), nx=float(2 + rec.n_internal), fd_step=FD_STEP,
                      r_v=sv**2, use_velocity=float(use_v), prm=rec.packed()).pack()


def ekf_n_initial_state(settings: EKFSettings, nx: int, x0=None) -> np.ndarray:
    """The n-state filter's state at the start: x0 (default rest) with the settings' initial std."""
    state = np.zeros(ekf_n_layout(nx))
    if x0 is not None:
        state[:nx] = x0
    std = np.concatenate([settings.initial_std, np.full(nx - 2, INITIAL_INTERNAL_STD)])
    state[nx:nx + nx * nx] = np.diag(std**2).ravel()
    return state


class ExtendedKalmanFilterN(_Filter):
    """The n-state EKF of ``scenario``'s belief: ``update(y1, u)`` each sample (like :class:`ExtendedKalmanFilter`)."""

    _correct, _predict = staticmethod(ekf_n_correct), staticmethod(ekf_n_predict)

    def __init__(self, scenario, settings: EKFSettings = EKFSettings()) -> None:
        self.settings = settings
        self.params = ekf_n_params(scenario, settings)
        self.nx = int(self.params[N_AT.nx])
        self.state = ekf_n_initial_state(settings, self.nx)

    @property
    def covariance(self) -> np.ndarray:
        nx = self.nx
        return self.state[nx:nx + nx * nx].reshape(nx, nx).copy()


def estimator(scenario, settings: EKFSettings = EKFSettings()):
    """(law kind, params, initial state, correct) of the EKF of ``scenario``'s belief.

    The exponential belief: the specialised 2-state filter (:data:`laws.TABLE_EKF`, its numbers
    bit for bit); any other: the n-state filter (:data:`laws.TABLE_EKF_TISSUE`). ``correct`` is the
    measurement update of that filter; ``state[:nx]`` is the estimate (x1, x2, z...).
    """
    from graspsim.controllers.core import laws  # laws imports this module

    if scenario.model_tissue is None:
        return laws.TABLE_EKF, ekf_params(scenario, settings), initial_state(settings), ekf_correct
    params = ekf_n_params(scenario, settings)
    return laws.TABLE_EKF_TISSUE, params, ekf_n_initial_state(settings, int(params[N_AT.nx])), ekf_n_correct
