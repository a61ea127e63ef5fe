"""
Throughput of the package's environments and of PO²PE's ``learn()``, each against a baseline measured in the same
process (rounds alternate the measurements, so that the noise of a shared machine hits all of them alike; ratios
are medians over rounds). Sections (``--sections``, all by default):

- ``vector``: ``RllabCartPole-v0`` with random actions: the native vector env (``gym.make_vec(..., num_envs=100)``,
  and SB3's view of it, ``sb3_po2pe.make_vec_env``) against the single env (``gym.make``) and SB3's ``DummyVecEnv``
  of 100 single envs;
- ``vector_learn``: ``PO2PE.learn()`` (Table B.1 settings, ``n_envs = n_episodes = 100``) on the native vector env
  against a bare numpy loop of the same linear Gaussian policy on the same vector env, from the initial (zero)
  policy and from a balancing one (the LQR gains);
- ``zoo``: ``learn()`` on the RL Zoo's training environment (n_envs = 1), as the zoo makes it and as
  ``sb3_po2pe.zoo`` makes it, against ``learn()`` on ``gym.make``;
- ``mountain_car``: ``RllabMountainCar-v0`` on Box2D against the pure-Python contact solver it replaced, loaded from
  git (``--mountain-car-before``, a commit that still has it) into a temporary module;
- ``subproc``: ``SubprocVecEnv`` of 2 against ``DummyVecEnv`` of 2 on ``Swimmer-v5`` (and ``RllabSwimmer-v5``);
- ``mujoco``: ``learn()`` against a bare loop and SB3's collection loop on the MuJoCo tasks (``--tasks``), and one
  offline optimisation on a memory of n = 100 episodes of H = 500 steps;
- ``mujoco_vector``: the native vector envs of the rllab MuJoCo tasks (``--vector-tasks``) with 20 and 100
  sub-environments, on 1 and 2 threads, against ``gym.make``: stepping with random actions, and PO²PE's ``learn()``
  (the zoo entries of Tables B.2-B.6, ``--iterations`` batches from the zero policy);
- ``fixed_rollout``: ``learn()`` of the fixed-rollout peers of ``benchmarks.compare`` (``trpo_modern``, ``ppo``) on
  one ``gym.make`` env against the native vector env with the rollout cut into fragments (``--vector-tasks``,
  ``--fixed-rollout-steps``);
- ``ars``: ``learn()`` of sb3-contrib's ARS (candidates one after the other, one ``gym.make`` env) against
  ``VectorARS`` (candidates side by side on the native vector env), as ``benchmarks.compare`` runs them
  (``--vector-tasks``, ``--fixed-rollout-steps``);
- ``offline``: the offline optimisation at the Humanoid size (``benchmarks/offline_step.py``, when present).

Usage::

    python benchmarks/throughput.py                                   # everything (about 10 minutes)
    python benchmarks/throughput.py --sections vector vector_learn mountain_car --rounds 3
    python benchmarks/throughput.py --sections mujoco --tasks Swimmer-v5 --rounds 5
    python benchmarks/throughput.py --sections mujoco_vector --rounds 3
    python benchmarks/throughput.py --sections fixed_rollout --rounds 2 --fixed-rollout-steps 50000
    python benchmarks/throughput.py --sections ars --rounds 2 --fixed-rollout-steps 20000
"""

import argparse
import contextlib
import functools
import importlib.util
import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import sb3_po2pe  # noqa: F401  (registers the tasks)
from sb3_po2pe import PO2PE, make_vec_env
from sb3_po2pe.common.memory import Batch, BatchMemory
from sb3_po2pe.po2pe.offline_optimisation import RenyiBoundObjective, optimise_offline

HORIZON = 500
REPO_ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir)
CARTPOLE = "RllabCartPole-v0"
#: LQR gains of the cart-pole (force = K . obs, see tests/test_envs.py), in the registered env's [-1, 1] units
BALANCING_WEIGHTS = np.array([2.2824947, 4.26530476, -40.5067923, -9.41484067]) / 10.0
#: the last commit with the pure-Python mountain-car solver
MOUNTAIN_CAR_BEFORE = "11c6230"


def make_env(task: str) -> gym.Env:
    return gym.make(task, max_episode_steps=HORIZON)


