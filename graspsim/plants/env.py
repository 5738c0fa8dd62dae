"""The grasp as a dm_control ``control.Environment`` (dm_env API), on the MuJoCo plant.

An episode is one grasp of ``scenario``: the action is the force command [N]
(the actuator limits it to +-peak), one environment step is one sample period
(dm_control computes the physics sub-steps and refuses a period that is not a
whole multiple of the physics step), the observation is the measured position
and velocity with the scenario's output noise, and the reward is minus the
integrand of Eq. 4 at the start of the period times the period, so an episode's
return is -J of the runner's rectangle rule (true-state convention, commanded
force; input noise belongs to the runner).

The observation's ``"observation"`` entry is the vector of the Gymnasium environment
(:mod:`graspsim.envs`, the layout of :mod:`graspsim.controllers.policy.observation`), built by the
same function, with one control period per environment step (the sample period here) and the
default preview. The Gymnasium environment is the one to learn on: it runs the runner's compiled
loop on either backend and any tissue model, holds each action for a settable control period,
applies the input noise and rewards Eq. 4 under the scenario's conventions; this one is
dm_control's interface to the MuJoCo plant.
"""

from __future__ import annotations

import collections
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")  # headless: dm_control needs no OpenGL here
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_env import specs  # noqa: E402

from graspsim.controllers.policy.observation import ObservationLayout, fill_observation, reference_rows, scales
from graspsim.cost import stage_cost
from graspsim.errors import ConfigError
from graspsim.loopbody import measure
from graspsim.noise import draw_noise
from graspsim.plants import callbacks
from graspsim.plants.mujoco import default_mjcf, grasper_xml
from graspsim.plants.native import TAG


class GraspTask(control.Task):
    """Track the ramp-hold-ramp reference of ``scenario``."""

    def __init__(self, scenario) -> None:
        self.scenario = scenario
        self._ref_samples = scenario.reference_samples()
        self._dt = scenario.conventions.sample_period
        self._k = 0
        self._stage = 0.0
        self._noise = None
        self._rho = scenario.weights.rho(scenario.tissue)
        self.layout = ObservationLayout(control_period=self._dt, measurement=scenario.conventions.measurement)
        self._rows = reference_rows(self.layout, scenario.for_controllers())
        self._scales = scales(self.layout, scenario)
        self._last = 0.0

    def initialize_episode(self, physics) -> None:
        t = self.scenario.tissue
        physics.data.userdata[:3] = (TAG, t.alpha, t.beta)
        physics.data.qpos[0] = 0.0
        physics.data.qvel[0] = 0.0
        self._k = 0
        self._last = 0.0
        self._noise = draw_noise(self.scenario.noise, self.scenario.n_samples + 1, seed=self.scenario.seed, tissue=t)

    def action_spec(self, physics):
        peak = self.scenario.tissue.peak_force
        return specs.BoundedArray((1,), np.float64, -peak, peak, name="force")

    def before_step(self, action, physics) -> None:
        # the stage cost of this period: the state at its start, the held force, x_r(t_k), u_r(t_k)
        k = self._k
        ref = self._ref_samples
        u = float(np.asarray(action).reshape(-1)[0])
        physics.data.ctrl[0] = u
        self._last = min(max(u, -self.scenario.tissue.peak_force), self.scenario.tissue.peak_force)
        w = self.scenario.weights
        e1 = physics.data.qpos[0] - ref.x1r[k]
        e2 = physics.data.qvel[0] - ref.x2r[k]
        self._stage = float(stage_cost(e1, e2, u - ref.u_ref[k], w.position, w.velocity, self._rho)) * self._dt

    def after_step(self, physics) -> None:
        self._k += 1

    def get_observation(self, physics):
        # the runner's measurement (graspsim.loopbody), position and velocity both observed
        k = min(self._k, self._noise.position.shape[0] - 1)
        y1, y2 = measure(physics.data.qpos[0], physics.data.qvel[0], self._noise.position[k],
                         self._noise.velocity[k], True)
        obs = np.zeros(self.layout.size)
        fill_observation(obs, self._rows[min(self._k, self._rows.shape[0] - 1)], y1, y2, self._last, *self._scales)
        return collections.OrderedDict(position=np.array([y1]), velocity=np.array([y2]), observation=obs)

    def get_reward(self, physics) -> float:
        return -self._stage


def grasp_environment(scenario, *, mjcf_path=None, tissue_callback: str = "native") -> control.Environment:
    """A dm_env environment of one grasp; close it to release the tissue callback."""
    if getattr(scenario, "plant_tissue", None) is not None:
        raise ConfigError("tissue", scenario.plant_tissue.model, "allowed: exponential in the dm_control environment")
    xml = grasper_xml(scenario, mjcf_path)
    try:
        physics = dm_mujoco.Physics.from_xml_string(xml)
    except Exception as exc:  # dm_control wraps MuJoCo's compile error in its own type
        raise ConfigError("mjcf", str(mjcf_path or default_mjcf()),
                          f"allowed: a model MuJoCo compiles ({exc})") from None
    callbacks.acquire(tissue_callback)
    env = _Environment(
        physics,
        GraspTask(scenario),
        time_limit=scenario.reference_spec.t_final,
        control_timestep=scenario.conventions.sample_period,
    )
    return env


class _Environment(control.Environment):
    _released = False

    def close(self) -> None:
        if not self._released:
            self._released = True
            callbacks.release()
        super().close()
