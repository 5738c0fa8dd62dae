"""The trained agent as a callable obs -> force [N], for ``policy@function=sb3_policy:act``.

Set ``GRASPSIM_SB3_MODEL`` to the saved model (default ``out/sb3/grasp_agent.zip``).
"""

import os

_MODEL = None


def act(obs):
    global _MODEL
    if _MODEL is None:
        from stable_baselines3 import PPO

        _MODEL = PPO.load(os.environ.get("GRASPSIM_SB3_MODEL", "out/sb3/grasp_agent.zip"), device="cpu")
    action, _ = _MODEL.predict(obs, deterministic=True)
    return float(action[0])
