"""
Would a baseline that depends on the state, beside the per-time-step one, narrow PDIS-PO²PE's direction on the Swimmer?

An offline check, not a learning run. It trains the Swimmer's ``po2pe_fast.yml`` entry (PDIS on r − min r with its
per-time-step baseline, P.10 of docs/pdis.md) on one environment, keeps the batch drawn at given step counts, and
compares, on each batch and at the target (C = 1, ρ = 1, so the credit of step j is ``G_{τ,j}²`` minus a baseline):

- ``per-step``: the baseline of the entry, the mean of ``G_j²`` over the other trajectories at step j;
- ``per-step+state``: per-step intercepts and a linear function of the observation shared by all steps, fitted by least
  squares on the other trajectories (leave one out, as the entry's; a ridge of 1e-6 of the mean diagonal);
- ``none``: no baseline.

For each it prints the mean squared credit and the variance of the direction ``(1/N) Σ_τ Σ_j credit ∇ log π(a_j|s_j)``
(the trace of its covariance, estimated from the N trajectories), relative to ``per-step``. A state baseline worth
building would lower both clearly on every batch.

    python -m benchmarks.state_baseline_check --steps 100000 300000 600000 --seed 0
"""

import argparse
import copy
import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from sb3_po2pe import PO2PE
from sb3_po2pe.common.memory import Batch

ZOO_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "zoo_hyperparams", "po2pe_fast.yml")
TASK = "RllabSwimmer-v5"


def entry_settings() -> dict[str, Any]:
    """PO2PE keyword arguments of the Swimmer's entry in zoo_hyperparams/po2pe_fast.yml."""
    with open(ZOO_FILE) as file:
        entry = dict(yaml.safe_load(file)[TASK])
    for zoo_key in ("n_timesteps", "policy", "n_envs"):
        entry.pop(zoo_key)
    entry["policy_kwargs"] = eval(entry["policy_kwargs"])  # the zoo's convention: a dict literal
    return entry


class KeepBatches(BaseCallback):
    """Keep a copy of the newest batch once the step count passes each of ``steps``."""

    def __init__(self, steps: list[int]):
        super().__init__()
        self.steps, self.kept = steps, {}  # type: ignore[var-annotated]

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        for steps in self.steps:
            if steps not in self.kept and self.num_timesteps >= steps:
                self.kept[steps] = copy.deepcopy(self.model.memory.batches[-1])  # type: ignore[attr-defined]


def credits(batch: Batch, ridge: float = 1e-6) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The credits ``(n, L)`` of every baseline, and the scores ``(n, L, A·d)`` of the linear policy's weights."""
    n, length = batch.n_episodes, int(batch.lengths[0])
    if not np.all(batch.lengths == length) or batch.rewards is None:
        raise ValueError("the Swimmer's episodes all last 500 steps and hold per-step rewards")
    shifted = (batch.rewards - batch.rewards.min()).reshape(n, length)
    to_go_squared = np.cumsum(shifted[:, ::-1], axis=1)[:, ::-1] ** 2
    obs = batch.observations.reshape(n, length, -1).astype(np.float64)
    actions = batch.actions.reshape(n, length, -1)
    dims = obs.shape[-1]
    weight = batch.parameters.reshape(actions.shape[-1], dims)  # LinearPolicy without a bias: the mean is W s
    z = (actions - obs @ weight.T) / np.exp(2.0 * batch.log_std)
    scores = (z[..., :, None] * obs[..., None, :]).reshape(n, length, -1)
    total = to_go_squared.sum(axis=0)
    per_step = to_go_squared - (total - to_go_squared) / (n - 1)
    with_state = np.empty_like(to_go_squared)
    for i in range(n):
        others = np.arange(n) != i
        g, x = to_go_squared[others], obs[others]
        g_mean, x_mean = g.mean(axis=0), x.mean(axis=0)  # per-step intercepts, profiled out
        x_c, g_c = x - x_mean, g - g_mean
        normal = np.einsum("nla,nlb->ab", x_c, x_c)
        w = np.linalg.solve(normal + ridge * np.trace(normal) / dims * np.eye(dims), np.einsum("nla,nl->a", x_c, g_c))
        with_state[i] = to_go_squared[i] - (g_mean + (obs[i] - x_mean) @ w)
    return {"none": to_go_squared, "per-step": per_step, "per-step+state": with_state}, scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[100_000, 300_000, 600_000])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    keep = KeepBatches(sorted(args.steps))
    model = PO2PE("LinearPolicy", gym.make(TASK), seed=args.seed, **entry_settings())
    model.learn(max(args.steps) + 1, callback=keep)
    print("| batch at | its mean return | baseline | mean credit² (× per-step) | variance of the direction (× per-step) |")
    print("|---|---|---|---|---|")
    for steps in sorted(keep.kept):
        batch = keep.kept[steps]
        by_baseline, scores = credits(batch)
        rows = {}
        for name, credit in by_baseline.items():
            direction = np.einsum("nl,nlk->nk", credit, scores)
            rows[name] = (float((credit**2).mean()), float(direction.var(axis=0, ddof=1).sum() / len(direction)))
        reference = rows["per-step"]
        for name, (square, variance) in rows.items():
            print(
                f"| {steps // 1000}k | {batch.episode_rewards.mean():.1f} | {name} | {square / reference[0]:.3g} | "
                f"{variance / reference[1]:.3g} |"
            )


if __name__ == "__main__":
    main()
