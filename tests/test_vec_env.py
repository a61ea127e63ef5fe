"""
Tests of the native vectorised cart-pole (``sb3_po2pe.envs.cartpole_vector``), of ``sb3_po2pe.make_vec_env`` and its
``NativeVecEnv``, and of the zoo's environment creation through them.
"""

import argparse
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor, load_results
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import sb3_po2pe  # noqa: F401  (registers the tasks)
from sb3_po2pe import PO2PE, make_vec_env
from sb3_po2pe.common.env_util import NativeVecEnv, native_vector_entry_point
from sb3_po2pe.common.vec_env import ShallowInfoDummyVecEnv
from sb3_po2pe.envs.cartpole_vector import RllabCartPoleVectorEnv

CARTPOLE = "RllabCartPole-v0"
REPO_ROOT = Path(__file__).resolve().parents[1]
# LQR gains in normalised units (see tests/test_envs.py): with noise added, some poles fall, some last 500 steps
LQR_GAIN = np.array([2.2824947, 4.26530476, -40.5067923, -9.41484067]) / 10.0


def noisy_lqr(obs: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    return ((obs @ LQR_GAIN)[:, None] + noise * rng.uniform(-1.0, 1.0, size=(len(obs), 1))).astype(np.float32)


def assert_same_vector_step(native: tuple, reference: tuple) -> None:
    for got, expected in zip(native[:4], reference[:4], strict=True):
        np.testing.assert_array_equal(got, expected)
    native_info, reference_info = native[4], dict(reference[4])
    # importing rl_zoo3 (an earlier test may have) patches Gymnasium's TimeLimit to add info["TimeLimit.truncated"]
    # at the time limit, which the single env then reports: a flag of the zoo's patch, not of the task
    if "TimeLimit.truncated" in reference_info:
        mask = reference_info.pop("_TimeLimit.truncated")
        flags = reference_info.pop("TimeLimit.truncated")
        np.testing.assert_array_equal(flags[mask], (reference[3] & ~reference[2])[mask])
    assert set(native_info) == set(reference_info)
    if "final_obs" in reference_info:
        np.testing.assert_array_equal(native_info["_final_obs"], reference_info["_final_obs"])
        for i in np.flatnonzero(reference_info["_final_obs"]):
            np.testing.assert_array_equal(native_info["final_obs"][i], reference_info["final_obs"][i])


# ------------------------------------------------------------------------------------- the vector env itself
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("env_kwargs", [{}, {"reset_artifact": False, "normalized_actions": False}])
def test_vector_env_reproduces_the_single_env(mode, env_kwargs):
    # the single env in Gymnasium's SyncVectorEnv (seeds s + i, the same auto-reset mode): bit for bit, episode
    # boundaries (terminations and 500-step truncations) included
    n = 12
    native = gym.make_vec(CARTPOLE, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **env_kwargs)
    assert isinstance(native.unwrapped, RllabCartPoleVectorEnv)
    reference = gym.make_vec(
        CARTPOLE, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **env_kwargs
    )
    obs, _ = native.reset(seed=7)
    np.testing.assert_array_equal(obs, reference.reset(seed=7)[0])
    rng = np.random.default_rng(0)
    scale = 1.0 if env_kwargs.get("normalized_actions", True) else 10.0
    terminations = truncations = 0
    for t in range(1200):
        noise = 0.3 if t < 600 else 1.0  # more falls late, when the first truncations have happened
        actions = scale * noisy_lqr(obs, rng, noise)
        step = native.step(actions)
        assert_same_vector_step(step, reference.step(actions))
        obs = step[0]
        terminations += step[2].sum()
        truncations += step[3].sum()
    assert terminations > 20 and truncations >= 3  # the test saw both kinds of episode ends
    # and seeding again starts the same episodes again
    np.testing.assert_array_equal(native.reset(seed=7)[0], reference.reset(seed=7)[0])


def test_vector_env_registration_and_spaces():
    env = gym.make_vec(CARTPOLE, num_envs=5)  # the vector entry point is Gymnasium's default
    base = env.unwrapped
    assert isinstance(base, RllabCartPoleVectorEnv) and base.max_episode_steps == 500 and base.normalized_actions
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.observation_space.shape == (5, 4) and env.action_space.shape == (5, 1)
    assert env.single_action_space == gym.make(CARTPOLE).action_space
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.flags.c_contiguous and info == {}
    obs, rewards, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (5, 4) and rewards.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_


def test_vector_env_reset_options_and_seeds():
    env = RllabCartPoleVectorEnv(num_envs=3, autoreset_mode=AutoresetMode.DISABLED, normalized_actions=True)
    single = gym.make(CARTPOLE)
    seeded, _ = env.reset(seed=[4, None, 9])
    np.testing.assert_array_equal(seeded[0], single.reset(seed=4)[0])
    np.testing.assert_array_equal(seeded[2], single.reset(seed=9)[0])
    # init_state fixes the start (one row for all or one per sub-environment)
    obs, _ = env.reset(options={"init_state": [0.1, 0.0, 0.02, 0.0]})
    np.testing.assert_array_equal(obs, np.tile(np.float32([0.1, 0.0, 0.02, 0.0]), (3, 1)))
    # DISABLED: nothing restarts by itself; reset_mask restarts some sub-environments only
    for _ in range(30):
        obs, _, terminated, _, _ = env.step(np.zeros((3, 1), dtype=np.float32))
    assert terminated.all()  # the poles fell (zero force) and stay fallen
    mask = np.array([True, False, True])
    restarted, _ = env.reset(seed=[1, None, 2], options={"reset_mask": mask})
    np.testing.assert_array_equal(restarted[1], obs[1])
    np.testing.assert_array_equal(restarted[0], single.reset(seed=1)[0])
    np.testing.assert_array_equal(restarted[2], single.reset(seed=2)[0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_vector_env_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RllabCartPoleVectorEnv(**kwargs)


def test_vector_env_rejects_bad_resets():
    env = RllabCartPoleVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=True)
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.zeros(3, dtype=bool)})