def bare_loop(task: str, n_steps: int, seed: int) -> float:
    """Steps per second of a numpy linear-Gaussian policy stepping the raw Gymnasium env."""
    env = make_env(task)
    rng = np.random.default_rng(seed)
    assert isinstance(env.observation_space, spaces.Box) and isinstance(env.action_space, spaces.Box)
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
    assert model.env is not None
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
    assert isinstance(env.observation_space, spaces.Box) and isinstance(env.action_space, spaces.Box)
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


def median_ratio(numerators: list[float], denominators: list[float]) -> float:
    return statistics.median(a / b for a, b in zip(numerators, denominators, strict=True))


def timed_rounds(measurements: dict[str, Callable[..., Any]], rounds: int) -> dict[str, list[Any]]:
    """Run every measurement once per round (round r gets ``seed=r``), alternating them; return their results."""
    results: dict[str, list[Any]] = {name: [] for name in measurements}
    for r in range(rounds):
        for name, measure in measurements.items():
            results[name].append(measure(seed=r))
    return results


# -------------------------------------------------------------------------------------- native vector env
def stepping_rate(env: Any, n_steps: int, seed: int, sb3: bool = False) -> float:
    """Environment steps per second of ``env`` (single, Gymnasium vector or SB3 VecEnv) with uniform random actions."""
    n_envs = getattr(env, "num_envs", 1)
    shape = (n_envs, 1) if n_envs > 1 or sb3 else (1,)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_steps, *shape)).astype(np.float32)
    if sb3:
        env.seed(seed)
        env.reset()
    else:
        env.reset(seed=seed)
    start = time.perf_counter()
    if sb3:
        for action in actions:
            env.step(action)
    elif n_envs > 1:
        for action in actions:
            env.step(action)
    else:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
    return n_envs * n_steps / (time.perf_counter() - start)


