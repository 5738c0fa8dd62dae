"""Model-inverse feedforward: u = u_r(t) + m x1r'' + d x2r, i.e. Eq. 1 along the reference.

Without noise this tracks the reference up to the error of holding the force
over each sample period; the force of each period is Eq. 1 at the period's
midpoint t_k + dt/2, which makes that error second order in dt (the held force
then equals the period's mean force to O(dt^2)).

Any tissue model. On a belief of :mod:`graspsim.tissues` the force is
Eq. 1 with the model's tissue force along the reference,

    u_ff(t) = m x1r''(t) + d x2r(t) + F(x1r(t), x2r(t), z_r(t)),

where z_r(t) are the model's internal states driven along the reference: z_r(0) = 0
(the tissue at rest, the reference starts at rest at 0) and z_r' = internal_rate(x1r, x2r,
z_r), the model's own function. :func:`reference_states` integrates that by the classical
RK4 at the step :data:`REFERENCE_STEP` (1 ms) on a grid, and reaches an arbitrary time t
by one more RK4 step of length t - t_j from the grid node t_j below it, so z_r(t) is
RK4's solution at t itself (no interpolation). Its error is RK4's, O(h^4): on the paper's
reference and the default QLV, |z_r(1 ms) - z_r(0.5 ms)| <= 1.1e-11 N against |z_r| ~ 5 N
(``tests/test_feedforward.py``, which also checks z_r against Fung's convolution integral by
quadrature), so the force is exact to far below the O(dt^2) error of holding it (~1e-6 N
at 0.1 ms). :func:`feedforward` gives u_ff(t) and z_r(t) at any times (the CasADi
transcription uses it); on the exponential law it is :func:`feedforward_force`, bit for bit.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from graspsim import tissues
from graspsim.controllers.core import laws
from graspsim.controllers.core.base import CompiledLaw, Controller, register
from graspsim.controllers.core.lawparams import TableParams
from graspsim.tissues.base import TissueRecord
from graspsim.tissues.exponential import inverse_dynamics

REFERENCE_STEP = 1e-3
"""RK4 step [s] of the internal states along the reference (error O(h^4), see the module)."""


def feedforward_force(reference, t, record: TissueRecord | None = None) -> np.ndarray:
    """Eq. 1 along the reference at times ``t`` [s]: u_ff = m x1r'' + d x2r + F, in [N].

    Args:
        reference: a :class:`graspsim.reference.Reference`: its x_r, and the jaw (m, d) of its
            ``model`` (a controller's belief), else of its ``tissue``.
        t: times of any shape; the result has that shape.
        record: the belief's tissue law (``Scenario.belief_record``); None or an exponential
            record: alpha (exp(beta x1r) - 1) with the reference's own alpha, beta (Eq. 1).
    """
    return feedforward(reference, t, record).u


class FeedforwardSamples(NamedTuple):
    """Eq. 1 along the reference at given times."""

    u: np.ndarray
    """u_ff(t) [N], the shape of ``t``."""
    z: np.ndarray
    """z_r(t), the model's internal states along the reference, shape ``t.shape + (n,)``."""


def feedforward(reference, t, record: TissueRecord | None = None) -> FeedforwardSamples:
    """u_ff(t) and z_r(t) of the feedforward along the reference, at any times ``t`` [s].

    Args:
        reference: a :class:`graspsim.reference.Reference` (x_r; the jaw's m and d from its
            ``model``, else from its ``tissue``).
        t: times of any shape, >= 0 (before 0 the reference and the tissue are at rest).
        record: the belief's tissue law (``Scenario.belief_record``); None: the exponential
            law of the reference's own (model's) alpha and beta.

    Returns:
        :class:`FeedforwardSamples`: u_ff [N] of the shape of ``t``; z_r of shape
        ``t.shape + (n_internal,)`` (n_internal = 0 for the memoryless models).
    """
    t = np.asarray(t, dtype=float)
    jaw = reference.tissue if reference.model is None else reference.model
    m, d, alpha, beta, _ = jaw.as_array()
    p, v, a = reference.evaluate(t)
    if record is None or record.model == tissues.DEFAULT:
        if record is not None:
            alpha, beta = record.alpha, record.beta
        return FeedforwardSamples(inverse_dynamics(p, v, a, m, d, alpha, beta), np.zeros(t.shape + (0,)))
    z = reference_states(reference, t, record)
    return FeedforwardSamples(model_input(p, v, a, z, m, d, record), z)


def model_input(p, v, a, z, mass: float, damping: float, record: TissueRecord) -> np.ndarray:
    """Eq. 1 with the force of any tissue law: u = m p'' + d p' + F(p, p', z) [N], at positions
    ``p`` [m], velocities ``v`` [m/s], accelerations ``a`` [m/s^2] and internal states ``z``
    (shape ``p.shape + (n_internal,)``) of ``record``'s model."""
    f = tissues.model_of(record).force(p, v, np.moveaxis(z, -1, 0), record.packed())
    return mass * a + damping * v + f


def reference_states(reference, t, record: TissueRecord, *, step: float = REFERENCE_STEP) -> np.ndarray:
    """z_r(t): the internal states of ``record``'s model driven along the reference x_r, (t.shape + (n,)).

    RK4 of z' = internal_rate(x1r(t), x2r(t), z) from z(0) = 0 on a grid of ``step`` [s]
    (cached per reference, model and step), then one RK4 step of length t - t_j from the grid
    node t_j <= t below each requested time. Times before 0 are at rest (z = 0).
    """
    t = np.asarray(t, dtype=float)
    n = record.n_internal
    if n == 0:
        return np.zeros(t.shape + (0,))
    t_end = max(float(np.max(t, initial=0.0)), reference.spec.t_final)
    n_grid = int(np.ceil(t_end / step)) + 1
    grid = _grid_states(reference, record, float(step), n_grid)  # (n_grid + 1, n)
    tc = np.maximum(t.ravel(), 0.0)
    j = np.minimum(np.floor(tc / step).astype(np.int64), n_grid)
    t0 = j * step
    s = tc - t0  # in [0, step): the last RK4 step, to t itself
    z0 = grid[j].T  # (n, M)
    z = _rk4_internal(reference, record, t0, s, z0).T
    z[t.ravel() <= 0.0] = 0.0
    return z.reshape(t.shape + (n,))


def _rates(model, record, prm, p, v, z):
    return np.stack([np.broadcast_to(model.internal_rate(i, p, v, z, prm), np.shape(p)).astype(float)
                     for i in range(record.n_internal)])


def _rk4_internal(reference, record, t0, h, z0):
    """One classical RK4 step of the internal states from times ``t0`` over lengths ``h`` (arrays)."""
    model, prm = tissues.model_of(record), record.packed()
    p0, v0, _ = reference.evaluate(t0)
    pm, vm, _ = reference.evaluate(t0 + 0.5 * h)
    p1, v1, _ = reference.evaluate(t0 + h)
    k1 = _rates(model, record, prm, p0, v0, z0)
    k2 = _rates(model, record, prm, pm, vm, z0 + 0.5 * h * k1)
    k3 = _rates(model, record, prm, pm, vm, z0 + 0.5 * h * k2)
    k4 = _rates(model, record, prm, p1, v1, z0 + h * k3)
    return z0 + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@functools.lru_cache(maxsize=32)
def _grid_states(reference, record, step: float, n_grid: int) -> np.ndarray:
    """(n_grid + 1, n) z_r at t_j = j step, j = 0..n_grid: RK4 from rest, read-only."""
    model, prm, n = tissues.model_of(record), record.packed(), record.n_internal
    tj = np.arange(n_grid + 1) * step
    p0, v0, _ = reference.evaluate(tj)
    pm, vm, _ = reference.evaluate(tj + 0.5 * step)
    out = np.zeros((n_grid + 1, n))
    z = np.zeros(n)
    rate = model.internal_rate
    rng = range(n)
    h, h2 = step, 0.5 * step
    for j in range(n_grid):
        a, b, c, e = float(p0[j]), float(v0[j]), float(pm[j]), float(vm[j])
        f, g = float(p0[j + 1]), float(v0[j + 1])
        k1 = np.array([rate(i, a, b, z, prm) for i in rng])
        zs = z + h2 * k1
        k2 = np.array([rate(i, c, e, zs, prm) for i in rng])
        zs = z + h2 * k2
        k3 = np.array([rate(i, c, e, zs, prm) for i in rng])
        zs = z + h * k3
        k4 = np.array([rate(i, f, g, zs, prm) for i in rng])
        z = z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[j + 1] = z
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)  # 1.6 MB each at 200,000 samples; a sweep meets one per task and belief
def feedforward_table(reference, n: int, sample_period: float, record: TissueRecord | None = None, *,
                      midpoint: bool = True) -> np.ndarray:
    """(n,) u_ff of Eq. 1 at each sample's time (:func:`sample_times`; at most t_final), cached per
    process and read-only: :func:`feedforward_force` on the sample grid.

    Every run of a sweep on one task and belief shares this table (at 200,000 samples it was
    ~50 ms of a 0.2-s MPC run, and of a feedforward or OLOPT run); callers that change it copy it.
    """
    t = np.minimum(sample_times(n, sample_period, midpoint=midpoint), reference.spec.t_final)
    u = feedforward_force(reference, t, record)
    u.flags.writeable = False
    return u


