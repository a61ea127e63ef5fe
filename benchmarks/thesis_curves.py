"""
PO²PE learning curves on the thesis's tasks with the settings of ``zoo_hyperparams/po2pe.yml``, several seeds,
summarised at a few iterations (mean and min-max across seeds of the batch's mean return).

Usage::

    python benchmarks/thesis_curves.py --env RllabCartPole-v0 --seeds 0 19 42 66 72 --iterations 50
    python benchmarks/thesis_curves.py --env RllabSwimmer-v5 --seeds 0 --iterations 50 -params log_std_init=-0.6
    python benchmarks/thesis_curves.py --env RllabCartPole-v0 --seeds 0 --env-kwargs normalized_actions=false
    python benchmarks/thesis_curves.py --env RllabCartPole-v0 --seeds 0 --n-envs 100   # native vector env

One csv per seed is written to ``--output`` (default ``runs/thesis_curves/<env>/seed_<s>.csv``).
"""

import argparse
import os
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.logger import CSVOutputFormat, Logger

import sb3_po2pe  # noqa: F401  (registers the tasks)
from sb3_po2pe import PO2PE, make_vec_env

if __package__ in (None, ""):  # run as a script (python benchmarks/thesis_curves.py): the repository on the path
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))
from benchmarks.compare.zoo_settings import thesis_settings  # the zoo files, read the zoo's way


def run(
    env_id: str,
    seed: int,
    iterations: int,
    csv_path: str,
    overrides: dict[str, Any],
    extra_env_kwargs: dict[str, Any],
    n_envs: int = 1,
) -> np.ndarray:
    """Mean batch return at every iteration of one seed (``n_envs > 1``: on ``sb3_po2pe.make_vec_env``)."""
    policy, kwargs, env_kwargs = thesis_settings(env_id)
    env_kwargs.update(extra_env_kwargs)
    if "log_std_init" in overrides:
        kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), "log_std_init": overrides.pop("log_std_init")}
    kwargs.update(overrides)
    env = gym.make(env_id, **env_kwargs) if n_envs == 1 else make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs)
    model = PO2PE(policy, env, seed=seed, **kwargs)
    model.set_logger(Logger(None, [CSVOutputFormat(csv_path)]))
    returns = []
    for i in range(iterations):
        model.learn(total_timesteps=1, reset_num_timesteps=(i == 0))  # one batch
        assert model._last_batch is not None
        returns.append(float(model._last_batch.episode_rewards.mean()))
    return np.array(returns)


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, n_resamples: int = 10_000) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean across seeds (the thesis's figures use the same kind)."""
    means = values[rng.integers(0, len(values), size=(n_resamples, len(values)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="RllabCartPole-v0")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 19, 42, 66, 72])
    parser.add_argument("--iterations", type=int, default=50)
    parser.add_argument("--checkpoints", type=int, nargs="+", default=[1, 5, 10, 20, 30, 40, 50])
    parser.add_argument("--output", default=None)
    parser.add_argument("-params", nargs="*", default=[], help="overrides, e.g. delta=0.9 log_std_init=-0.6")
    parser.add_argument("--env-kwargs", nargs="*", default=[], help="e.g. normalized_actions=false")
    parser.add_argument("--n-envs", type=int, default=1, help="environments (> 1: sb3_po2pe.make_vec_env, native if possible)")
    args = parser.parse_args()
    overrides = {k: yaml.safe_load(v) for k, v in (p.split("=", 1) for p in args.params)}
    env_kwargs = {k: yaml.safe_load(v) for k, v in (p.split("=", 1) for p in args.env_kwargs)}
    output = args.output or os.path.join("runs", "thesis_curves", args.env)
    os.makedirs(output, exist_ok=True)

    curves = []
    for seed in args.seeds:
        start, cpu = time.time(), time.process_time()
        csv_path = os.path.join(output, f"seed_{seed}.csv")
        curve = run(args.env, seed, args.iterations, csv_path, dict(overrides), env_kwargs, args.n_envs)
        curves.append(curve)
        points = " ".join(f"{c}:{curve[c - 1]:.1f}" for c in args.checkpoints if c <= len(curve))
        print(f"seed {seed}: {points}  ({time.time() - start:.0f} s, cpu {time.process_time() - cpu:.0f} s)", flush=True)
    table = np.array(curves)
    print(f"\n{args.env} {env_kwargs or ''}, {len(args.seeds)} seeds {args.seeds}, overrides {overrides or 'none'}")
    print(f"n_envs {args.n_envs}")
    print("| iteration | mean [95% bootstrap c.i.] | min | max |\n|---|---|---|---|")
    rng = np.random.default_rng(0)
    for c in args.checkpoints:
        if c <= table.shape[1]:
            column = table[:, c - 1]
            low, high = bootstrap_ci(column, rng)
            print(f"| {c} | {column.mean():.1f} [{low:.1f}, {high:.1f}] | {column.min():.1f} | {column.max():.1f} |")


if __name__ == "__main__":
    main()
