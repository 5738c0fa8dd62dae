"""Online identification of the tissue while grasping: what a controller calls.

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

The estimators live in their own modules: the joint EKF in
:mod:`graspsim.controllers.estimation.joint_ekf`, the grid RLS in
:mod:`graspsim.controllers.estimation.grid_rls`, the optional probe in
:mod:`graspsim.controllers.estimation.probe`; their arrays' layouts are typed records
(:mod:`graspsim.controllers.estimation.layout`).

Identifiability. During the hold p = p0, so only F0 = alpha (e^{beta p0} - 1)
is observed: for the EKF the (ln alpha, ln beta) block of P stretches along the curve
d ln alpha / d ln beta = -beta p0 e^{beta p0} / (e^{beta p0} - 1) (correlation -> -1, the large
eigenvalue's eigenvector along that tangent) and the random walk lets it grow; for the RLS every
alpha_j adapts to F0 / (e^{beta_j p0} - 1), so every beta_j fits the hold equally, the gate
stops V (beta stays where the ramp put it) and the profile's curvature, hence var(beta), is
the ramp's, while var(alpha_j) shrinks: the correlation tends to -1 too. Without the gate the
noise-driven motion slides (alpha, beta) along the curve to the grid's edge.
:class:`~graspsim.controllers.estimation.probe.ProbeSettings` adds a small probing signal on
the reference or on the input that makes beta observable during the hold, at a cost in J that
the identification study reports (:mod:`graspsim.experiments.identify`).
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
from numba.extending import register_jitable

from graspsim.controllers.estimation.grid_rls import KIND as KIND_RLS
from graspsim.controllers.estimation.grid_rls import STATE as RLS
from graspsim.controllers.estimation.grid_rls import RLSSettings, rls_correct, rls_params, rls_predict
from graspsim.controllers.estimation.joint_ekf import KIND as KIND_EKF
from graspsim.controllers.estimation.joint_ekf import (
    NMAX,
    JointEKFSettings,
    joint_ekf_correct,
    joint_ekf_covariance,
    joint_ekf_parameters,
    joint_ekf_params,
    joint_ekf_predict,
)
from graspsim.controllers.estimation.joint_ekf import STATE as JOINT
from graspsim.controllers.estimation.layout import HEAD_AT
from graspsim.controllers.estimation.memory_ekf import KIND as KIND_MEMORY
from graspsim.controllers.estimation.memory_ekf import (
    memory_basis,
    memory_correct,
    memory_covariance,
    memory_covariance_matrix,
    memory_fractions,
    memory_parameters,
    memory_predict,
    memory_sizes,
)
from graspsim.controllers.estimation.registry import ONLINE
from graspsim.errors import require_choice

__all__ = ["ESTIMATORS", "KIND_EKF", "KIND_MEMORY", "KIND_RLS", "OnlineEstimator", "check_estimator", "estimate_report",
           "estimator_arrays", "ident_correct", "ident_covariance", "ident_parameters", "ident_predict", "ident_state",
           "log_covariances", "replay", "settings_dict"]
"""The names this module defines; the estimators' settings and builders are re-exported from their modules."""

ESTIMATORS = ONLINE
"""Names of the estimators this module dispatches to (:data:`graspsim.controllers.estimation.registry.ONLINE`)."""


@register_jitable
def ident_correct(ep, s, y1, y2):
    """Measurement update of the estimator ``kind`` with (y1 [m], y2 [m/s] or NaN)."""
    if ep[HEAD_AT.kind] == KIND_EKF:
        joint_ekf_correct(ep, s, y1, y2)
    elif ep[HEAD_AT.kind] == KIND_MEMORY:
        memory_correct(ep, s, y1, y2)
    else:
        rls_correct(ep, s, y1, y2)


@register_jitable
def ident_predict(ep, s, u):
    """Time update of the estimator ``kind`` under the commanded force ``u`` [N] of this sample."""
    if ep[HEAD_AT.kind] == KIND_EKF:
        joint_ekf_predict(ep, s, u)
    elif ep[HEAD_AT.kind] == KIND_MEMORY:
        memory_predict(ep, s, u)
    else:
        rls_predict(ep, s, u)


