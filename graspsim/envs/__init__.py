"""Gymnasium environments of the grasp: importing this module registers ``graspsim/Grasp-v0``.

    >>> import gymnasium as gym, graspsim.envs
    >>> env = gym.make("graspsim/Grasp-v0", tissue="qlv", input_noise=5, output_noise=5)

See :class:`graspsim.envs.grasp.GraspEnv` for the options, the observation and the reward.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from graspsim.envs.grasp import GraspEnv

ENV_ID = "graspsim/Grasp-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="graspsim.envs.grasp:GraspEnv")

__all__ = ["ENV_ID", "GraspEnv"]
