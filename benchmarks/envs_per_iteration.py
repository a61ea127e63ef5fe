"""
PO²PE's learning per iteration on one environment against several sub-environments (docs/beyond-the-thesis.md, "One
environment or several"): the Cartpole with ``po2pe_fast.yml``'s entry as it was when this was measured, without the
control variate (the ``fast_no_cv`` variant of ``benchmarks.beyond_the_thesis``; optionally another memory ``--capacity``),
one ``gym.make`` env against the native vector env of ``--n-envs`` sub-environments, the same seeds, ``--iterations``
batches each. Prints, per layout, the mean batch return over the 10 iterations before each checkpoint (mean over
seeds with a 95 % bootstrap interval), and the two-sided Welch t-test and Mann-Whitney U test of one layout against
the other per checkpoint (each seed's 10-iteration mean is one sample).

Usage::

    python benchmarks/envs_per_iteration.py --capacity 1 --iterations 150 --seeds $(seq 100 119)

(Sub-environment ``i`` of seed ``s`` is seeded ``s + i``: seeds spaced by at least ``--n-envs``, e.g. ``$(seq 100 5
195)``, keep the runs' environment streams apart.)
"""

import argparse
import os
import sys

import gymnasium as gym
import numpy as np
import torch as th
from scipy import stats
from stable_baselines3.common.callbacks import BaseCallback

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.beyond_the_thesis import settings
from sb3_po2pe import PO2PE, make_vec_env

TASK = "RllabCartPole-v0"
CHECKPOINTS = (10, 25, 50, 100, 150, 200, 300)


class BatchMeans(BaseCallback):
    """The mean return of every batch; stops the run after ``iterations`` batches."""

    def __init__(self, iterations: int) -> None:
        super().__init__()
        self.iterations = iterations
        self.means: list[float] = []

    def _on_step(self) -> bool:
        return len(self.means) < self.iterations

    def _on_rollout_end(self) -> None:
        assert isinstance(self.model, PO2PE) and self.model.last_batch is not None
        self.means.append(float(np.mean(self.model.last_batch.episode_rewards)))


def batch_means(n_envs: int, seed: int, iterations: int, capacity: int | None) -> np.ndarray:
    """The batch means of one run of the ``fast_no_cv`` variant on ``n_envs`` environments (1: ``gym.make``)."""
    kwargs = settings(TASK, "fast_no_cv")
    policy_kwargs = kwargs.pop("policy_kwargs")
    if capacity is not None:
        kwargs["capacity"] = capacity
    env = gym.make(TASK) if n_envs == 1 else make_vec_env(TASK, n_envs=n_envs, seed=seed)
    model = PO2PE("LinearPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **kwargs)
    callback = BatchMeans(iterations)
    model.learn(10**9, callback=callback)
    return np.asarray(callback.means[:iterations])


def interval(values: np.ndarray) -> str:
    """'mean [low, high]': the mean with its 95 % bootstrap interval (percentile, 10 000 resamples, fixed seed)."""
    result = stats.bootstrap((values,), np.mean, n_resamples=10_000, method="percentile", random_state=0)
    low, high = result.confidence_interval
    return f"{values.mean():.0f} [{low:.0f}, {high:.0f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-envs", type=int, default=5)
    parser.add_argument("--capacity", type=int, default=None, help="memory C (default: the entry's)")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(100, 120)))
    parser.add_argument("--iterations", type=int, default=150)
    parser.add_argument("--save", default=None, help="an .npz file that keeps every run's batch means as it ends")
    args = parser.parse_args()
    if args.iterations < CHECKPOINTS[0]:
        parser.error(f"--iterations: at least {CHECKPOINTS[0]}, got {args.iterations}")
    if args.n_envs < 2:
        parser.error(f"--n-envs: at least 2 (compared with one environment), got {args.n_envs}")
    th.set_num_threads(1)
    layouts = (1, args.n_envs)
    curves: dict[int, np.ndarray] = {}
    done: dict[str, np.ndarray] = {}
    for n in layouts:
        runs = []
        for seed in args.seeds:
            runs.append(batch_means(n, seed, args.iterations, args.capacity))
            done[f"envs{n}_seed{seed}"] = runs[-1]
            print(f"{n} env(s), seed {seed}: last 10 batches {runs[-1][-10:].mean():.0f}", file=sys.stderr, flush=True)
            if args.save:
                np.savez(args.save, **done)  # type: ignore[arg-type]
        curves[n] = np.stack(runs)
    checkpoints = [k for k in CHECKPOINTS if k <= args.iterations]
    print(f"Mean batch return of the 10 iterations up to each checkpoint (included), seeds {args.seeds}:\n")
    print(f"| iteration | one environment | {args.n_envs} sub-environments | Welch p | Mann-Whitney p |")
    print("|---|---|---|---|---|")
    for k in checkpoints:
        one, several = (curves[n][:, k - 10 : k].mean(axis=1) for n in layouts)
        welch = stats.ttest_ind(one, several, equal_var=False).pvalue
        mann_whitney = stats.mannwhitneyu(one, several).pvalue
        print(f"| {k} | {interval(one)} | {interval(several)} | {welch:.2f} | {mann_whitney:.2f} |", flush=True)


if __name__ == "__main__":
    main()
