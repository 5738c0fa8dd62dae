"""The analytic plant: Eq. 1-3 integrated by the classical fixed-step RK4.

The paper's exponential tissue runs the 2-state step :func:`ode_sample_step` (the
integrator of :mod:`graspsim.integrator`); any other tissue model of
:mod:`graspsim.tissues` runs the n-state step of :func:`tissue_sample_step`, the
model's own compiled RK4 (:func:`graspsim.tissues.dynamics.kernels`) over
x = (p, v, z_1..z_n).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import register_jitable

from graspsim.integrator import rk4_step
from graspsim.plants.base import PlantBackend
from graspsim.tissues import dynamics as tissue_dynamics


@register_jitable(inline="always")
def ode_sample_step(plant, force, x):
    """Advance ``x`` (2,) in place over one sample period; return the applied force.

    ``plant = (params, h, substeps)`` with params = (m, d, alpha, beta, peak_force).
    """
    params, h, n = plant
    umax = params[4]
    ua = min(max(force, -umax), umax)
    x1, x2 = x[0], x[1]
    for _ in range(n):
        x1, x2 = rk4_step(x1, x2, ua, h, params[0], params[1], params[2], params[3])
    x[0] = x1
    x[1] = x2
    return ua


_STEPS: dict = {}


def tissue_sample_step(tissue):
    """The sample step of the n-state plant of ``tissue``'s model (one per model and state size).

    Returns ``(step, step_njit, key)``: ``step(plant, force, x)`` is ``register_jitable`` (for the
    compiled loop), ``step_njit`` the same compiled for Python (the plain loop), so both
    paths run one code; ``key`` names the model's code the same way in every process.
    ``plant = (params, h, substeps, prm, work)`` with params = (m, d, alpha, beta, peak_force) of
    :class:`graspsim.params.TissueParams` (m, d and the peak force are read), prm the tissue's
    packed parameters and work (5, nx) scratch.
    """
    kern = tissue_dynamics.kernels(tissue)
    if kern not in _STEPS:
        rk4 = kern.rk4_step

        @register_jitable(inline="always")
        def step(plant, force, x):
            params, h, n, prm, work = plant
            umax = params[4]
            ua = min(max(force, -umax), umax)
            for _ in range(n):
                rk4(x, ua, h, params[0], params[1], prm, work)
            return ua

        _STEPS[kern] = (step, njit(nogil=True)(step), _kernel_key(tissue))
    return _STEPS[kern]


def _kernel_key(tissue) -> str:
    """A key of the model's compiled code that is the same in every process (for the disk cache)."""
    import hashlib

    from graspsim.tissues import model_of

    model = model_of(tissue)
    h = hashlib.sha256(f"{model.name}/{tissue.n_internal}".encode())
    for fn in (model.force, model.internal_rate):
        code = fn.__code__
        h.update(f"{fn.__module__}.{fn.__qualname__}".encode())
        h.update(code.co_code)
        h.update(repr((code.co_consts, code.co_names)).encode())
    return h.hexdigest()


class OdePlant(PlantBackend):
    """Fixed-step RK4 of the analytic model, with the +-peak force limit of the actuator."""

    name = "ode"

    def __init__(self, scenario) -> None:
        conv = scenario.conventions
        params = np.array(scenario.tissue.as_array())
        self.record = scenario.plant_tissue
        self.nx = scenario.n_states
        if self.record is None:  # the paper's exponential plant: its own 2-state step
            self._plant = (params, float(conv.step), int(conv.substeps))
            self.kernel = self.kernel_key = None
            self._step = ode_sample_step
        else:
            work = np.zeros((5, self.nx))
            self._plant = (params, float(conv.step), int(conv.substeps), self.record.packed(), work)
            self.kernel, self._step, self.kernel_key = tissue_sample_step(self.record)
        self._x = np.zeros(self.nx)

    def reset(self, x0=(0.0, 0.0)) -> None:
        x = np.zeros(self.nx)
        x[: len(x0)] = x0
        self._x = x

    def step(self, force: float) -> float:
        return float(self._step(self._plant, float(force), self._x))

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    def compiled_step(self):
        return ("ode" if self.record is None else "ode-tissue"), self._plant, self._x
