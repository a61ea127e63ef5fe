"""
PO²PE beyond the thesis (docs/beyond-the-thesis.md): named variants of the thesis's settings, several seeds, at an
equal environment-step budget, with percentile-bootstrap intervals across seeds (``scipy.stats.bootstrap``).

A variant is the task's entry of ``zoo_hyperparams/po2pe.yml`` (the thesis's Appendix B) with some keyword arguments
changed (:data:`VARIANTS`), or the task's entry of another zoo file (``fast``: ``zoo_hyperparams/po2pe_fast.yml``),
with or without keyword arguments changed (``fast_scaled``).
A run trains ``PO2PE`` on ``Monitor(gym.make(task))`` with one torch thread and keeps every training episode
(return, length) in ``<out>/<task>/<variant>/<seed>.npz``; a run with a file is never redone. With ``--native`` it
runs on the task's native vector env instead (as ``benchmarks.compare`` does: ``min(n_episodes, 20)`` environments,
100 on the Swimmer, the Half-Cheetah and the Cartpole) and keeps the batches' own episodes, each at the environment
steps consumed so far (the discarded ones included), in ``<out>/<task>/<variant>@native/<seed>.npz``.

Metrics of a variant (one value per seed, then mean and 95 % interval across seeds):

- steps to a rolling mean of the last 100 training episodes of at least each threshold (``--thresholds``; a seed
  that does not reach it counts as not reached and the mean is not given);
- the rolling mean of the last 100 training episodes at the budget, and the width of its interval (stability);
- wall-clock seconds per million environment steps.

Usage::

    python -m benchmarks.beyond_the_thesis run --task RllabCartPole-v0 --variants reference n10 n5_C3 --seeds 0 1 2
    python -m benchmarks.beyond_the_thesis report --task RllabCartPole-v0 --variants reference n10 n5_C3
    python -m benchmarks.beyond_the_thesis list
    python -m benchmarks.beyond_the_thesis peers --out runs/peers   # the headline table of a benchmarks.compare study

``peers`` reads a study of ``python -m benchmarks.compare`` (e.g. ``run peers --budget short``, which runs the
reference, ``po2pe_fast`` and the modern peers on Ray at equal environment steps) and prints, per task, one row per
algorithm: the steps to each threshold of the study, the final return with its interval and width, and the wall
time per million steps.
"""

import argparse
import math
import multiprocessing
import os
import re
import time
from typing import Any

import numpy as np
import yaml

from benchmarks.compare import statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ZOO_DIR = os.path.join(ROOT, "zoo_hyperparams")
WINDOW = 100

#: the Swimmer's po2pe_fast entry of 2026-12-17 over its po2pe.yml one (n = 20, threshold 300, h = (R - min R)^2),
#: the base of that task's later variants
_N20_T300_POWER2: dict[str, Any] = dict(n_episodes=20, max_log_divergence=300.0, power=2.0, shift_return=True)

#: name -> (what it changes, keyword arguments over the task's po2pe.yml entry, a zoo file name, or a zoo file name
#: with keyword arguments over its entry)
#: PDIS on r - min r with its per-time-step control variate (docs/pdis.md, P.10): the Swimmer's entry since 2026-12-18
_PDIS_CV: dict[str, Any] = dict(estimator="pdis", power=1.0, control_variate=True, shift_return=True)
#: the bound's own credit, for the variants that leave PDIS or its control variate (an entry's per-step credit needs both)
_MOMENT_CREDIT: dict[str, Any] = dict(per_step_credit="moment", credit_discount=1.0)

