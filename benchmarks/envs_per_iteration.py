"""
PO²PE's learning per iteration on one environment against several sub-environments (docs/beyond-the-thesis.md, "One
environment or several"): the Cartpole with ``po2pe_fast.yml``'s entry (optionally another memory ``--capacity``),
one ``gym.make`` env against the native vector env of ``--n-envs`` sub-environments, the same seeds; prints the mean
batch return (over seeds) of the 10 iterations before each checkpoint.

Usage::

    python benchmarks/envs_per_iteration.py --capacity 1 --seeds 0 3 11 --steps 300000
"""

import argparse
import os
import sys

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.beyond_the_thesis import settings
from sb3_po2pe import PO2PE, make_vec_env

TASK = "RllabCartPole-v0"
CHECKPOINTS = (25, 50, 100, 150, 200)


class BatchMeans(BaseCallback):
    """The mean return of every batch."""

    def __init__(self) -> None:
        super().__init__()
        self.means: list[float] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        assert isinstance(self.model, PO2PE) and self.model.last_batch is not None
        self.means.append(float(np.mean(self.model.last_batch.episode_rewards)))


def batch_means(n_envs: int, seed: int, steps: int, capacity: int | None) -> np.ndarray:
    """The batch means of one run of the ``fast`` entry on ``n_envs`` environments (1: ``gym.make``)."""
    kwargs = settings(TASK, "fast")
    policy_kwargs = kwargs.pop("policy_kwargs")
    if capacity is not None:
        kwargs["capacity"] = capacity
    env = gym.make(TASK) if n_envs == 1 else make_vec_env(TASK, n_envs=n_envs, seed=seed)
    model = PO2PE("LinearPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **kwargs)
    callback = BatchMeans()
    model.learn(steps, callback=callback)
    return np.asarray(callback.means)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-envs", type=int, default=5)
    parser.add_argument("--capacity", type=int, default=None, help="memory C (default: the entry's)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 3, 11])
    parser.add_argument("--steps", type=int, default=300_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    print(f"| environments | iterations (shortest run) | mean batch return before iteration {list(CHECKPOINTS)} |")
    print("|---|---|---|")
    for n_envs in (1, args.n_envs):
        curves = [batch_means(n_envs, seed, args.steps, args.capacity) for seed in args.seeds]
        shortest = min(len(curve) for curve in curves)
        means = [round(float(np.mean([c[k - 10 : k].mean() for c in curves]))) for k in CHECKPOINTS if k <= shortest]
        print(f"| {n_envs} | {shortest} | {means} |", flush=True)


if __name__ == "__main__":
    main()