def sample_times(n: int, sample_period: float, *, midpoint: bool = True) -> np.ndarray:
    """(n,) times [s] at which the force of sample k is taken: t_k + dt/2 (``midpoint``) or t_k."""
    return (np.arange(n) + (0.5 if midpoint else 0.0)) * sample_period


@register("feedforward")
class Feedforward(Controller):
    """Open-loop inverse dynamics along the reference (any tissue model of the belief)."""

    has_compiled = True

    def __init__(self, *, midpoint: bool = True) -> None:
        self.midpoint = bool(midpoint)
        self._table = np.zeros((0, 1))

    def reset(self, scenario) -> None:
        record = scenario.model_tissue  # None: the exponential law of the belief
        # the model along the task's x_r (t_k + dt/2 < t_final: the table's bound on t is not reached)
        u = feedforward_table(scenario.belief_reference, scenario.n_samples, scenario.conventions.sample_period,
                              record, midpoint=self.midpoint)
        self._table = u[:, None].copy()

    def act(self, k, t, y) -> float:
        return laws.table_law(None, None, self._table[k], y[0], y[1])

    def compiled(self, k, t, y) -> CompiledLaw:
        return CompiledLaw(laws.TABLE, TableParams(), np.zeros(1), self._table, self._table.shape[0])

    def info(self) -> dict:
        return {"name": self.name, "midpoint": self.midpoint}