VARIANTS: dict[str, tuple[str, dict[str, Any] | str | tuple[str, dict[str, Any]]]] = {
    "reference": ("the thesis's settings (po2pe.yml)", {}),
    "n20": ("n = 20 episodes a batch", dict(n_episodes=20)),
    "n10": ("n = 10", dict(n_episodes=10)),
    "n5": ("n = 5", dict(n_episodes=5)),
    "n10_bisection": ("n = 10, step to the threshold by bisection", dict(n_episodes=10, step_search="bisection")),
    "n10_natural": ("n = 10, natural gradient", dict(n_episodes=10, direction="natural")),
    "n10_natural_bisection": (
        "n = 10, natural gradient, bisection",
        dict(n_episodes=10, direction="natural", step_search="bisection"),
    ),
    "n10_trust_region": ("n = 10, several steps within the threshold", dict(n_episodes=10, step_rule="trust_region")),
    "n10_shift": ("n = 10, h = R - min R", dict(n_episodes=10, shift_return=True)),
    "n10_delta0.99": ("n = 10, δ = 0.99", dict(n_episodes=10, delta=0.99)),
    "n10_C2": ("n = 10, C = 2 batches in the memory", dict(n_episodes=10, capacity=2)),
    "n10_C3": ("n = 10, C = 3", dict(n_episodes=10, capacity=3)),
    "n5_C2": ("n = 5, C = 2", dict(n_episodes=5, capacity=2)),
    "n5_C3": ("n = 5, C = 3", dict(n_episodes=5, capacity=3)),
    "n5_C5": ("n = 5, C = 5", dict(n_episodes=5, capacity=5)),
    "n5_C3_bisection": ("n = 5, C = 3, bisection", dict(n_episodes=5, capacity=3, step_search="bisection")),
    "n5_C3_per_step": (
        "n = 5, C = 3, threshold 0.18 per step",
        dict(n_episodes=5, capacity=3, max_log_divergence_per_step=0.18),
    ),
    "n5_C3_step0.3": ("n = 5, C = 3, ε0 = 0.3", dict(n_episodes=5, capacity=3, step_size=0.3)),
    "n10_threshold150": ("n = 10, max_log_divergence = 150", dict(n_episodes=10, max_log_divergence=150.0)),
    "n10_threshold300": ("n = 10, max_log_divergence = 300", dict(n_episodes=10, max_log_divergence=300.0)),
    "n10_log_std-0.6": ("n = 10, log-std -0.6", dict(n_episodes=10, policy_kwargs=dict(log_std_init=-0.6))),
    "n20_threshold300": ("n = 20, max_log_divergence = 300", dict(n_episodes=20, max_log_divergence=300.0)),
    "n10_C2_threshold300": (
        "n = 10, C = 2, max_log_divergence = 300",
        dict(n_episodes=10, capacity=2, max_log_divergence=300.0),
    ),
    "n5_bisection": ("n = 5, bisection", dict(n_episodes=5, step_search="bisection")),
    "optuna_cartpole": (
        "the best of 30 trials of the zoo's -optimize on the Cartpole (200k steps a trial, deterministic evaluation)",
        dict(
            n_episodes=10,
            capacity=5,
            delta=1.0 - 0.017544634800346532,
            step_size=0.11981339348640369,
            power=4.0,
            max_log_divergence=99.11627870090032,
            direction="natural",
            policy_kwargs=dict(log_std_init=-0.5780228412991326),
        ),
    ),
    "fast": ("the task's entry of po2pe_fast.yml", "po2pe_fast.yml"),
    "fast_threshold44": (
        "the task's entry of po2pe_fast.yml without the control variate, max_log_divergence = 44.36 (half the default)",
        ("po2pe_fast.yml", dict(max_log_divergence=44.36, control_variate=False, **_MOMENT_CREDIT)),
    ),
    "fast_threshold22": (
        "the task's entry of po2pe_fast.yml without the control variate, max_log_divergence = 22.18 (a quarter of the "
        "default)",
        ("po2pe_fast.yml", dict(max_log_divergence=22.18, control_variate=False, **_MOMENT_CREDIT)),
    ),
    "fast_no_cv": (
        "the task's entry of po2pe_fast.yml without the control variate (the Cartpole's entry until 2026-12-18)",
        ("po2pe_fast.yml", dict(control_variate=False, **_MOMENT_CREDIT)),
    ),
    "fast_pdis_shift": (
        "the task's entry of po2pe_fast.yml with per-decision importance sampling on r - min r (for negative rewards)",
        ("po2pe_fast.yml", dict(estimator="pdis", power=1.0, control_variate=False, shift_return=True, **_MOMENT_CREDIT)),
    ),
    "fast_no_pdis_cv": (
        "the task's entry of po2pe_fast.yml with the trajectory-wise estimator, h = (R - min R)^2 and no control variate "
        "(the Swimmer's entry until 2026-12-18)",
        ("po2pe_fast.yml", dict(estimator="is", power=2.0, control_variate=False, **_MOMENT_CREDIT)),
    ),
    "fast_pdis_cv": (
        "the task's entry of po2pe_fast.yml with per-decision importance sampling on r - min r and its per-time-step "
        "control variate (a baseline per time step, leave one out)",
        ("po2pe_fast.yml", _PDIS_CV),
    ),
    **{
        f"fast_pdis_cv_n{n}": (
            f"as fast_pdis_cv with n = {n} episodes a batch (more, smaller updates)",
            ("po2pe_fast.yml", {**_PDIS_CV, "n_episodes": n}),
        )
        for n in (10, 5)
    },
    **{
        f"fast_pdis_cv_threshold{threshold}": (
            f"as fast_pdis_cv with max_log_divergence = {threshold} (the step's length)",
            ("po2pe_fast.yml", {**_PDIS_CV, "max_log_divergence": float(threshold)}),
        )
        for threshold in (600, 150)
    },
    **{
        f"fast_pdis_cv_threshold{start}to{final}": (
            f"as fast_pdis_cv with max_log_divergence moving linearly from {start} at the start to {final} at the end of "
            "learn() (max_log_divergence_final: long steps early, short ones near the end)",
            ("po2pe_fast.yml", {**_PDIS_CV, "max_log_divergence": float(start), "max_log_divergence_final": float(final)}),
        )
        for start, final in ((600, 60), (300, 30))
    },
    **{
        f"fast_final{final}": (
            f"the task's entry of po2pe_fast.yml with max_log_divergence moving linearly from the entry's value at the start "
            f"to {final} at the end of learn() (max_log_divergence_final)",
            ("po2pe_fast.yml", {"max_log_divergence_final": float(final)}),
        )
        for final in (20, 40)
    },
    "fast_return": (
        "the task's entry of po2pe_fast.yml with its per-time-step control variate and every step's credit divided by "
        "its scale of the reward-to-go (per_step_credit='return': all time steps weigh alike; needs PDIS)",
        ("po2pe_fast.yml", dict(control_variate=True, per_step_credit="return")),
    ),
    "fast_pdis_cv_return": (
        "as fast_pdis_cv (PDIS on r - min r with the per-time-step control variate), every step's credit divided by its "
        "scale of the reward-to-go (per_step_credit='return')",
        ("po2pe_fast.yml", {**_PDIS_CV, "per_step_credit": "return"}),
    ),
    **{
        f"fast_pg{'' if discount == 1.0 else f'_discount{discount}'}": (
            "the task's entry of po2pe_fast.yml with PDIS's direction replaced by the per-decision policy gradient of the "
            f"return (per_step_credit='policy_gradient', credit_discount={discount}), a per-time-step baseline; the bound "
            "sets only the step's length",
            ("po2pe_fast.yml", dict(control_variate=True, per_step_credit="policy_gradient", credit_discount=discount)),
        )
        for discount in (1.0, 0.99, 0.995)
    },
    "fast_pg_discount0.99_natural": (
        "as fast_pg_discount0.99 with the natural gradient (direction='natural': the policy's Fisher information over the "
        "memory's states, TRPO's metric)",
        (
            "po2pe_fast.yml",
            dict(control_variate=True, per_step_credit="policy_gradient", credit_discount=0.99, direction="natural"),
        ),
    ),
    "fast_pdis_pg_discount0.99": (
        "the task's entry of po2pe_fast.yml with PDIS and the per-decision policy gradient as the direction "
        "(per_step_credit='policy_gradient', credit_discount=0.99: TRPO's discount, a per-time-step baseline; r - min r "
        "for the bound)",
        ("po2pe_fast.yml", {**_PDIS_CV, "per_step_credit": "policy_gradient", "credit_discount": 0.99}),
    ),
    **{
        f"fast_pdis_adv{'' if lam == 0.95 else f'_lambda{lam}'}": (
            "the task's entry of po2pe_fast.yml with PDIS and the per-decision generalised advantage estimate on a learned "
            f"V(s, t) as the direction (per_step_credit='advantage', credit_discount=0.99, credit_lambda={lam}: TRPO's "
            "discount, λ and critic, regressed on the newest batch; r - min r for the bound)",
            (
                "po2pe_fast.yml",
                {**_PDIS_CV, "per_step_credit": "advantage", "credit_discount": 0.99, "credit_lambda": lam},
            ),
        )
        for lam in (0.95, 1.0, 0.9)
    },
    "fast_pdis_adv_critic500": (
        "as fast_pdis_adv with the critic's minibatches of 500 steps (the RL Zoo's TRPO batch_size; the default "
        "is 64: with 500 V was under-fitted on small batches)",
        (
            "po2pe_fast.yml",
            {
                **_PDIS_CV,
                "per_step_credit": "advantage",
                "credit_discount": 0.99,
                "critic_kwargs": dict(batch_size=500),
            },
        ),
    ),
    "fast_natural": (
        "the task's entry of po2pe_fast.yml with the natural gradient (direction='natural')",
        ("po2pe_fast.yml", dict(direction="natural")),
    ),
    "fast_is_power2": (
        "the task's entry of po2pe_fast.yml with n = 5, C = 5, the trajectory-wise estimator and h = R^2 (the double "
        "pendulum's entry until 2026-12-18)",
        ("po2pe_fast.yml", dict(estimator="is", power=2.0, n_episodes=5, capacity=5, **_MOMENT_CREDIT)),
    ),
    "fast_cv": (
        "the task's entry of po2pe_fast.yml with the control variate (ρ-weighted, least-squares b)",
        ("po2pe_fast.yml", dict(control_variate=True)),
    ),
    "fast_pdis": (
        "the task's entry of po2pe_fast.yml with n = 5, C = 5 and per-decision importance sampling (h = R: PDIS needs "
        "power 1; without the control variate; the double pendulum's entry on 2026-12-18)",
        (
            "po2pe_fast.yml",
            dict(estimator="pdis", power=1.0, control_variate=False, n_episodes=5, capacity=5, **_MOMENT_CREDIT),
        ),
    ),
    "fast_threshold150": (
        "the task's entry of po2pe_fast.yml with n = 5, C = 5 and max_log_divergence = 150 (1.7× the default, a longer "
        "step)",
        ("po2pe_fast.yml", dict(max_log_divergence=150.0, n_episodes=5, capacity=5)),
    ),
    "fast_threshold300": (
        "the task's entry of po2pe_fast.yml with n = 5, C = 5 and max_log_divergence = 300 (3.4× the default; the "
        "Swimmer's entry's)",
        ("po2pe_fast.yml", dict(max_log_divergence=300.0, n_episodes=5, capacity=5)),
    ),
    "fast_n3": (
        "the task's entry of po2pe_fast.yml with n = 3 episodes a batch and a memory of C = 5 batches (more, smaller "
        "updates, a smaller memory)",
        ("po2pe_fast.yml", dict(n_episodes=3, capacity=5)),
    ),
    **{
        f"fast_n{n}_C{capacity}": (
            f"the task's entry of po2pe_fast.yml with n = {n} episodes a batch and a memory of C = {capacity} batches "
            f"({n * capacity} episodes)",
            ("po2pe_fast.yml", dict(n_episodes=n, capacity=capacity)),
        )
        for n, capacity in ((3, 8), (2, 12), (3, 12))
    },
    **{
        f"fast_delta{delta}": (
            f"the task's entry of po2pe_fast.yml with δ = {delta} (the confidence penalty's (1 - δ) / δ = "
            f"{(1 - delta) / delta:.3g}; 0.0101 at δ = 0.99)",
            ("po2pe_fast.yml", dict(delta=delta)),
        )
        for delta in (0.999, 0.9)
    },
    "fast_bisection": (
        "the task's entry of po2pe_fast.yml with the step taken to the divergence threshold by bisection (instead of up "
        "to a factor 2 short of it)",
        ("po2pe_fast.yml", dict(step_search="bisection")),
    ),
    "fast_scaled": (
        "the task's entry of po2pe_fast.yml without the control variate, the step where the observations have unit scale "
        "over the memory",
        ("po2pe_fast.yml", dict(direction="scaled", control_variate=False, **_MOMENT_CREDIT)),
    ),
    "n5_C10": ("n = 5, C = 10", dict(n_episodes=5, capacity=10)),
    "n3_C5": ("n = 3, C = 5", dict(n_episodes=3, capacity=5)),
    "n5_C5_delta0.75": ("n = 5, C = 5, δ = 0.75", dict(n_episodes=5, capacity=5, delta=0.75)),
    "n5_C5_power2": ("n = 5, C = 5, h = R^2", dict(n_episodes=5, capacity=5, power=2.0)),
    "n5_C5_power2_cv": (
        "n = 5, C = 5, h = R^2, control variate (ρ-weighted, least-squares b)",
        dict(n_episodes=5, capacity=5, power=2.0, control_variate=True),
    ),
    "n5_C5_shift": ("n = 5, C = 5, h = R - min R", dict(n_episodes=5, capacity=5, shift_return=True)),
    "n5_C5_pdis": ("n = 5, C = 5, per-decision importance sampling", dict(n_episodes=5, capacity=5, estimator="pdis")),
    "n5_C5_learn_std": ("n = 5, C = 5, learnable log-std", dict(n_episodes=5, capacity=5, policy_kwargs=dict(learn_std=True))),
    "n5_C5_threshold300": (
        "n = 5, C = 5, max_log_divergence = 300",
        dict(n_episodes=5, capacity=5, max_log_divergence=300.0),
    ),
    "n5_C5_power2_threshold300": (
        "n = 5, C = 5, h = R^2 (or (R - min R)^2 where the entry shifts), max_log_divergence = 300",
        dict(n_episodes=5, capacity=5, power=2.0, max_log_divergence=300.0),
    ),
    "n5_C5_power2_threshold1000": (
        "n = 5, C = 5, h = R^2 (or (R - min R)^2 where the entry shifts), max_log_divergence = 1000",
        dict(n_episodes=5, capacity=5, power=2.0, max_log_divergence=1000.0),
    ),
    "n20_threshold300_pdis": (
        "n = 20, max_log_divergence = 300, per-decision importance sampling (rewards shifted: r - min r >= 0)",
        dict(n_episodes=20, max_log_divergence=300.0, estimator="pdis", shift_return=True),
    ),
    "n20_threshold300_power2": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^2",
        dict(_N20_T300_POWER2),
    ),
    "n20_threshold300_power3": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^3",
        dict(_N20_T300_POWER2, power=3.0),
    ),
    "n20_threshold300_power4": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^4",
        dict(_N20_T300_POWER2, power=4.0),
    ),
    "n20_threshold300_power2_cv": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^2, control variate (mean baseline)",
        dict(_N20_T300_POWER2, control_variate=True),
    ),
    "n20_threshold300_cv": (
        "n = 20, max_log_divergence = 300, control variate (mean baseline)",
        dict(n_episodes=20, max_log_divergence=300.0, control_variate=True),
    ),
    "n10_threshold300_power2_cv": (
        "n = 10, max_log_divergence = 300, h = (R - min R)^2, control variate (mean baseline)",
        dict(_N20_T300_POWER2, n_episodes=10, control_variate=True),
    ),
    "n20_threshold300_power2_scaled": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^2, the step where the observations have unit scale",
        dict(_N20_T300_POWER2, direction="scaled"),
    ),
    "n20_threshold300_power2_bisection": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^2, step to the threshold by bisection",
        dict(_N20_T300_POWER2, step_search="bisection"),
    ),
    "n20_threshold400_power2": (
        "n = 20, max_log_divergence = 400, h = (R - min R)^2",
        dict(_N20_T300_POWER2, max_log_divergence=400.0),
    ),
    "n30_threshold300_power2": (
        "n = 30, max_log_divergence = 300, h = (R - min R)^2",
        dict(_N20_T300_POWER2, n_episodes=30),
    ),
    "n20_threshold300_power2_gamma0.99": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^2, R discounted with γ = 0.99 (modern TRPO's)",
        dict(_N20_T300_POWER2, gamma=0.99),
    ),
    "n20_threshold300_power2_gamma0.995": (
        "n = 20, max_log_divergence = 300, h = (R - min R)^2, R discounted with γ = 0.995",
        dict(_N20_T300_POWER2, gamma=0.995),
    ),
    "n10_threshold300_power2": (
        "n = 10, max_log_divergence = 300, h = (R - min R)^2",
        dict(_N20_T300_POWER2, n_episodes=10),
    ),
    "n20_threshold600": ("n = 20, max_log_divergence = 600", dict(n_episodes=20, max_log_divergence=600.0)),
    "n20_threshold1000": ("n = 20, max_log_divergence = 1000", dict(n_episodes=20, max_log_divergence=1000.0)),
    "n20_C2_threshold300_power2": (
        "n = 20, C = 2, max_log_divergence = 300, h = (R - min R)^2",
        dict(n_episodes=20, capacity=2, max_log_divergence=300.0, power=2.0, shift_return=True),
    ),
    "n10_C2_threshold300_power2": (
        "n = 10, C = 2, max_log_divergence = 300, h = (R - min R)^2",
        dict(n_episodes=10, capacity=2, max_log_divergence=300.0, power=2.0, shift_return=True),
    ),
}


