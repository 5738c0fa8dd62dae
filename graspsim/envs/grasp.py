"""The grasp as a Gymnasium environment, stepped by the runner's own compiled loop.

An episode is one grasp of a scenario (20 s by default). Every ``step`` holds the action, the
force command [N], for one control period: M sample periods of the scenario (M = control_period /
sample period, 10 at the default 1 ms over the paper's 0.1 ms), run by the compiled loop of
:mod:`graspsim.fastloop` exactly as :func:`graspsim.runner.run` runs a controller, with the
input noise of the run added to the command and the actuator's limit applied to the sum.

* **Observation**: the vector of :mod:`graspsim.controllers.policy.observation` (measurement,
  reference now and a preview, the time fraction, the last command), the same code that builds
  it for a policy inside the runner (``policy@path=FILE``).
* **Action**: ``Box(-peak, peak, (1,))``; an action outside it is clipped to it (the commanded
  force; the actuator then limits command plus input noise, as in the runner).
* **Reward**: minus the stage cost of Eq. 4 summed over the step's samples times the sample
  period (the runner's rectangle rule, with the scenario's state and control conventions), so
  the undiscounted return of an episode is -J of ``graspsim run`` for the same forces.
* **Episodes**: ``truncated`` at the end of the grasp; ``terminated`` when the state or the
  command leaves the finite range, with ``info["divergence"]`` saying why.
* **Seeds**: ``reset(seed=s)`` draws the episode's noise as ``graspsim run --seed s`` does; a
  reset without a seed draws the next episode's noise seed from the environment's generator.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from graspsim import jitcache
from graspsim.controllers.core import laws
from graspsim.controllers.core.lawparams import TableParams
from graspsim.controllers.policy.controller import action_value
from graspsim.controllers.policy.observation import ObservationLayout, fill_observation, reference_rows, scales
from graspsim.cost import stage_cost
from graspsim.errors import ConfigError
from graspsim.fastloop import OK, segment_for
from graspsim.loopbody import divergence_reason, measure
from graspsim.noise import NoiseSpec, draw_noise
from graspsim.plants import BACKENDS, make_plant
from graspsim.presets import Scenario, preset
from graspsim.tissues.base import TissueRecord

jitcache.install()

COST_STATES = ("measured", "true")


@njit(cache=True, nogil=True)
def _finish_step(k0, k1, xs, ys, us, uas, x1r, x2r, u_ref, measured, applied, q1, q2, rho, dt,
                 obs, rows, x, vp, vv, measure_velocity, u_last, sx, sv, su):
    """The reward of samples k0..k1-1 (minus Eq. 4's stage cost times dt) and the observation at k1."""
    acc = 0.0
    for j in range(k0, k1):
        e1 = (ys[j, 0] if measured else xs[j, 0]) - x1r[j]
        du = (uas[j] if applied else us[j]) - u_ref[j]
        acc += stage_cost(e1, xs[j, 1] - x2r[j], du, q1, q2, rho)
    n = rows.shape[0]
    k = min(k1, n - 1)  # past the grasp's last sample: its noise and reference row
    y1, y2 = measure(x[0], x[1], vp[k], vv[k], measure_velocity)
    fill_observation(obs, rows[k], y1, y2, u_last, sx, sv, su)
    return -acc * dt


def _tissue_record(tissue, params: dict | None, jaw) -> TissueRecord | None:
    from graspsim import tissues

    if isinstance(tissue, TissueRecord):
        if params:
            raise ConfigError("tissue_params", params, "allowed: none with a tissue record (its values are its own)")
        return tissue
    if tissue is None and not params:
        return None
    name = tissues.DEFAULT if tissue is None else tissue
    model = tissues.get(name)
    shared = {k: getattr(jaw, k) for k in ("alpha", "beta") if k in model.parameter_names()}
    return model.make(**{**shared, **(params or {})})


class GraspEnv(gym.Env):
    """One grasp per episode; see the module's text for the observation, action and reward.

    Args:
        scenario: a whole :class:`~graspsim.presets.Scenario` (the other scenario options then
            apply over it); default the paper's liver.
        tissue: the truth's tissue model: a name of :mod:`graspsim.tissues` or one of its records.
        tissue_params: the model's parameters by name (``{"tau": (0.5, 5.0)}``).
        model: the belief (:class:`~graspsim.params.TissueParams`), None: the truth's values.
        model_tissue: the belief's tissue law (a record), None: the exponential of ``model``.
        input_noise, output_noise: the noise levels in % (None: the scenario's).
        cost_state: ``"measured"`` or ``"true"``: the state term of the reward (None: the scenario's).
        backend: ``"ode"`` or ``"mujoco"``.
        control_period: seconds per step, a whole multiple of the sample period.
        preview, normalize: of the observation (:class:`ObservationLayout`).
        preset: the conventions' preset when no scenario is given (``paper``: 0.1 ms samples).
        task, task_cell: a benchmark task (``"stiffness"``, ``"patients@1"``) and the index of its
            unit: the unit's scenario and noise, in place of the scenario options.
        randomize: draw every episode's tissue from the benchmark's patient population (the first
            ``population_size`` patients drawn with ``population_seed``).
    """

    metadata = {"render_modes": []}

    def __init__(self, *, scenario: Scenario | None = None, tissue=None, tissue_params: dict | None = None,
                 model=None, model_tissue: TissueRecord | None = None, input_noise: float | None = None,
                 output_noise: float | None = None, cost_state: str | None = None, backend: str = "ode",
                 control_period: float = 1e-3, preview: int = 10, normalize: bool = True, preset_name: str = "paper",
                 task: str | None = None, task_cell: int = 0, randomize: bool = False,
                 population_size: int | None = None, population_seed: int | None = None) -> None:
        super().__init__()
        if backend not in BACKENDS:
            raise ConfigError("backend", backend, "allowed: one of " + ", ".join(BACKENDS))
        self.backend = backend
        base = self._base_scenario(scenario, task, task_cell, preset_name, tissue, tissue_params, model,
                                   model_tissue, input_noise, output_noise)
        if cost_state is not None:
            if cost_state not in COST_STATES:
                raise ConfigError("cost_state", cost_state, "allowed: one of " + ", ".join(COST_STATES))
            base = replace(base, conventions=replace(base.conventions, cost_state=cost_state))
        self.layout = ObservationLayout(preview=preview, control_period=control_period, normalize=normalize,
                                        measurement=base.conventions.measurement)
        self.steps_per_action = self.layout.check(base)
        self.base_scenario = base
        self.randomize = bool(randomize)
        self._patients = None
        if self.randomize:
            from graspsim.benchmark.population import POPULATION_SEED, POPULATION_SIZE, population

            self._patients = population(population_size or POPULATION_SIZE, population_seed or POPULATION_SEED)
        peak = float(base.tissue.peak_force)
        self.action_space = spaces.Box(-peak, peak, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.layout.size,), dtype=np.float64)
        self.scenario: Scenario | None = None
        self._plant = None
        self._plant_key = None
        self._table_params = TableParams().pack()
        self._empty = np.zeros(1)

    # ------------------------------------------------------------------ the scenario
    @staticmethod
    def _base_scenario(scenario, task, task_cell, preset_name, tissue, tissue_params, model, model_tissue,
                       input_noise, output_noise) -> Scenario:
        if task is not None:
            from graspsim.benchmark.tasks import task as bench_task
            from graspsim.experiments.specs import ControllerSpec

            given = [k for k, v in (("scenario", scenario), ("tissue", tissue), ("tissue_params", tissue_params),
                                    ("model", model), ("model_tissue", model_tissue),
                                    ("input_noise", input_noise), ("output_noise", output_noise)) if v is not None]
            if given:
                raise ConfigError(given[0], "given with task", f"allowed: either task={task!r} or the scenario options")
            units = bench_task(task, "task").units([ControllerSpec("pid")])
            if isinstance(task_cell, bool) or not isinstance(task_cell, (int, np.integer)) \
                    or not 0 <= task_cell < len(units):
                raise ConfigError("task_cell", task_cell, f"allowed: 0..{len(units) - 1} (the units of {task})")
            unit = units[int(task_cell)]
            a, b = unit.plan.cells[0]
            return unit.plan.scenario.with_noise(a, b)
        base = scenario if scenario is not None else Scenario(conventions=preset(preset_name))
        if not isinstance(base, Scenario):
            raise ConfigError("scenario", type(base).__name__, "allowed: a graspsim.presets.Scenario")
        if model is not None:
            base = replace(base, model=model)
        record = _tissue_record(tissue, tissue_params, base.tissue)
        if record is not None:
            base = replace(base, plant_tissue=record)
        if model_tissue is not None:
            base = replace(base, model_tissue=model_tissue)
        a = base.noise.input_pct if input_noise is None else input_noise
        b = base.noise.output_pct if output_noise is None else output_noise
        return replace(base, noise=NoiseSpec(a, b))

    def _episode_scenario(self, seed: int, options: dict) -> Scenario:
        unknown = sorted(set(options) - {"tissue", "tissue_params", "scenario", "patient"})
        if unknown:
            raise ConfigError("reset options", unknown[0], "allowed: tissue, tissue_params, scenario, patient")
        sc = options.get("scenario", self.base_scenario)
        if not isinstance(sc, Scenario):
            raise ConfigError("scenario", type(sc).__name__, "allowed: a graspsim.presets.Scenario")
        if "patient" in options or self.randomize:
            from graspsim.benchmark.population import population

            pats = self._patients or population()
            i = options.get("patient")
            if i is None:
                i = int(self.np_random.integers(len(pats)))
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(pats):
                raise ConfigError("patient", i, f"allowed: 0..{len(pats) - 1}")
            sc = pats[int(i)].scenario(sc).with_noise(sc.noise.input_pct, sc.noise.output_pct)
        if "tissue" in options or "tissue_params" in options:
            record = _tissue_record(options.get("tissue"), options.get("tissue_params"), sc.tissue)
            sc = replace(sc, plant_tissue=record)
        sc = replace(sc, seed=seed)
        self.layout.check(sc)
        return sc

    # ------------------------------------------------------------------ the Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a grasp: ``(observation, info)``; ``seed`` draws the noise as ``graspsim run --seed``
        does, ``options`` may give the episode's ``tissue``, ``tissue_params``, ``patient`` or ``scenario``."""
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        sc = self._episode_scenario(episode_seed, dict(options or {}))
        self.scenario = sc
        key = (self.backend, sc.tissue, sc.plant_record, sc.conventions)
        if self._plant is None or key != self._plant_key:
            if self._plant is not None:
                self._plant.close()
            self._plant = make_plant(self.backend, sc)
            self._plant_key = key
        plant = self._plant
        plant.reset((0.0, 0.0))
        n = sc.n_samples
        self._n = n
        self._noise = noise = draw_noise(sc.noise, n, seed=sc.seed, tissue=sc.tissue)  # the runner's draw
        self._mv = sc.conventions.measurement == "position_velocity"
        self._vv = noise.velocity if self._mv else np.zeros(n)
        self._runaway = sc.conventions.runaway_position
        ref = sc.reference_samples()
        self._x1r, self._x2r, self._u_ref = ref.x1r, ref.x2r, ref.u_ref
        self._rows = reference_rows(self.layout, sc.for_controllers())
        self._scales = scales(self.layout, sc)
        w = sc.weights
        self._weights = (float(w.position), float(w.velocity), float(w.rho(sc.tissue)))
        self._measured = sc.conventions.cost_state == "measured"
        self._applied = sc.conventions.cost_control == "applied"
        self._dt = sc.conventions.sample_period
        if getattr(self, "_xs", None) is None or self._xs.shape != (n + 1, sc.n_states):
            self._xs = np.zeros((n + 1, sc.n_states))
            self._ys = np.zeros((n, 2))
            self._us = np.zeros(n)
            self._uas = np.zeros(n)
            self._table = np.zeros((n, 1))
        kind, self._plant_tuple, self._x = plant.compiled_step()
        self._xs[0] = self._x
        self._segment = segment_for(kind, plant, law=laws.TABLE)
        self._k = 0
        self._u_last = 0.0
        self._return = 0.0
        self._obs = np.zeros(self.layout.size)
        y1, y2 = measure(self._x[0], self._x[1], noise.position[0], self._vv[0], self._mv)
        fill_observation(self._obs, self._rows[0], y1, y2, 0.0, *self._scales)
        return self._obs.copy(), {"t": 0.0, "seed": sc.seed}

    def step(self, action):
        """Hold ``action`` [N] for one control period: ``(observation, reward, terminated, truncated, info)``."""
        if self.scenario is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._k >= self._n:
            raise gym.error.ResetNeeded("the grasp is over: call reset()")
        u = action_value(action)
        peak = self.action_space.high[0]
        u = min(max(u, -peak), peak)
        k0 = self._k
        k1 = min(k0 + self.steps_per_action, self._n)
        self._table[k0:k1, 0] = u
        noise = self._noise
        status = self._segment(laws.TABLE, self._table_params, self._empty, self._table, k0, k1, self._x,
                               noise.input, noise.position, self._vv, self._mv, self._runaway, self._plant_tuple,
                               self._xs, self._ys, self._us, self._uas)
        end = k1 if status == OK else status
        q1, q2, rho = self._weights
        sx, sv, su = self._scales
        reward = _finish_step(k0, end, self._xs, self._ys, self._us, self._uas, self._x1r, self._x2r,
                              self._u_ref, self._measured, self._applied, q1, q2, rho, self._dt, self._obs,
                              self._rows, self._x, noise.position, self._vv, self._mv, u, sx, sv, su)
        self._u_last = u
        self._k = k1
        self._return += reward
        info: dict[str, Any] = {"t": k1 * self._dt}
        terminated = status != OK
        if terminated:
            self._k = self._n
            info["divergence"] = (f"at t = {status * self._dt:.4f} s: "
                                  + divergence_reason(self._us[min(status, self._n - 1)], self._runaway))
            obs = np.nan_to_num(self._obs, nan=0.0, posinf=0.0, neginf=0.0)
        else:
            obs = self._obs.copy()
        truncated = not terminated and k1 >= self._n
        if terminated or truncated:
            info["J"] = -self._return
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Release the plant (MuJoCo's tissue callback)."""
        if self._plant is not None:
            self._plant.close()
            self._plant = None
        super().close()
