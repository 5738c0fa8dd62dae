"""Train a Stable-Baselines3 agent on graspsim/Grasp-v0 and save it as a policy callable.

Needs (beside graspsim): ``pip install "stable-baselines3>=2.3"`` (which installs PyTorch).
Run for the docs, never in CI:

    python examples/sb3/train_sb3.py --timesteps 200000 --out out/sb3
    PYTHONPATH=examples/sb3 graspsim benchmark --controller "policy@function=sb3_policy:act" --quick

The environment's observation is unit-scaled (``normalize=True``); SAC's action is squashed to
the Box, so the agent commands forces in [-peak, peak] directly.
"""

import argparse
from pathlib import Path

import gymnasium as gym

import graspsim.envs  # noqa: F401  (registers graspsim/Grasp-v0)

if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--timesteps", type=int, default=200_000, help="environment steps (1 ms each; 20,000 a grasp)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("out/sb3"))
    args = p.parse_args()
    from stable_baselines3 import SAC

    env = gym.make("graspsim/Grasp-v0", input_noise=5, output_noise=5, randomize=True)
    model = SAC("MlpPolicy", env, seed=args.seed, verbose=1)
    model.learn(total_timesteps=args.timesteps)
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "sac_grasp")
    print(f"saved {args.out / 'sac_grasp.zip'}; benchmark it with policy@function=sb3_policy:act")
