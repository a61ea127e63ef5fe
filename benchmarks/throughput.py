"""
Throughput of PO²PE's ``learn()`` against a bare numpy loop on the same environment, in the same process.

For each task: steps per second of

- ``bare``: ``gym.make(task)`` stepped directly with a linear Gaussian policy in numpy (no SB3);
- ``sb3_collect``: SB3's own collection loop (PPO's ``collect_rollouts`` with a linear policy), as a
  reference for what the SB3 machinery costs;
- ``po2pe_learn``: ``PO2PE("LinearPolicy", env).learn(...)`` as a whole (collection and optimisation),
  with its collection and optimisation time split by a callback.

Rounds alternate the measurements so that the noise of a shared machine hits all of them alike; the
reported ratio is the median over rounds. Also timed: one offline optimisation (objective set-up and
one divergence-rule step) on a memory of n = 100 episodes of H = 500 steps.

Usage::

    python benchmarks/throughput.py                      # Swimmer, Hopper, HalfCheetah, InvertedDoublePendulum
    python benchmarks/throughput.py --tasks Swimmer-v5 --rounds 5
"""

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from sb3_po2pe import PO2PE
from sb3_po2pe.common.memory import Batch, BatchMemory
from sb3_po2pe.po2pe.offline_optimisation import RenyiBoundObjective, optimise_offline

HORIZON = 500


def make_env(task: str) -> gym.Env:
    return gym.make(task, max_episode_steps=HORIZON)


def bare_loop(task: str, n_steps: int, seed: int) -> float:
    """Steps per second of a numpy linear-Gaussian policy stepping the raw Gymnasium env."""
    env = make_env(task)
    rng = np.random.default_rng(seed)
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    weight = rng.normal(scale=0.1, size=(obs_dim, act_dim))
    low, high = env.action_space.low, env.action_space.high
    obs, _ = env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(n_steps):
        action = obs @ weight + 0.37 * rng.standard_normal(act_dim)
        obs, _, terminated, truncated, _ = env.step(np.clip(action, low, high))
        if terminated or truncated:
            obs, _ = env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return n_steps / elapsed


def sb3_collection(task: str, n_steps: int, seed: int) -> float:
    """Steps per second of SB3's on-policy collection loop (PPO, linear policy, one env)."""
    model = PPO("MlpPolicy", make_env(task), n_steps=n_steps, policy_kwargs=dict(net_arch=dict(pi=[], vf=[])), seed=seed)
    _, callback = model._setup_learn(n_steps)
    start = time.perf_counter()
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=n_steps)
    return n_steps / (time.perf_counter() - start)


class PhaseTimer(BaseCallback):
    """Wall time spent collecting (rollout start to end) versus the rest of ``learn()``."""

    def __init__(self) -> None:
        super().__init__()
        self.collect = 0.0
        self._start = 0.0

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.collect += time.perf_counter() - self._start

    def _on_step(self) -> bool:
        return True


def po2pe_learn(task: str, n_episodes: int, n_batches: int, seed: int) -> tuple[float, float, float]:
    """Steps per second of ``learn()`` as a whole, and the fractions of time collecting / optimising."""
    model = PO2PE("LinearPolicy", make_env(task), n_episodes=n_episodes, delta=0.99, shift_return=True, seed=seed)
    timer = PhaseTimer()
    # learn() stops after the batch that crosses total_timesteps: ask for n_batches batches exactly
    total = 0
    start = time.perf_counter()
    for _ in range(n_batches):
        model.learn(1, callback=timer, reset_num_timesteps=False)
        total = model.num_timesteps
    elapsed = time.perf_counter() - start
    return total / elapsed, timer.collect / elapsed, 1.0 - timer.collect / elapsed


def offline_optimisation_time(task: str, n_episodes: int = 100, horizon: int = HORIZON, repeats: int = 3) -> float:
    """Seconds for one offline optimisation (objective set-up and one divergence-rule step)."""
    env = make_env(task)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    model = PO2PE("LinearPolicy", env, n_episodes=n_episodes, seed=0)
    rng = np.random.default_rng(0)
    n_steps = n_episodes * horizon
    params = model._behavioural_parameters()
    log_std = model._behavioural_log_std()
    batch = Batch(
        observations=rng.normal(size=(n_steps, obs_dim)).astype(np.float32),
        actions=rng.normal(scale=0.37, size=(n_steps, act_dim)),
        episode_index=np.repeat(np.arange(n_episodes), horizon),
        returns=rng.uniform(0, 100, size=n_episodes),
        episode_rewards=np.zeros(n_episodes),
        lengths=np.full(n_episodes, horizon),
        parameters=params,
        log_std=log_std,
    )
    memory = BatchMemory(1)
    memory.add(batch)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        objective = RenyiBoundObjective(model.policy, memory, params, log_std, alpha=2.0, delta=0.99)
        optimise_offline(objective, th.as_tensor(params), step_size=1.0)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--tasks", nargs="+", default=["Swimmer-v5", "Hopper-v5", "HalfCheetah-v5", "InvertedDoublePendulum-v5"]
    )
    parser.add_argument("--episodes", type=int, default=20, help="episodes per PO2PE batch")
    parser.add_argument("--batches", type=int, default=3, help="PO2PE batches per round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    th.set_num_threads(1)

    print(f"torch threads: {th.get_num_threads()}, horizon {HORIZON}, {args.episodes} episodes per batch")
    columns = ["task", "bare loop (steps/s)", "SB3 collection / bare", "PO2PE learn() / bare", "PO2PE collecting"]
    print("| " + " | ".join([*columns, "PO2PE optimising"]) + " |")
    print("|" + "---|" * 6)
    for task in args.tasks:
        bare, sb3, po2pe, collect, optimise = [], [], [], [], []
        for r in range(args.rounds):
            n_steps = args.episodes * HORIZON
            bare.append(bare_loop(task, n_steps, seed=r))
            sb3.append(sb3_collection(task, n_steps, seed=r))
            sps, f_collect, f_opt = po2pe_learn(task, args.episodes, args.batches, seed=r)
            po2pe.append(sps)
            collect.append(f_collect)
            optimise.append(f_opt)
        ratio_sb3 = statistics.median(s / b for s, b in zip(sb3, bare, strict=True))
        ratio = statistics.median(p / b for p, b in zip(po2pe, bare, strict=True))
        print(
            f"| {task} | {statistics.median(bare):,.0f} | {ratio_sb3:.2f} | {ratio:.2f} | "
            f"{statistics.median(collect):.0%} | {statistics.median(optimise):.0%} |"
        )
    for task in args.tasks[:1]:
        seconds = offline_optimisation_time(task)
        print(f"\nOne offline optimisation on {task}, n = 100 episodes, H = {HORIZON}: {seconds:.3f} s (median of 3)")


if __name__ == "__main__":
    main()