def vector_section(rounds: int, n_envs: int = 100) -> None:
    single = gym.make(CARTPOLE)
    native = gym.make_vec(CARTPOLE, num_envs=n_envs, vectorization_mode="vector_entry_point")
    native_sb3 = make_vec_env(CARTPOLE, n_envs)
    dummy = make_vec_env(CARTPOLE, n_envs, vec_env_cls=DummyVecEnv)
    steps = 2000
    results = timed_rounds(
        {
            "single": lambda seed: stepping_rate(single, steps * 50, seed),
            "native": lambda seed: stepping_rate(native, steps, seed),
            "native_sb3": lambda seed: stepping_rate(native_sb3, steps, seed, sb3=True),
            "dummy": lambda seed: stepping_rate(dummy, steps // 10, seed, sb3=True),
        },
        rounds,
    )
    print(f"\n### {CARTPOLE}, random actions, {n_envs} environments\n")
    print("| stepping | env steps/s | / single env |\n|---|---|---|")
    rows = [
        ("`gym.make` (single env, one episode after the other)", "single"),
        (f"`gym.make_vec(..., num_envs={n_envs})` (native vector env)", "native"),
        (f"`sb3_po2pe.make_vec_env(..., {n_envs})` (`NativeVecEnv` over it)", "native_sb3"),
        (f"SB3 `DummyVecEnv` of {n_envs} single envs (with `Monitor`)", "dummy"),
    ]
    for label, key in rows:
        print(f"| {label} | {statistics.median(results[key]):,.0f} | {median_ratio(results[key], results['single']):.1f} |")


def bare_vector_loop(weights: np.ndarray, n_envs: int, n_steps: int, seed: int, log_std: float = -1.0) -> tuple[float, None]:
    """Env steps per second of a numpy linear Gaussian policy on the native vector env (auto-reset in the step)."""
    env = gym.make_vec(CARTPOLE, num_envs=n_envs, vectorization_mode="vector_entry_point", autoreset_mode="SameStep")
    rng = np.random.default_rng(seed)
    weight = np.asarray(weights, dtype=np.float64).reshape(4, 1)
    std = float(np.exp(log_std))
    obs, _ = env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(n_steps):
        actions = obs @ weight + std * rng.standard_normal((n_envs, 1))
        obs, *_ = env.step(np.clip(actions, -1.0, 1.0))
    return n_envs * n_steps / (time.perf_counter() - start), None


def vector_po2pe_learn(weights: np.ndarray, n_envs: int, n_batches: int, seed: int) -> tuple[float, float]:
    """Env steps per second of ``learn()`` (Table B.1 settings) on ``make_vec_env``; and the mean episode length."""
    env = make_vec_env(CARTPOLE, n_envs, seed=seed)
    model = PO2PE("LinearPolicy", env, n_episodes=100, delta=0.75, seed=seed, policy_kwargs=dict(log_std_init=-1.0))
    model._set_behavioural_parameters(np.asarray(weights, dtype=np.float64))
    lengths = []
    start = time.perf_counter()
    for _ in range(n_batches):
        model.learn(1, reset_num_timesteps=False)
        assert model._last_batch is not None
        lengths.append(float(model._last_batch.lengths.mean()))
    return model.num_timesteps / (time.perf_counter() - start), float(np.mean(lengths))


def vector_learn_section(rounds: int, n_envs: int = 100) -> None:
    print(f"\n### PO2PE `learn()` on the native vector env ({CARTPOLE}, n_envs = n_episodes = {n_envs}, Table B.1)\n")
    print("| policy | bare vector loop (env steps/s) | `learn()` (env steps/s) | `learn()` / bare | mean episode length |")
    print("|---|---|---|---|---|")
    cases = (("initial (zero weights)", np.zeros(4), 5), ("balancing (LQR weights)", BALANCING_WEIGHTS, 2))
    for label, weights, batches in cases:
        rates = timed_rounds(
            {
                "bare": functools.partial(bare_vector_loop, weights, n_envs, 1000),
                "learn": functools.partial(vector_po2pe_learn, weights, n_envs, batches),
            },
            rounds,
        )
        bare = [rate for rate, _ in rates["bare"]]
        learned = [rate for rate, _ in rates["learn"]]
        length = statistics.median(length for _, length in rates["learn"])
        print(
            f"| {label} | {statistics.median(bare):,.0f} | {statistics.median(learned):,.0f} | "
            f"{median_ratio(learned, bare):.2f} | {length:.0f} |"
        )


# ------------------------------------------------------------------------------------------- mountain car
def load_old_mountain_car(revision: str) -> ModuleType | None:
    """The pure-Python solver's ``mountain_car`` module at ``revision`` (with its constants), or None without git."""
    files = {}
    for name in ("mountain_car", "_box2d_constants"):
        try:
            files[name] = subprocess.run(
                ["git", "-C", REPO_ROOT, "show", f"{revision}:sb3_po2pe/envs/{name}.py"],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
        except (OSError, subprocess.CalledProcessError):
            return None
    folder = tempfile.mkdtemp(prefix="mountain_car_before_")
    with open(os.path.join(folder, "old_box2d_constants.py"), "w") as file_handler:
        file_handler.write(files["_box2d_constants"])
    source = files["mountain_car"].replace(
        "from sb3_po2pe.envs import _box2d_constants as b2c", "import old_box2d_constants as b2c"
    )
    with open(os.path.join(folder, "old_mountain_car.py"), "w") as file_handler:
        file_handler.write(source)
    sys.path.insert(0, folder)
    spec = importlib.util.spec_from_file_location("old_mountain_car", os.path.join(folder, "old_mountain_car.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def mountain_car_rate(
    env: gym.Env, policy: Callable[[np.ndarray, np.random.Generator], np.ndarray], n_steps: int, seed: int
) -> float:
    """Steps per second of ``env`` under ``policy`` (policy time excluded), episodes of at most 500 steps."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    elapsed, episode_steps = 0.0, 0
    for _ in range(n_steps):
        action = policy(obs, rng)
        start = time.perf_counter()
        obs, _, terminated, _, _ = env.step(action)
        episode_steps += 1
        if terminated or episode_steps == HORIZON:
            obs, _ = env.reset()
            episode_steps = 0
        elapsed += time.perf_counter() - start
    return n_steps / elapsed


def mountain_car_section(rounds: int, revision: str) -> None:
    from sb3_po2pe.envs.mountain_car import RllabMountainCarEnv

    old = load_old_mountain_car(revision)
    print(f"\n### RllabMountainCar-v0: Box2D against the pure-Python solver of {revision} (`env.step`, policy excluded)\n")
    if old is None:
        print(f"(git or revision {revision} unavailable: the solver could not be loaded; see benchmarks/RESULTS.md)")
        return
    policies: dict[str, Callable[[np.ndarray, np.random.Generator], np.ndarray]] = {
        "zero (resting car)": lambda obs, rng: np.zeros(1, dtype=np.float32),
        "Gaussian, std 0.37 (PO2PE's first batches)": lambda obs, rng: np.clip(0.37 * rng.standard_normal(1), -1, 1),
        "bang-bang (a solving policy)": lambda obs, rng: np.array([1.0 if obs[1] >= 0 else -1.0], dtype=np.float32),
    }
    print("| policy | before (steps/s) | Box2D (steps/s) | Box2D / before |\n|---|---|---|---|")
    for label, policy in policies.items():
        results = timed_rounds(
            {
                "before": functools.partial(mountain_car_rate, old.RllabMountainCarEnv(), policy, 1500),
                "box2d": functools.partial(mountain_car_rate, RllabMountainCarEnv(), policy, 15000),
            },
            rounds,
        )
        before, after = statistics.median(results["before"]), statistics.median(results["box2d"])
        print(f"| {label} | {before:,.0f} | {after:,.0f} | {median_ratio(results['box2d'], results['before']):.1f} |")


# -------------------------------------------------------------------------------------------------- zoo
def zoo_env(install: bool, folder: str) -> Any:
    """The training env the RL Zoo's ExperimentManager makes for PO2PE on the cart-pole (n_envs = 1)."""
    import argparse as _argparse

    import rl_zoo3.exp_manager
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    from sb3_po2pe.zoo import env_creation, register

    register()
    if not install:  # the zoo as it is: SB3's make_vec_env, DummyVecEnv
        rl_zoo3.exp_manager.make_vec_env = sb3_make_vec_env
    manager = rl_zoo3.exp_manager.ExperimentManager(
        _argparse.Namespace(), "po2pe", CARTPOLE, folder, seed=0, verbose=0, eval_freq=-1
    )
    env = manager.create_envs(1)
    env_creation.install()
    return env


def po2pe_learn_rate(env: Any, n_batches: int, seed: int) -> tuple[float, None]:
    """Env steps per second of ``learn()`` from the balancing weights (20 episodes a batch)."""
    model = PO2PE("LinearPolicy", env, n_episodes=20, delta=0.75, seed=seed, policy_kwargs=dict(log_std_init=-1.0))
    model._set_behavioural_parameters(BALANCING_WEIGHTS)
    start = time.perf_counter()
    for _ in range(n_batches):
        model.learn(1, reset_num_timesteps=False)
    return model.num_timesteps / (time.perf_counter() - start), None


def zoo_section(rounds: int) -> None:
    folder = tempfile.mkdtemp(prefix="zoo_env_")
    results = timed_rounds(
        {
            "learn": lambda seed: po2pe_learn_rate(gym.make(CARTPOLE), 2, seed),
            "zoo_before": lambda seed: po2pe_learn_rate(zoo_env(False, folder), 2, seed),
            "zoo_now": lambda seed: po2pe_learn_rate(zoo_env(True, folder), 2, seed),
        },
        rounds,
    )
    rates = {name: [rate for rate, _ in values] for name, values in results.items()}
    print(f"\n### The RL Zoo's training env ({CARTPOLE}, n_envs = 1, balancing policy, 20 episodes a batch)\n")
    print("| env | `learn()` (env steps/s) | / `learn()` on `gym.make` |\n|---|---|---|")
    rows = [
        ("`PO2PE(..., gym.make(id))` (ShallowInfoDummyVecEnv + Monitor)", "learn"),
        ("the zoo's own (`DummyVecEnv` + `Monitor`)", "zoo_before"),
        ("the zoo's through `sb3_po2pe.zoo` (`ShallowInfoDummyVecEnv` + `Monitor`)", "zoo_now"),
    ]
    for label, key in rows:
        print(f"| {label} | {statistics.median(rates[key]):,.0f} | {median_ratio(rates[key], rates['learn']):.2f} |")


# --------------------------------------------------------------------------------------------- subprocess
def vec_env_rate(task: str, vec_env_cls: type, n_steps: int, seed: int) -> float:
    env = make_vec_env(task, 2, seed=seed, vec_env_cls=vec_env_cls, env_kwargs={"max_episode_steps": HORIZON})
    assert env.action_space.shape is not None
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_steps, 2, *env.action_space.shape))
    env.reset()
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    rate = 2 * n_steps / (time.perf_counter() - start)
    env.close()
    return rate


def subproc_section(rounds: int) -> None:
    print("\n### SubprocVecEnv(2) against DummyVecEnv(2), random actions (process start-up excluded)\n")
    print("| task | DummyVecEnv (env steps/s) | SubprocVecEnv (env steps/s) | Subproc / Dummy |\n|---|---|---|---|")
    for task in ("Swimmer-v5", "RllabSwimmer-v5"):
        results = timed_rounds(
            {
                "dummy": functools.partial(vec_env_rate, task, DummyVecEnv, 1500),
                "subproc": functools.partial(vec_env_rate, task, SubprocVecEnv, 1500),
            },
            rounds,
        )
        dummy, subproc = statistics.median(results["dummy"]), statistics.median(results["subproc"])
        print(f"| {task} | {dummy:,.0f} | {subproc:,.0f} | {median_ratio(results['subproc'], results['dummy']):.2f} |")


# ------------------------------------------------------------------------------------------------ MuJoCo
def mujoco_section(tasks: list[str], episodes: int, batches: int, rounds: int) -> None:
    print(f"\n### `learn()` against a bare loop on MuJoCo (horizon {HORIZON}, {episodes} episodes per batch)\n")
    columns = ["task", "bare loop (steps/s)", "SB3 collection / bare", "PO2PE learn() / bare", "PO2PE collecting"]
    print("| " + " | ".join([*columns, "PO2PE optimising"]) + " |")
    print("|" + "---|" * 6)
    for task in tasks:
        bare, sb3, po2pe, collect, optimise = [], [], [], [], []
        for r in range(rounds):
            n_steps = episodes * HORIZON
            bare.append(bare_loop(task, n_steps, seed=r))
            sb3.append(sb3_collection(task, n_steps, seed=r))
            sps, f_collect, f_opt = po2pe_learn(task, episodes, batches, seed=r)
            po2pe.append(sps)
            collect.append(f_collect)
            optimise.append(f_opt)
        print(
            f"| {task} | {statistics.median(bare):,.0f} | {median_ratio(sb3, bare):.2f} | {median_ratio(po2pe, bare):.2f} | "
            f"{statistics.median(collect):.0%} | {statistics.median(optimise):.0%} |"
        )
    for task in tasks[:1]:
        seconds = offline_optimisation_time(task)
        print(f"\nOne offline optimisation on {task}, n = 100 episodes, H = {HORIZON}: {seconds:.3f} s (median of 3)")


# ------------------------------------------------------------------------------------ native MuJoCo vector envs
RLLAB_MUJOCO = ("RllabInvertedDoublePendulum-v5", "RllabSwimmer-v5", "RllabHopper-v5", "RllabHalfCheetah-v5")


def mujoco_stepping_rate(task: str, n_envs: int, threads: int, n_steps: int, seed: int) -> float:
    """Env steps per second with uniform random actions: ``gym.make`` (``n_envs == 0``) or the native vector env."""
    env: Any
    if n_envs == 0:
        env = gym.make(task)
    else:
        env = gym.make_vec(task, n_envs, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", threads=threads)
    shape = tuple(env.action_space.shape)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_steps, *shape)).astype(np.float32)
    env.reset(seed=seed)
    start = time.perf_counter()
    if n_envs == 0:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
    else:
        for action in actions:
            env.step(action)
    seconds = time.perf_counter() - start
    env.close()
    return max(n_envs, 1) * n_steps / seconds