# ------------------------------------------------------------------------------------------- make_vec_env
def test_make_vec_env_chooses_the_native_vector_env():
    assert native_vector_entry_point(CARTPOLE) is RllabCartPoleVectorEnv
    assert native_vector_entry_point("CartPole-v1") is None  # Gymnasium's only resets on the next step
    assert native_vector_entry_point("RllabMountainCar-v0") is None and native_vector_entry_point(lambda: None) is None
    assert isinstance(make_vec_env(CARTPOLE, n_envs=4, seed=0), NativeVecEnv)
    assert isinstance(make_vec_env(CARTPOLE, n_envs=1, seed=0), DummyVecEnv)  # one env: the single env is faster
    assert isinstance(make_vec_env(CARTPOLE, n_envs=1, vec_env_cls=NativeVecEnv), NativeVecEnv)
    assert type(make_vec_env(CARTPOLE, n_envs=4, vec_env_cls=DummyVecEnv)) is DummyVecEnv
    assert type(make_vec_env(CARTPOLE, n_envs=2, wrapper_class=gym.wrappers.ClipAction)) is DummyVecEnv
    mountain_car = make_vec_env("RllabMountainCar-v0", n_envs=2, seed=0)  # SB3's, without render_mode="rgb_array"
    assert type(mountain_car) is DummyVecEnv and mountain_car.reset().shape == (2, 2)
    with pytest.raises(ValueError, match="vec_env_cls"):
        make_vec_env("RllabMountainCar-v0", n_envs=2, vec_env_cls=NativeVecEnv)
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(CARTPOLE, n_envs=0)
    with pytest.raises(ValueError, match="monitor_kwargs"):
        make_vec_env(CARTPOLE, n_envs=2, monitor_kwargs={"allow_early_resets": False})


def test_native_vec_env_is_sb3s_dummy_vec_env_of_monitors(tmp_path):
    # same observations, rewards, dones, terminal observations, truncation flags and Monitor statistics as SB3's
    # DummyVecEnv of Monitor-wrapped single envs seeded seed + i; the same monitor rows
    n = 6
    native = make_vec_env(CARTPOLE, n_envs=n, seed=3, monitor_dir=str(tmp_path / "native"))
    reference = make_vec_env(CARTPOLE, n_envs=n, seed=3, vec_env_cls=DummyVecEnv, monitor_dir=str(tmp_path / "sb3"))
    assert native.env_is_wrapped(Monitor)[0] and native.get_attr("spec")[0].id == CARTPOLE
    obs = native.reset()
    np.testing.assert_array_equal(obs, reference.reset())
    rng = np.random.default_rng(1)
    episodes = truncated = 0
    for t in range(1100):
        actions = noisy_lqr(obs, rng, 0.3 if t < 550 else 1.0)
        got, expected = native.step(actions), reference.step(actions)
        for a, b in zip(got[:3], expected[:3], strict=True):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype
        for info, ref in zip(got[3], expected[3], strict=True):
            assert ("episode" in info) == ("episode" in ref)
            if "episode" in ref:
                episodes += 1
                truncated += ref["TimeLimit.truncated"]
                assert info["TimeLimit.truncated"] == ref["TimeLimit.truncated"]
                assert (info["episode"]["r"], info["episode"]["l"]) == (ref["episode"]["r"], ref["episode"]["l"])
                np.testing.assert_array_equal(info["terminal_observation"], ref["terminal_observation"])
        obs = got[0]
    assert episodes > 20 and truncated >= 2
    native.close()
    reference.close()
    ours, theirs = load_results(str(tmp_path / "native")), load_results(str(tmp_path / "sb3"))
    assert len(ours) == len(theirs) == episodes
    key = ["r", "l"]
    pd.testing.assert_frame_equal(
        ours[key].sort_values(key).reset_index(drop=True), theirs[key].sort_values(key).reset_index(drop=True)
    )


