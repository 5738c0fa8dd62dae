"""Train a Stable-Baselines3 agent on graspsim/Grasp-v0, to benchmark it as a policy callable.

Needs (beside graspsim): ``pip install "stable-baselines3>=2.3"``, which installs PyTorch (the CPU
build is enough: ``pip install torch --index-url https://download.pytorch.org/whl/cpu``). Run for
the docs, never in CI:

    python examples/sb3/train_sb3.py --timesteps 1000000 --out out/sb3
    PYTHONPATH=examples/sb3 graspsim benchmark --controller "policy@function=sb3_policy:act" --quick

PPO on the unit-scaled observation (``normalize=True``), with the tissue of every episode drawn
from the benchmark's patient population (``randomize=True``) at 5 %/5 % noise; one step is the
default 1-ms control period, an episode 20,000 steps.
"""

import argparse
from pathlib import Path

import gymnasium as gym

import graspsim.envs  # noqa: F401  (registers graspsim/Grasp-v0)

if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--timesteps", type=int, default=1_000_000, help="environment steps (1 ms each; 20,000 a grasp)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("out/sb3"))
    args = p.parse_args()
    from stable_baselines3 import PPO

    env = gym.make("graspsim/Grasp-v0", input_noise=5, output_noise=5, randomize=True)
    model = PPO("MlpPolicy", env, seed=args.seed, verbose=0, device="cpu")
    model.learn(total_timesteps=args.timesteps)
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "grasp_agent")
    print(f"saved {args.out / 'grasp_agent.zip'}; benchmark it with policy@function=sb3_policy:act")