def mujoco_po2pe_learn(task: str, n_envs: int, threads: int, iterations: int, seed: int) -> tuple[float, float]:
    """
    ``learn()`` with the task's zoo entry (Tables B.2-B.6) from the zero policy for ``iterations`` batches, on
    ``gym.make`` (``n_envs == 0``) or on ``make_vec_env(task, n_envs)``: the steps the batches hold per second of
    wall time, and the steps consumed per step held (the episodes begun after a batch's last are discarded).
    """
    sys.path.insert(0, REPO_ROOT)
    from benchmarks.compare import zoo_settings

    policy, kwargs, _ = zoo_settings.thesis_settings(task)
    if n_envs == 0:
        env: Any = gym.make(task)
    else:
        env = make_vec_env(task, n_envs, seed=seed, env_kwargs={"threads": threads})
    model = PO2PE(policy, env, seed=seed, **kwargs)
    held = 0
    start = time.perf_counter()
    for _ in range(iterations):
        with warnings.catch_warnings():  # one batch at a time, on purpose
            warnings.filterwarnings("ignore", message="total_timesteps", category=UserWarning)
            model.learn(1, reset_num_timesteps=False)
        assert model.last_batch is not None
        held += int(model.last_batch.lengths.sum())
    seconds = time.perf_counter() - start
    env.close()
    return held / seconds, model.num_timesteps / held