def test_native_vec_env_reset_seeds_like_sb3():
    native = make_vec_env(CARTPOLE, n_envs=3)
    native.seed(11)
    single = gym.make(CARTPOLE)
    np.testing.assert_array_equal(native.reset()[2], single.reset(seed=13)[0])
    native.set_options({"init_state": [0.0, 0.0, 0.05, 0.0]})
    np.testing.assert_array_equal(native.reset(), np.tile(np.float32([0.0, 0.0, 0.05, 0.0]), (3, 1)))
    native._options = [{}, {"init_state": [0.0] * 4}, {}]
    with pytest.raises(ValueError, match="options"):
        native.reset()
    with pytest.raises(ValueError, match="SAME_STEP"):
        NativeVecEnv(gym.make_vec(CARTPOLE, num_envs=2))  # NEXT_STEP: SB3 cannot use it


def test_po2pe_learns_the_same_on_the_native_vec_env():
    # the native env gives the collection exactly what the DummyVecEnv gives, so PO2PE makes exactly the same steps
    def run(vec_env_cls):
        env = make_vec_env(CARTPOLE, n_envs=10, seed=5, vec_env_cls=vec_env_cls)
        model = PO2PE("LinearPolicy", env, n_episodes=10, delta=0.75, seed=5, policy_kwargs=dict(log_std_init=-1.0))
        model.learn(1)
        model.learn(1, reset_num_timesteps=False)
        return model

    native, reference = run(None), run(DummyVecEnv)
    assert isinstance(native.env, NativeVecEnv)
    np.testing.assert_array_equal(native._behavioural_parameters(), reference._behavioural_parameters())
    assert native._behavioural_parameters().any()
    np.testing.assert_array_equal(native._last_batch.episode_rewards, reference._last_batch.episode_rewards)
    assert len(native.ep_info_buffer) == len(reference.ep_info_buffer) > 0
    # evaluate_policy counts the episodes of the Monitor statistics
    rewards, lengths = evaluate_policy(native, native.env, n_eval_episodes=7, return_episode_rewards=True)
    assert len(rewards) == 7 and all(r > 0 for r in rewards) and all(1 <= n <= 500 for n in lengths)


# ------------------------------------------------------------------------------------------------ the zoo
def _experiment_manager(tmp_path: Path, **kwargs):
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_po2pe.zoo import register

    register()
    return ExperimentManager(argparse.Namespace(), "po2pe", CARTPOLE, str(tmp_path), seed=0, verbose=0, eval_freq=-1, **kwargs)


def test_zoo_creates_native_and_lean_vec_envs(tmp_path, monkeypatch):
    from sb3_po2pe.zoo import env_creation
    from sb3_po2pe.zoo.env_creation import is_installed

    manager = _experiment_manager(tmp_path)
    assert is_installed()
    many = manager.create_envs(4)
    assert isinstance(many, NativeVecEnv)
    one = manager.create_envs(1, eval_env=True)
    assert type(one) is ShallowInfoDummyVecEnv and one.env_is_wrapped(Monitor)[0]
    calls = []
    monkeypatch.setattr(env_creation, "sb3_make_vec_env", lambda *args, **kwargs: calls.append(kwargs) or one)
    _experiment_manager(tmp_path, vec_env_type="subproc").create_envs(2, no_log=True)
    assert calls[-1]["vec_env_cls"] is SubprocVecEnv  # --vec-env subproc is the zoo's
    monkeypatch.undo()
    manager.env_wrapper = gym.wrappers.ClipAction
    assert type(manager.create_envs(2, no_log=True)) is ShallowInfoDummyVecEnv  # wrappers: single envs
    # the native vec env logs its episodes where the zoo's Monitor files go
    many.reset()
    for _ in range(40):
        many.step(np.zeros((4, 1), dtype=np.float32))
    many.close()
    assert (Path(manager.save_path) / "0.monitor.csv").is_file()
    assert len(load_results(manager.save_path)) >= 4


def test_zoo_trains_on_the_native_vec_env(tmp_path):
    # one PO2PE batch of 4 episodes on 4 native sub-environments through the zoo's command line
    arguments = ["train", "--algo", "po2pe", "--env", CARTPOLE, "-f", str(tmp_path), "--seed", "0", "--eval-freq", "-1"]
    arguments += ["-n", "1", "--num-threads", "1", "-params", "n_envs:4", "n_episodes:4"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])}
    process = subprocess.run(
        [sys.executable, "-m", "sb3_po2pe.zoo", *arguments], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert process.returncode == 0, process.stderr[-3000:]
    run_folder = tmp_path / "po2pe" / f"{CARTPOLE}_1"
    episodes = load_results(str(run_folder))
    assert len(episodes) >= 4 and (episodes["l"] >= 1).all()
    assert PO2PE.load(run_folder / f"{CARTPOLE}.zip").n_episodes == 4