@register_jitable
def ident_parameters(ep, s):
    """The current estimate (alpha [N], beta [1/m], d [kg/s]); d is the model's when not estimated."""
    if ep[HEAD_AT.kind] == KIND_EKF:
        return joint_ekf_parameters(ep, s)
    if ep[HEAD_AT.kind] == KIND_MEMORY:
        return memory_parameters(ep, s)
    return s[RLS.alpha], s[RLS.beta], s[RLS.damping]


@register_jitable
def ident_state(ep, s, y1, y2):
    """The state (x1, x2) a controller should feed back: the EKF's x_hat_{k|k}, else the measurement."""
    if ep[HEAD_AT.kind] == KIND_EKF or ep[HEAD_AT.kind] == KIND_MEMORY:
        return s[0], s[1]
    return y1, y2


@register_jitable
def ident_covariance(ep, s, out):
    """The covariance of (alpha, beta, d) into ``out`` (3, 3); zero rows for what is not estimated."""
    if ep[HEAD_AT.kind] == KIND_EKF:
        joint_ekf_covariance(ep, s, out)
    elif ep[HEAD_AT.kind] == KIND_MEMORY:
        memory_covariance(ep, s, out)
    else:
        out[0, 0] = s[RLS.c_aa]
        out[0, 1] = s[RLS.c_ab]
        out[1, 0] = s[RLS.c_ab]
        out[1, 1] = s[RLS.c_bb]
        out[2, 2] = s[RLS.c_dd]
        out[0, 2] = s[RLS.c_ad]
        out[2, 0] = s[RLS.c_ad]
        out[1, 2] = s[RLS.c_bd]
        out[2, 1] = s[RLS.c_bd]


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
        """The EKF's covariance of the full state (x1, x2, ln alpha, ln beta [, ln d]), (n, n); with
        memory, of (x1, x2, g_1..g_n)."""
        if self.params[HEAD_AT.kind] == KIND_MEMORY:
            return memory_covariance_matrix(self.params, self.state)
        if self.params[HEAD_AT.kind] != KIND_EKF:
            raise ValueError("log_covariance is the joint EKF's; the RLS has no state covariance")
        n = 2 + int(self.params[HEAD_AT.n_params])
        return self.state[JOINT.P:JOINT.P + NMAX * NMAX].reshape(NMAX, NMAX)[:n, :n].copy()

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
           "damping_estimated": bool(params[HEAD_AT.n_params] > 2.5),
           "sigma": {"alpha": float(sig[0]), "beta": float(sig[1]), "damping": float(sig[2])},
           "covariance": C.tolist(), "correlation_alpha_beta": corr}
    if params[HEAD_AT.kind] == KIND_EKF:
        n = 2 + int(params[HEAD_AT.n_params])
        P = state[JOINT.P:JOINT.P + NMAX * NMAX].reshape(NMAX, NMAX)[:n, :n]
        out["log_sigma"] = {"alpha": float(math.sqrt(max(P[2, 2], 0.0))), "beta": float(math.sqrt(max(P[3, 3], 0.0)))}
    elif params[HEAD_AT.kind] == KIND_MEMORY:
        n, _, _ = memory_sizes(params)
        P = memory_covariance_matrix(params, state)
        out["log_sigma"] = {"alpha": 0.0, "beta": 0.0}  # the belief's, not estimated with memory
        out["relaxation"] = {"tau": list(memory_basis(params)),
                             "g": memory_fractions(params, state).tolist(),
                             "sigma_g": [float(math.sqrt(max(P[2 + i, 2 + i], 0.0))) for i in range(n)]}
    return out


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
    n = 2 + int(params[HEAD_AT.n_params])
    return raw[:, JOINT.P:JOINT.P + NMAX * NMAX].reshape(-1, NMAX, NMAX)[:, :n, :n]


def settings_dict(settings) -> dict:
    return asdict(settings)
