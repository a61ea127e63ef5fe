"""
How well the advantage credit's value function fits (``per_step_credit="advantage"``; P.13 of docs/pdis.md): PO²PE
trained with it, SB3's explained variance of every fit (of V before the fit, on the new batch's λ-returns) printed as
the mean over each eighth of the run, with the return of the last 20 episodes. Used to choose the critic's default
minibatch size (64; with 500, V was under-fitted on PO²PE's small batches).

Usage::

    python -m benchmarks.critic_fit --task pendulum --steps 15000 --critic-kwargs "{}" "dict(batch_size=500)"
    python -m benchmarks.critic_fit --task RllabSwimmer-v5 --steps 300000 --critic-kwargs "{}" "dict(batch_size=500)"

``pendulum`` is a 100-step InvertedPendulum-v5 with n = 10 episodes a batch (the tests' learner); any other task runs
its ``fast_pdis_adv`` variant of :mod:`benchmarks.beyond_the_thesis`.
"""

import argparse
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import sb3_po2pe  # noqa: F401  (registers the tasks)
from benchmarks.beyond_the_thesis import settings
from sb3_po2pe import PO2PE
from sb3_po2pe.common.value_function import StateValueFunction, parse_critic_kwargs


def explained_variances(task: str, steps: int, critic_kwargs: dict[str, Any], seed: int) -> tuple[np.ndarray, float]:
    """Every fit's explained variance over one run, and the mean return of its last 20 episodes."""
    record: list[float] = []
    fit = StateValueFunction.fit_batch

    def recorded(self: StateValueFunction, *args: Any) -> tuple[float, float]:
        out = fit(self, *args)
        record.append(out[1])
        return out

    StateValueFunction.fit_batch = recorded  # type: ignore[method-assign, assignment]
    try:
        if task == "pendulum":
            env = gym.make("InvertedPendulum-v5", max_episode_steps=100)
            kwargs: dict[str, Any] = dict(n_episodes=10, delta=0.9, estimator="pdis", control_variate=True)
            kwargs.update(per_step_credit="advantage", credit_discount=0.99)
        else:
            env, kwargs = gym.make(task), settings(task, "fast_pdis_adv")
        model = PO2PE("LinearPolicy", env, seed=seed, **{**kwargs, "critic_kwargs": critic_kwargs or None})
        model.learn(steps)
    finally:
        StateValueFunction.fit_batch = fit  # type: ignore[method-assign]
    assert model.ep_info_buffer is not None
    returns = [info["r"] for info in model.ep_info_buffer]
    return np.array(record), float(np.mean(returns[-20:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pendulum")
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--critic-kwargs", nargs="+", default=["{}", "dict(batch_size=500)"])
    args = parser.parse_args()
    th.set_num_threads(1)
    for text in args.critic_kwargs:
        critic_kwargs = parse_critic_kwargs(text) or {}
        explained, final = explained_variances(args.task, args.steps, critic_kwargs, args.seed)
        eighths = [float(np.mean(part)) for part in np.array_split(explained, 8)]
        print(
            f"{args.task} critic_kwargs={critic_kwargs}: {len(explained)} fits, explained variance by eighths "
            f"{[round(v, 2) for v in eighths]}, return of the last 20 episodes {final:.1f}"
        )


if __name__ == "__main__":
    main()