def mujoco_vector_section(tasks: list[str], rounds: int, iterations: int) -> None:
    """Stepping and ``learn()`` on the native MuJoCo vector envs against ``gym.make``, 20 and 100 envs, 1 and 2 threads."""
    configs = [(20, 1), (100, 1), (20, 2), (100, 2)]
    print("\n### Native MuJoCo vector envs: stepping with random actions (env steps/s, ratio to `gym.make`)\n")
    print("| task | `gym.make` | " + " | ".join(f"N = {n}, {t} thread{'s' * (t > 1)}" for n, t in configs) + " |")
    print("|---|---|" + "---|" * len(configs))
    for task in tasks:
        steps = 200 if task == "RllabSwimmer-v5" else 1000
        measurements: dict[str, Callable[..., Any]] = {
            "single": functools.partial(mujoco_stepping_rate, task, 0, 1, steps * 20)
        }
        for n, t in configs:
            measurements[f"{n}/{t}"] = functools.partial(mujoco_stepping_rate, task, n, t, max(steps * 20 // n, 20))
        results = timed_rounds(measurements, rounds)
        cells = [f"{statistics.median(results['single']):,.0f}"]
        for n, t in configs:
            key = f"{n}/{t}"
            cells.append(f"{statistics.median(results[key]):,.0f} ({median_ratio(results[key], results['single']):.1f}x)")
        print(f"| {task} | " + " | ".join(cells) + " |", flush=True)
    print(
        f"\n### PO2PE `learn()` on the native MuJoCo vector envs ({iterations} iterations from the zero policy, the zoo "
        "entries of Tables B.2-B.6): steps held in the batches per second (ratio to `learn()` on `gym.make`), and "
        "steps consumed per step held\n"
    )
    print("| task | `gym.make` | " + " | ".join(f"N = {n}, {t} thread{'s' * (t > 1)}" for n, t in configs) + " |")
    print("|---|---|" + "---|" * len(configs))
    for task in tasks:
        measurements = {"single": functools.partial(mujoco_po2pe_learn, task, 0, 1, iterations)}  # type: ignore[dict-item]
        for n, t in configs:
            measurements[f"{n}/{t}"] = functools.partial(mujoco_po2pe_learn, task, n, t, iterations)
        results = timed_rounds(measurements, rounds)
        rates = {key: [rate for rate, _ in values] for key, values in results.items()}
        cells = [f"{statistics.median(rates['single']):,.0f}"]
        for n, t in configs:
            key = f"{n}/{t}"
            waste = statistics.median(spent for _, spent in results[key])
            cells.append(
                f"{statistics.median(rates[key]):,.0f} ({median_ratio(rates[key], rates['single']):.1f}x; {waste:.2f})"
            )
        print(f"| {task} | " + " | ".join(cells) + " |", flush=True)


# ------------------------------------------------------------------- fixed-rollout peers on the native envs
def fixed_rollout_learn(algo: str, task: str, native: bool, n_timesteps: int, seed: int) -> float:
    """
    Seconds of ``learn(n_timesteps)`` of a peer (``trpo_modern``, ``ppo``) with its zoo entry as ``benchmarks.compare``
    builds it: on one ``gym.make`` env (the entry itself) or on the native vector env with the rollout cut into
    fragments (:func:`benchmarks.compare.zoo_settings.on_native_envs`), through the zoo's own experiment manager.
    """
    sys.path.insert(0, REPO_ROOT)

    from benchmarks.compare import algorithms, zoo_settings

    algorithm = algorithms.get(algo)
    entry = zoo_settings.read_entry(algorithm.zoo_algo, task, algorithms.conf_path(algo, algorithm.conf_name))
    if native:
        entry = zoo_settings.on_native_envs(entry, task)
    return zoo_learn(algorithm.zoo_algo, task, entry, n_timesteps, seed)


def zoo_learn(zoo_algo: str, task: str, entry: dict[str, Any], n_timesteps: int, seed: int) -> float:
    """Seconds of ``learn(n_timesteps)`` of the zoo algorithm ``zoo_algo`` with ``entry``, through the zoo's own manager."""
    sys.path.insert(0, REPO_ROOT)
    import yaml

    from benchmarks.compare import algorithms, zoo_settings

    algorithms.register_with_zoo(zoo_algo)
    entry = {**entry, "n_timesteps": n_timesteps}
    with tempfile.TemporaryDirectory() as folder:
        conf = os.path.join(folder, "conf.yml")
        with open(conf, "w") as file_handler:
            yaml.safe_dump({task: entry}, file_handler)
        with contextlib.redirect_stdout(io.StringIO()):
            manager = zoo_settings.experiment_manager(
                zoo_algo, task, conf, log_folder=folder, seed=seed, n_timesteps=n_timesteps
            )
            setup = manager.setup_experiment()
            assert setup is not None
            model, _ = setup
            start = time.perf_counter()
            manager.learn(model)
            return time.perf_counter() - start


def fixed_rollout_section(tasks: list[str], rounds: int, n_timesteps: int) -> None:
    """``trpo_modern`` and ``ppo`` on one ``gym.make`` env against the native vector env (zoo_settings.on_native_envs)."""
    print(
        f"\n### The fixed-rollout peers on the native vector envs ({n_timesteps:,} steps of `learn()` through the zoo; "
        "seconds per 1M steps; ratio of `gym.make`'s to the native env's)\n"
    )
    print("| algorithm | task | sub-environments × steps | `gym.make` | native | speed-up |")
    print("|---|---|---|---|---|---|")
    sys.path.insert(0, REPO_ROOT)
    from benchmarks.compare import algorithms, zoo_settings

    for algo in ("trpo_modern", "ppo"):
        for task in tasks:
            algorithm = algorithms.get(algo)
            entry = zoo_settings.read_entry(algorithm.zoo_algo, task, algorithms.conf_path(algo, algorithm.conf_name))
            native_entry = zoo_settings.on_native_envs(entry, task)
            layout = f"{native_entry.get('n_envs', 1)} × {native_entry['n_steps']}"
            results = timed_rounds(
                {
                    "single": functools.partial(fixed_rollout_learn, algo, task, False, n_timesteps),
                    "native": functools.partial(fixed_rollout_learn, algo, task, True, n_timesteps),
                },
                rounds,
            )
            single = statistics.median(results["single"]) / n_timesteps * 1e6
            native = statistics.median(results["native"]) / n_timesteps * 1e6
            ratio = median_ratio(results["single"], results["native"])
            print(f"| {algo} | {task} | {layout} | {single:,.0f} | {native:,.0f} | {ratio:.1f}x |", flush=True)


def ars_section(tasks: list[str], rounds: int, n_timesteps: int) -> None:
    """sb3-contrib's ARS on one ``gym.make`` env against VectorARS on the native vector env (``benchmarks.compare``'s)."""
    print(
        f"\n### ARS: sb3-contrib's one-after-the-other evaluation against VectorARS's side-by-side one ({n_timesteps:,} "
        "steps of `learn()` through the zoo; seconds per 1M steps)\n"
    )
    print("| task | candidates (sub-environments) | ARS, `gym.make` | VectorARS, native | speed-up |")
    print("|---|---|---|---|---|")
    sys.path.insert(0, REPO_ROOT)
    from benchmarks.compare import algorithms, zoo_settings

    algorithm = algorithms.get("ars")
    for task in tasks:
        entry = zoo_settings.read_entry("ars", task, algorithms.conf_path("ars", algorithm.conf_name))
        native_entry = zoo_settings.on_native_envs(entry, task)
        results = timed_rounds(
            {
                "ars": functools.partial(zoo_learn, "ars", task, entry, n_timesteps),
                "vector": functools.partial(zoo_learn, algorithm.zoo_algo, task, native_entry, n_timesteps),
            },
            rounds,
        )
        single = statistics.median(results["ars"]) / n_timesteps * 1e6
        vector = statistics.median(results["vector"]) / n_timesteps * 1e6
        ratio = median_ratio(results["ars"], results["vector"])
        print(f"| {task} | {native_entry.get('n_envs', 1)} | {single:,.0f} | {vector:,.0f} | {ratio:.1f}x |", flush=True)


# ------------------------------------------------------------------------------- offline step (Humanoid size)
def offline_section() -> None:
    """
    The offline optimisation at the Humanoid size (348-dim observations, 17 actions, n = 20, C = 5, 100k steps in the
    memory): time and peak RSS, before and after. The measurement lives in ``benchmarks/offline_step.py``; it is
    reported here when that module is there.
    """
    print("\n### Offline optimisation at the Humanoid size\n")
    if not os.path.exists(os.path.join(REPO_ROOT, "benchmarks", "offline_step.py")):
        print("(benchmarks/offline_step.py is not in this checkout: not measured)")
        return
    command = [sys.executable, os.path.join(REPO_ROOT, "benchmarks", "offline_step.py")]
    print(f"(measured by `{' '.join(command[1:])}`, in its own process for its peak RSS)\n", flush=True)
    subprocess.run(command, check=False)


SECTIONS = (
    "vector",
    "vector_learn",
    "zoo",
    "mountain_car",
    "subproc",
    "mujoco",
    "mujoco_vector",
    "fixed_rollout",
    "ars",
    "offline",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS)
    parser.add_argument(
        "--tasks", nargs="+", default=["Swimmer-v5", "Hopper-v5", "HalfCheetah-v5", "InvertedDoublePendulum-v5"]
    )
    parser.add_argument("--episodes", type=int, default=20, help="episodes per PO2PE batch (mujoco section)")
    parser.add_argument("--batches", type=int, default=3, help="PO2PE batches per round (mujoco section)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=5, help="PO2PE iterations per round (mujoco_vector section)")
    parser.add_argument("--vector-tasks", nargs="+", default=list(RLLAB_MUJOCO), help="tasks of the mujoco_vector section")
    parser.add_argument("--mountain-car-before", default=MOUNTAIN_CAR_BEFORE, help="git revision of the old solver")
    parser.add_argument(
        "--fixed-rollout-steps", type=int, default=50_000, help="steps of learn() per round (fixed_rollout section)"
    )
    args = parser.parse_args()
    th.set_num_threads(1)
    print(f"torch threads: {th.get_num_threads()}, {args.rounds} rounds, medians over rounds")
    if "vector" in args.sections:
        vector_section(args.rounds)
    if "vector_learn" in args.sections:
        vector_learn_section(args.rounds)
    if "zoo" in args.sections:
        zoo_section(args.rounds)
    if "mountain_car" in args.sections:
        mountain_car_section(args.rounds, args.mountain_car_before)
    if "subproc" in args.sections:
        subproc_section(args.rounds)
    if "mujoco" in args.sections:
        mujoco_section(args.tasks, args.episodes, args.batches, args.rounds)
    if "mujoco_vector" in args.sections:
        mujoco_vector_section(args.vector_tasks, args.rounds, args.iterations)
    if "fixed_rollout" in args.sections:
        fixed_rollout_section(args.vector_tasks, args.rounds, args.fixed_rollout_steps)
    if "ars" in args.sections:
        ars_section(args.vector_tasks, args.rounds, args.fixed_rollout_steps)
    if "offline" in args.sections:
        offline_section()


if __name__ == "__main__":
    main()
