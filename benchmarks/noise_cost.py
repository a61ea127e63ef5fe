"""
What the exploration noise costs a trained policy: PO²PE trained with a variant of :mod:`benchmarks.beyond_the_thesis`,
then SB3's ``evaluate_policy`` with and without the noise (``deterministic=True``: the Gaussian's mean). Used to ask
whether the Swimmer's plateau near 91 is the price of the fixed exploration std (docs/beyond-the-thesis.md).

Usage::

    python -m benchmarks.noise_cost --task RllabSwimmer-v5 --variant fast --steps 800000 --seed 0
"""

import argparse

import gymnasium as gym
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy

import sb3_po2pe  # noqa: F401  (registers the tasks)
from benchmarks.beyond_the_thesis import settings
from sb3_po2pe import PO2PE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="RllabSwimmer-v5")
    parser.add_argument("--variant", default="fast")
    parser.add_argument("--steps", type=int, default=800_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = PO2PE("LinearPolicy", gym.make(args.task), seed=args.seed, **settings(args.task, args.variant))
    model.learn(args.steps)
    env = gym.make(args.task)
    env.reset(seed=args.seed + 1000)
    for deterministic in (False, True):
        mean, std = evaluate_policy(model, env, n_eval_episodes=args.episodes, deterministic=deterministic)
        label = "without the noise (the mean action)" if deterministic else "with the noise"
        print(f"{args.task} {args.variant} seed {args.seed}, {args.steps} steps, {label}: {mean:.2f} ± {std:.2f}")
    print(f"exploration log-std: {model.policy.log_std.detach().numpy()}")


if __name__ == "__main__":
    main()
