"""The closed loop: one runner for any controller on any backend; returns one :class:`Rollout`.

At every sample k (period ``sample_period``, time t_k = k dt):

1. measure: y_k = x_k + output noise (the velocity is NaN if only the position is measured);
   this, and the checks that stop a diverging run, are :mod:`graspsim.loopbody`, one
   definition for the plain loop here, the compiled one and the dm_control task;
2. act: u_k = controller(t_k, y_k), the commanded force;
3. actuate: the plant holds u_k + input noise, limited to +-peak force, for one
   period of ``substeps`` physics steps; that force is the applied one.

The plain path runs this in Python and calls :meth:`Controller.act`; the fast
path runs the same steps compiled (:mod:`graspsim.fastloop`) with the law of
:meth:`Controller.compiled`. ``fast=None`` takes the fast path where the
controller offers one.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspsim.controllers.core import laws
from graspsim.controllers.core.base import Controller
from graspsim.cost import Cost, quadratic_cost
from graspsim.errors import ConfigError, SimulationDiverged
from graspsim.fastloop import segment_for
from graspsim.footprint import check_run_fits
from graspsim.loopbody import OK, command_diverged, divergence_reason, measure, state_diverged
from graspsim.noise import NoiseDraw, draw_noise
from graspsim.plants import PlantBackend, make_plant
from graspsim.presets import Scenario


@dataclass(frozen=True)
class Rollout:
    """One closed-loop run. Arrays of shape (N,) are per sample, (N+1,) include the final state."""

    controller: str
    backend: str
    t: np.ndarray
    """Sample times t_k = k dt in [s], (N+1,)."""
    x: np.ndarray
    """True state (x1 [m], x2 [m/s], the tissue's internal states z_1..z_n) at each sample
    time, (N+1, 2 + n); n = 0 for the paper's exponential tissue."""
    x_ref: np.ndarray
    """Reference (x1r, x2r) at each sample time, (N+1, 2)."""
    y: np.ndarray
    """Measurement (position [m], velocity [m/s] or NaN) at each sample, (N, 2)."""
    u_cmd: np.ndarray
    """Commanded force in [N], (N,)."""
    u_applied: np.ndarray
    """Force actually applied (command + input noise, after the actuator limit) in [N], (N,)."""
    u_ref: np.ndarray
    """u_r(t_k) of Eq. 5 in [N], (N,)."""
    noise: NoiseDraw
    """The noise drawn for this run."""
    costs: dict[str, Cost]
    """J of Eq. 4 under each state convention: ``"measured"`` and ``"true"``."""
    cost_convention: str
    """Which of ``costs`` is this run's J (the scenario's ``cost_state``)."""
    controller_info: dict[str, Any]
    """Controller settings and solver statistics."""
    config: dict[str, Any]
    """The resolved scenario, backend and path."""
    wall_time: float = 0.0
    """Seconds the run took."""
    path: str = field(default="fast")
    """``"fast"`` (compiled loop) or ``"plain"`` (Python loop)."""
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    """The controller's arrays for inspection (:meth:`Controller.trace`: MPC's plans), not in ``config``."""

    @property
    def cost(self) -> Cost:
        """This run's J (the scenario's convention)."""
        return self.costs[self.cost_convention]


def run(
    controller: Controller,
    scenario: Scenario,
    *,
    backend: str | PlantBackend = "ode",
    fast: bool | None = None,
    plant_options: dict[str, Any] | None = None,
    noise: NoiseDraw | None = None,
) -> Rollout:
    """Run ``controller`` on ``backend`` over [0, t_final] of ``scenario``.

    Raises:
        ConfigError: the run's arrays would not fit in the memory available
            (:func:`graspsim.footprint.check_run_fits`), before anything is allocated.
        SimulationDiverged: the state became non-finite or |x1| exceeded the
            scenario's runaway position; the error names the time and the state.
    """
    t0 = _time.perf_counter()
    check_run_fits(scenario)
    n = scenario.n_samples
    dt = scenario.conventions.sample_period
    t = np.arange(n + 1) * dt
    ref = scenario.reference_samples()
    x1r, x2r = ref.x1r, ref.x2r
    if noise is None:
        noise = draw_noise(scenario.noise, n, seed=scenario.seed, tissue=scenario.tissue)
    elif any(np.shape(a) != (n,) for a in (noise.input, noise.position, noise.velocity)):
        raise ConfigError("noise", tuple(np.shape(noise.input)),
                          f"allowed: streams of shape ({n},), one value per sample")
    measure_velocity = scenario.conventions.measurement == "position_velocity"
    runaway = scenario.conventions.runaway_position

    own_plant = isinstance(backend, str)
    plant = make_plant(backend, scenario, **(plant_options or {})) if own_plant else backend
    try:
        plant.reset((0.0, 0.0))
        controller.reset(scenario.for_controllers())  # the belief, never the plant's tissue record
        xs = np.zeros((n + 1, scenario.n_states))
        ys = np.zeros((n, 2))
        us = np.zeros(n)
        uas = np.zeros(n)
        vv = noise.velocity if measure_velocity else np.zeros(n)
        use_fast = controller.has_compiled if fast is None else fast
        if use_fast and not controller.has_compiled:
            raise ValueError(f"controller {controller.name!r} has no compiled law; use fast=False")
        loop = _run_fast if use_fast else _run_plain
        status = loop(controller, plant, noise, vv, measure_velocity, runaway, dt, xs, ys, us, uas)
        if status != OK:
            k = status
            state = tuple(float(v) for v in xs[min(k, n)])
            raise SimulationDiverged(float(k * dt), state, divergence_reason(us[min(k, n - 1)], runaway))
        info = controller.info()
        trace = controller.trace()
        backend_name = plant.name
        plant_cfg = {"backend": backend_name}
        if backend_name == "mujoco":
            plant_cfg["tissue_callback"] = plant.tissue_callback
    finally:
        if own_plant:
            plant.close()

    u_ref = ref.u_ref[:n]
    conv = scenario.conventions
    du = (uas if conv.cost_control == "applied" else us) - u_ref
    e2 = xs[:n, 1] - x2r[:n]
    costs = {
        "measured": quadratic_cost(ys[:, 0] - x1r[:n], e2, du, sample_period=dt, weights=scenario.weights,
                                   tissue=scenario.tissue),
        "true": quadratic_cost(xs[:n, 0] - x1r[:n], e2, du, sample_period=dt, weights=scenario.weights,
                               tissue=scenario.tissue),
    }
    config = {
        "scenario": scenario.as_dict(),
        "controller": info,
        **plant_cfg,
        "path": "fast" if use_fast else "plain",
    }
    return Rollout(
        controller=controller.name,
        backend=backend_name,
        t=t,
        x=xs,
        x_ref=ref.x_ref,
        y=ys,
        u_cmd=us,
        u_applied=uas,
        u_ref=u_ref,
        noise=noise,
        costs=costs,
        cost_convention=conv.cost_state,
        controller_info=info,
        config=config,
        wall_time=_time.perf_counter() - t0,
        path="fast" if use_fast else "plain",
        trace=trace,
    )


def _measure(x, noise: NoiseDraw, vv: np.ndarray, k: int, measure_velocity: bool) -> np.ndarray:
    """y_k as the array a controller's ``act``/``compiled`` receives (:func:`graspsim.loopbody.measure`)."""
    return np.array(measure(x[0], x[1], noise.position[k], vv[k], measure_velocity))


def _run_plain(controller, plant, noise, vv, measure_velocity, runaway, dt, xs, ys, us, uas):
    """The loop of :mod:`graspsim.fastloop` in Python, with the same :mod:`graspsim.loopbody` functions."""
    n = us.shape[0]
    x = plant.state
    for k in range(n):
        y = _measure(x, noise, vv, k, measure_velocity)
        ys[k] = y
        u = float(controller.act(k, k * dt, y))
        us[k] = u
        if command_diverged(u):
            return k
        uas[k] = plant.step(u + noise.input[k])
        x = plant.state
        xs[k + 1] = x
        if state_diverged(x, runaway):
            return k + 1
    return OK


def _run_fast(controller, plant, noise, vv, measure_velocity, runaway, dt, xs, ys, us, uas):
    n = us.shape[0]
    kind, plant_tuple, x = plant.compiled_step()
    k = 0
    while k < n:
        y = _measure(x, noise, vv, k, measure_velocity)
        law = controller.compiled(k, k * dt, y)
        if law is None or law.kind not in laws.KINDS:
            # the compiled dispatch raises too; here the error also names the controller
            raise ValueError(f"controller {controller.name!r} handed the compiled loop the law kind "
                             f"{None if law is None else law.kind!r} "
                             f"at sample {k}; {laws.ALLOWED_KINDS}")
        k_end = min(int(law.valid_until), n)
        status = segment_for(kind, plant, law=law.kind)(
            law.kind, law.packed, law.state, law.table, k, k_end, x,
            noise.input, noise.position, vv, measure_velocity, runaway, plant_tuple,
            xs, ys, us, uas,
        )
        if status != OK:
            return status
        k = k_end
    return OK
