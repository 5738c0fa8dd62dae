"""Any built-in tissue model behind a run-time index: the n-state plant for control laws.

The plant's compiled loop is specialised to one model (:func:`graspsim.tissues.dynamics.kernels`).
A control law cannot be: the compiled loop of :mod:`graspsim.fastloop` is compiled once per
plant, with every law in it, whatever the controllers believe. So the laws that model the
tissue (FLDB's inversion and observer, the n-state EKF of
:mod:`graspsim.controllers.estimation.state_ekf`) name their model by its index in :data:`INDEXED` and
call the model's own scalar functions through :func:`force` and :func:`internal_rate`, the
same sources as the plant. :func:`rk4_step` is the classical RK4 of the n-state plant in the
order and arithmetic of :func:`graspsim.tissues.dynamics.kernels` (``rk4_step``), on flat
arrays (``work`` is caller-owned scratch of 5 nx), so it allocates nothing and runs as plain
Python too.

A model registered at run time (:func:`graspsim.tissues.register`) has no index: the laws
refuse it (:func:`index_of`), the plant still runs it.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from graspsim.errors import ConfigError
from graspsim.tissues import exponential, hunt_crossley, kelvin_voigt, qlv
from graspsim.tissues.base import TissueRecord, jaw_acceleration

INDEXED = (exponential.NAME, kelvin_voigt.NAME, hunt_crossley.NAME, qlv.NAME)
"""The models a law can believe, by index (the order of the branches below)."""

_exp_force, _kv_force, _hc_force, _qlv_force = (
    exponential.force, kelvin_voigt.force, hunt_crossley.force, qlv.force)
_exp_rate, _kv_rate, _hc_rate, _qlv_rate = (
    exponential.internal_rate, kelvin_voigt.internal_rate, hunt_crossley.internal_rate, qlv.internal_rate)


def index_of(record: TissueRecord, field: str = "--model-tissue") -> int:
    """The index of ``record``'s model in :data:`INDEXED`, or ConfigError naming what is allowed."""
    name = getattr(record, "model", None)
    if name not in INDEXED:
        raise ConfigError(field, name, "allowed: " + ", ".join(INDEXED) + " (the models a control law can believe)")
    return INDEXED.index(name)


@register_jitable
def force(model, p, v, z, prm):
    """Tissue force [N] of model ``model`` (an index of :data:`INDEXED`); NaN for an unknown index."""
    if model == 0:
        return _exp_force(p, v, z, prm)
    if model == 1:
        return _kv_force(p, v, z, prm)
    if model == 2:
        return _hc_force(p, v, z, prm)
    if model == 3:
        return _qlv_force(p, v, z, prm)
    return np.nan


@register_jitable
def internal_rate(model, i, p, v, z, prm):
    """dz_i/dt of model ``model``; NaN for an unknown index."""
    if model == 0:
        return _exp_rate(i, p, v, z, prm)
    if model == 1:
        return _kv_rate(i, p, v, z, prm)
    if model == 2:
        return _hc_rate(i, p, v, z, prm)
    if model == 3:
        return _qlv_rate(i, p, v, z, prm)
    return np.nan


@register_jitable
def rates(model, nx, x, x0, u, mass, damping, prm, out, o0):
    """x' of the n-state plant (Eq. 1-3 with the model's force) at ``x[x0:x0+nx]`` into ``out[o0:o0+nx]``."""
    p = x[x0]
    v = x[x0 + 1]
    z = x[x0 + 2:x0 + nx]
    out[o0] = v
    out[o0 + 1] = jaw_acceleration(v, u, force(model, p, v, z, prm), mass, damping)
    for i in range(nx - 2):
        out[o0 + 2 + i] = internal_rate(model, i, p, v, z, prm)


@register_jitable
def rk4_step(model, nx, x, u, h, mass, damping, prm, work):
    """One classical RK4 step of length ``h`` [s] of ``x[:nx]`` in place under the held force ``u`` [N].

    ``work`` is (>= 5 nx,) scratch: k1..k4 and the stage state. Stages in the order and the
    arithmetic of :func:`graspsim.tissues.dynamics.kernels` ``rk4_step``.
    """
    k1, k2, k3, k4, xs = 0, nx, 2 * nx, 3 * nx, 4 * nx
    rates(model, nx, x, 0, u, mass, damping, prm, work, k1)
    for j in range(nx):
        work[xs + j] = x[j] + 0.5 * h * work[k1 + j]
    rates(model, nx, work, xs, u, mass, damping, prm, work, k2)
    for j in range(nx):
        work[xs + j] = x[j] + 0.5 * h * work[k2 + j]
    rates(model, nx, work, xs, u, mass, damping, prm, work, k3)
    for j in range(nx):
        work[xs + j] = x[j] + h * work[k3 + j]
    rates(model, nx, work, xs, u, mass, damping, prm, work, k4)
    for j in range(nx):
        x[j] = x[j] + h / 6.0 * (work[k1 + j] + 2.0 * work[k2 + j] + 2.0 * work[k3 + j] + work[k4 + j])