def settings(task: str, variant: str) -> dict[str, Any]:
    """PO2PE keyword arguments of ``variant`` on ``task``."""
    from benchmarks.thesis_curves import thesis_settings

    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {sorted(VARIANTS)}")
    _, spec = VARIANTS[variant]
    if isinstance(spec, tuple):
        conf_name, change = spec[0], dict(spec[1])
    else:
        conf_name, change = (spec, {}) if isinstance(spec, str) else ("po2pe.yml", dict(spec))
    conf_file = os.path.join(ZOO_DIR, conf_name)
    policy, kwargs, env_kwargs = thesis_settings(task, conf_file)
    if policy != "LinearPolicy" or env_kwargs:
        raise ValueError(f"task: {task!r} needs a LinearPolicy entry without env_kwargs in {conf_file}")
    if "policy_kwargs" in change:  # a variant's policy keywords add to the entry's (its log-std stays)
        change["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}), **change["policy_kwargs"]}
    return {**kwargs, **change}


def check_settings(task: str, variant: str) -> dict[str, Any]:
    """
    :func:`settings`, checked by PO2PE's own validation with the class's defaults filled in, so that a variant the
    class refuses on ``task`` (e.g. the scaled step over an entry with ``estimator="pdis"``) fails before any run.

    :raises ValueError: naming the variant, the task and the refused parameter
    """
    from sb3_po2pe.common.episodic_algorithm import check_construction_arguments
    from sb3_po2pe.po2pe.po2pe import PO2PE, check_hyperparameters

    kwargs = settings(task, variant)
    try:
        check_construction_arguments(PO2PE, check_hyperparameters, **kwargs)
    except ValueError as error:
        raise ValueError(f"variant {variant!r} on {task}: {error}") from error
    return kwargs


def variant_folder(out: str, task: str, variant: str, native: bool = False) -> str:
    """The folder of a variant's runs (``<variant>@native`` for the native vector env's)."""
    return os.path.join(out, task, f"{variant}@native" if native else variant)


def run_one(job: tuple[str, str, int, int, str, bool]) -> str:
    """Train one variant on one task with one seed; save its episodes. Returns the file."""
    task, variant, seed, steps, out, native = job
    path = os.path.join(variant_folder(out, task, variant, native), f"{seed}.npz")
    if os.path.exists(path):
        return path
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.monitor import Monitor

    import sb3_po2pe  # noqa: F401  (registers the tasks)
    from benchmarks.compare import zoo_settings
    from benchmarks.compare.training import IterationRecorder
    from sb3_po2pe import PO2PE
    from sb3_po2pe.common.env_util import make_vec_env

    th.set_num_threads(1)
    kwargs = settings(task, variant)
    monitor = None
    if native:
        entry = zoo_settings.on_native_envs({"n_episodes": kwargs.get("n_episodes", 100)}, task)
        model = PO2PE("LinearPolicy", make_vec_env(task, n_envs=int(entry.get("n_envs", 1)), seed=seed), seed=seed, **kwargs)
    else:
        monitor = Monitor(gym.make(task))
        model = PO2PE("LinearPolicy", monitor, seed=seed, **kwargs)
    recorder = IterationRecorder()
    start = time.perf_counter()
    model.learn(steps, callback=recorder)
    wall = time.perf_counter() - start
    if monitor is None:
        episodes = recorder.batch_episodes()
        returns, lengths = episodes["return"].to_numpy(), episodes["length"].to_numpy()
        timesteps = episodes["timesteps"].to_numpy()
    else:
        returns, lengths = np.array(monitor.get_episode_rewards()), np.array(monitor.get_episode_lengths())
        timesteps = np.cumsum(lengths)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path + ".tmp.npz", returns=returns, lengths=lengths, timesteps=timesteps, wall=wall, steps=model.num_timesteps)
    os.replace(path + ".tmp.npz", path)
    return path


