"""The grasp as a dm_control ``control.Environment`` (dm_env API), on the MuJoCo plant.

An episode is one grasp of ``scenario``: the action is the force command [N]
(the actuator limits it to +-peak), one environment step is one sample period
(dm_control computes the physics sub-steps and refuses a period that is not a
whole multiple of the physics step), the observation is the measured position
and velocity with the scenario's output noise, and the reward is minus the
integrand of Eq. 4 times the period, so an episode's return is -J (true-state
convention, commanded force, no input noise: those belong to the runner).
"""

from __future__ import annotations

import collections
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "disable")  # headless: dm_control needs no OpenGL here
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_env import specs  # noqa: E402

from graspsim.cost import stage_cost
from graspsim.noise import draw_noise
from graspsim.plants import callbacks
from graspsim.plants.mujoco import grasper_xml, load_model
from graspsim.plants.native import TAG


class GraspTask(control.Task):
    """Track the ramp-hold-ramp reference of ``scenario``."""

    def __init__(self, scenario) -> None:
        self.scenario = scenario
        self._ref = scenario.reference
        self._dt = scenario.conventions.sample_period
        self._k = 0
        self._noise = None
        self._rho = scenario.weights.rho(scenario.tissue)

    def initialize_episode(self, physics) -> None:
        t = self.scenario.tissue
        physics.data.userdata[:3] = (TAG, t.alpha, t.beta)
        physics.data.qpos[0] = 0.0
        physics.data.qvel[0] = 0.0
        self._k = 0
        self._noise = draw_noise(self.scenario.noise, self.scenario.n_samples + 1, seed=self.scenario.seed, tissue=t)

    def action_spec(self, physics):
        peak = self.scenario.tissue.peak_force
        return specs.BoundedArray((1,), np.float64, -peak, peak, name="force")

    def before_step(self, action, physics) -> None:
        physics.data.ctrl[0] = float(np.asarray(action).reshape(-1)[0])
        self._u = physics.data.ctrl[0]

    def after_step(self, physics) -> None:
        self._k += 1

    def get_observation(self, physics):
        k = min(self._k, self._noise.position.shape[0] - 1)
        return collections.OrderedDict(
            position=np.array([physics.data.qpos[0] + self._noise.position[k]]),
            velocity=np.array([physics.data.qvel[0] + self._noise.velocity[k]]),
        )

    def get_reward(self, physics) -> float:
        t = (self._k - 1) * self._dt
        x1r, x2r, _ = self._ref.evaluate(np.array(t))
        ur = self._ref.steady_input(np.array(t))
        w = self.scenario.weights
        # the state the period started from is not kept by dm_control; use the end state
        e1 = physics.data.qpos[0] - x1r
        e2 = physics.data.qvel[0] - x2r
        return -float(stage_cost(e1, e2, self._u - ur, w.position, w.velocity, self._rho)) * self._dt


def grasp_environment(scenario, *, mjcf_path=None, tissue_callback: str = "native") -> control.Environment:
    """A dm_env environment of one grasp; close it to release the tissue callback."""
    load_model(scenario, mjcf_path)  # compile once here for a clear error on a bad model
    physics = dm_mujoco.Physics.from_xml_string(grasper_xml(scenario, mjcf_path))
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