def interval(values: np.ndarray) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean across seeds (:mod:`benchmarks.compare.statistics`)."""
    low, high = statistics.bootstrap_mean_interval(values)
    return float(low), float(high)


def seed_metrics(path: str, budget: int, thresholds: list[float]) -> dict[str, Any]:
    """The metrics of one run, cut at ``budget`` environment steps."""
    data = np.load(path)
    timesteps = data["timesteps"] if "timesteps" in data else np.cumsum(data["lengths"])
    keep = timesteps <= budget
    returns, timesteps = data["returns"][keep], timesteps[keep]
    rolling = statistics.rolling_mean(returns, WINDOW)
    return dict(
        steps_to=[statistics.steps_to_threshold(timesteps, rolling, threshold) for threshold in thresholds],
        final=float(rolling[-1]),
        seconds_per_million=float(data["wall"]) / float(data["steps"]) * 1e6,
    )


def report(
    task: str,
    variants: list[str],
    out: str,
    budget: int,
    thresholds: list[float],
    native: bool = False,
    seeds: list[int] | None = None,
) -> str:
    """
    A markdown table: one row per variant (mean [95 % interval] across its seeds; lists of seeds in increasing order).

    :param seeds: the seeds to include (a variant missing some says "k of n" in its seeds column); None: every run
        in the variant's folder
    """
    header = ["variant", "seeds"] + [f"steps to {t:g}" for t in thresholds]
    header += [f"return at {budget / 1e3:.0f}k [95 % CI]", "CI width", "s per 1M steps"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    asked_seeds = set(seeds) if seeds is not None else set()
    for variant in variants:
        folder = variant_folder(out, task, variant, native)
        names = os.listdir(folder) if os.path.isdir(folder) else []
        found = sorted(int(name[: -len(".npz")]) for name in names if re.fullmatch(r"\d+\.npz", name))  # not a .tmp
        chosen = found if seeds is None else [seed for seed in found if seed in asked_seeds]  # seed order
        asked = len(found) if seeds is None else len(asked_seeds)
        if not chosen:
            if seeds is not None:
                lines.append("| " + " | ".join([variant, f"0 of {asked}"] + ["–"] * (len(header) - 2)) + " |")
            continue
        metrics = [seed_metrics(os.path.join(folder, f"{seed}.npz"), budget, thresholds) for seed in chosen]
        cells = [variant, str(len(metrics)) if len(metrics) == asked else f"{len(metrics)} of {asked}"]
        for i in range(len(thresholds)):
            steps = np.array([m["steps_to"][i] for m in metrics])
            if np.isfinite(steps).all():
                low, high = interval(steps)
                cells.append(f"{steps.mean() / 1e3:.0f}k [{low / 1e3:.0f}, {high / 1e3:.0f}]")
            else:
                each = ", ".join(f"{s / 1e3:.0f}k" if np.isfinite(s) else "–" for s in steps)
                cells.append(f"{np.isfinite(steps).sum()}/{len(steps)} seeds ({each})")
        finals = np.array([m["final"] for m in metrics])
        low, high = interval(finals)
        cells += [f"{finals.mean():.0f} [{low:.0f}, {high:.0f}]", f"{high - low:.0f}"]
        cells.append(f"{np.median([m['seconds_per_million'] for m in metrics]):.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def peers_table(out: str) -> str:
    """The headline table of a ``benchmarks.compare`` study folder: per task, one row per algorithm."""
    from pathlib import Path

    from benchmarks.compare import report as compare_report
    from benchmarks.compare import studies

    data = compare_report.load(Path(out))
    final = compare_report.final_returns(data)
    per_run = compare_report.run_steps_to_threshold(data)
    wall = compare_report.wall_table(Path(out)).set_index(["algorithm", "task"])["seconds_per_million_steps"]
    lines = []
    for task, task_final in final.groupby("task", sort=False):
        thresholds = studies.THRESHOLDS.get(str(task), ())
        header = ["algorithm", "seeds"] + [f"steps to {t:g}" for t in thresholds]
        header += ["final return [95 % CI]", "CI width", "s per 1M steps"]
        seeds = ", ".join(str(seed) for seed in sorted(task_final["seed"].unique()))
        lines += [f"**{task}**, {data.equal_timesteps or 0:,} steps a run, seeds {seeds} (lists in this order)", ""]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        for algorithm, group in task_final.groupby("algorithm", sort=False):
            cells = [compare_report._algo(str(algorithm)), str(len(group))]
            for threshold in thresholds:
                rows = per_run[(per_run["algorithm"] == algorithm) & (per_run["task"] == task)].sort_values("seed")
                steps = rows[rows["threshold"] == threshold]["steps"].to_numpy(dtype=float)
                if len(steps) and np.isfinite(steps).all():
                    low, high = interval(steps)
                    cells.append(f"{steps.mean() / 1e3:.0f}k [{low / 1e3:.0f}, {high / 1e3:.0f}]")
                else:
                    each = ", ".join(f"{v / 1e3:.0f}k" if np.isfinite(v) else "–" for v in steps)
                    cells.append(f"{np.isfinite(steps).sum()}/{len(steps)} seeds ({each})")
            values = group["final_return"].to_numpy()
            low, high = interval(values)
            digits = 0 if abs(values.mean()) >= 100 else 1
            cells += [f"{values.mean():.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]", f"{high - low:.{digits}f}"]
            cells.append(f"{wall.get((algorithm, task), float('nan')):.0f}")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


#: the algorithms of the one-glance table, in its column order; the target compares the first with the next two
GLANCE_ALGORITHMS = ("po2pe_fast", "trpo_modern", "ppo", "ars", "po2pe")


def target_verdict(final: Any, per_run: Any, task: str, threshold: float) -> str:
    """
    Issue 16's target on one task: ``po2pe_fast`` reaches ``threshold`` (the task's highest) on every seed, no later
    (mean steps over seeds) than modern TRPO and PPO, and its final return's interval overlaps or beats theirs (its
    upper end at least their lower end). A peer that misses the threshold on some seed counts as later.

    :param final: one row per run (``algorithm``, ``task``, ``seed``, ``final_return``)
    :param per_run: per run and threshold (``algorithm``, ``task``, ``seed``, ``threshold``, ``steps``; NaN: not reached)
    :return: ``met``, ``met so far (<peer> not run)``, ``not met (...)`` or ``not measured``
    """

    def runs(algorithm: str) -> tuple[np.ndarray, np.ndarray]:
        finals = final[(final["algorithm"] == algorithm) & (final["task"] == task)]["final_return"].to_numpy(dtype=float)
        rows = per_run[(per_run["algorithm"] == algorithm) & (per_run["task"] == task) & (per_run["threshold"] == threshold)]
        return finals, rows["steps"].to_numpy(dtype=float)

    fast_finals, fast_steps = runs("po2pe_fast")
    if not len(fast_finals):
        return "not measured"
    if not np.isfinite(fast_steps).all():
        return f"not met ({threshold:g} on {int(np.isfinite(fast_steps).sum())}/{len(fast_steps)} seeds)"
    fast_high = interval(fast_finals)[1] if len(fast_finals) > 1 else fast_finals[0]
    missing, behind = [], []
    for peer, label in (("trpo_modern", "TRPO"), ("ppo", "PPO")):
        finals, steps = runs(peer)
        if not len(finals):
            missing.append(label)
            continue
        peer_steps = steps.mean() if len(steps) and np.isfinite(steps).all() else math.inf
        peer_low = interval(finals)[0] if len(finals) > 1 else finals[0]
        if fast_steps.mean() > peer_steps:
            behind.append(f"{label} sooner: {peer_steps / 1e3:.0f}k against {fast_steps.mean() / 1e3:.0f}k")
        elif fast_high < peer_low:
            behind.append(f"{label} higher at the end")
    if behind:
        return "not met (" + "; ".join(behind) + ")"
    return f"met so far ({', '.join(missing)} not run)" if missing else "met"


def peers_glance(out: str) -> str:
    """
    The one-glance table of a ``peers`` study folder: per task, each algorithm's final return (mean [95 % interval],
    seeds) and issue 16's target (:func:`target_verdict`) at the task's highest threshold.
    """
    from pathlib import Path

    from benchmarks.compare import report as compare_report
    from benchmarks.compare import studies

    data = compare_report.load(Path(out))
    final = compare_report.final_returns(data)
    per_run = compare_report.run_steps_to_threshold(data)
    with open(os.path.join(ZOO_DIR, "po2pe_fast.yml")) as file:
        fast_entries = set(yaml.safe_load(file))
    header = ["task", *(compare_report._algo(a) for a in GLANCE_ALGORITHMS), "po2pe_fast's target (highest threshold)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for task in studies.RLLAB_TASKS:
        cells = [task]
        for algorithm in GLANCE_ALGORITHMS:
            values = final[(final["algorithm"] == algorithm) & (final["task"] == task)]["final_return"].to_numpy(dtype=float)
            if not len(values):
                cells.append("–")
                continue
            digits = 0 if abs(values.mean()) >= 100 else 1
            low, high = interval(values) if len(values) > 1 else (values[0], values[0])
            cells.append(f"{values.mean():.{digits}f} [{low:.{digits}f}, {high:.{digits}f}] ({len(values)})")
        thresholds = studies.THRESHOLDS.get(task, ())
        verdict = target_verdict(final, per_run, task, thresholds[-1]) if thresholds else "–"
        if task not in fast_entries:
            verdict += " (no po2pe_fast entry)"
        cells.append(f"{thresholds[-1]:g}: {verdict}" if thresholds else verdict)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["run", "report", "list", "peers"])
    parser.add_argument("--task", default="RllabCartPole-v0")
    parser.add_argument("--variants", nargs="+", default=["reference"])
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="run: default 0 1 2 3 4; report: default every run there"
    )
    parser.add_argument("--steps", type=int, default=500_000, help="environment steps a run (and the report's budget)")
    parser.add_argument("--thresholds", type=float, nargs="*", default=None, help="default: 2500 4500 on the Cartpole")
    parser.add_argument("--procs", type=int, default=1, help="runs in parallel")
    parser.add_argument("--out", default=os.path.join("runs", "beyond_the_thesis"))
    parser.add_argument("--native", action="store_true", help="on the task's native vector env (as benchmarks.compare)")
    args = parser.parse_args()
    if args.command == "peers":
        print(peers_glance(args.out) + "\n\n" + peers_table(args.out))
        return
    if args.command == "list":
        for name, (what, _) in VARIANTS.items():
            print(f"{name:18s} {what}")
        return
    for variant in args.variants:
        check_settings(args.task, variant)  # bad names and refused settings fail before any run
    if args.command == "run":
        seeds = args.seeds if args.seeds is not None else [0, 1, 2, 3, 4]
        jobs = [(args.task, v, s, args.steps, args.out, args.native) for v in args.variants for s in seeds]
        with multiprocessing.get_context("spawn").Pool(args.procs, maxtasksperchild=1) as pool:
            for path in pool.imap_unordered(run_one, jobs):
                print(path, flush=True)
    thresholds = args.thresholds if args.thresholds is not None else ([2500, 4500] if "CartPole" in args.task else [])
    print(report(args.task, args.variants, args.out, args.steps, thresholds, args.native, args.seeds))


if __name__ == "__main__":
    main()
