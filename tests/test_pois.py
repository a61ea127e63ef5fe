"""POIS as an SB3 algorithm: runs, logs, learns (and does not with the gradient flipped), saves, rejects bad input."""

import os

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_po2pe import POIS
from sb3_po2pe.pois.pois import HYPERPARAMETERS, check_hyperparameters
from sb3_po2pe.pois.surrogate import POISSurrogate


class ReachEnv(gym.Env):
    """Move a point from near 0 to 1 in steps of 0.2 a; reward -(x - 1)² per step, 15 steps; observes (x, 1)."""

    observation_space = spaces.Box(-5.0, 5.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-0.1, 0.1))
        self.t = 0
        return np.array([self.x, 1.0], np.float32), {}

    def step(self, action):
        self.x += 0.2 * float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        return np.array([self.x, 1.0], np.float32), -((self.x - 1.0) ** 2), False, self.t >= 15, {}


def pendulum(max_steps: int = 30) -> gym.Env:
    return gym.make("InvertedPendulum-v5", max_episode_steps=max_steps)


class BatchReturns(BaseCallback):
    def __init__(self):
        super().__init__()
        self.returns: list[float] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.returns.append(float(self.model._last_batch.episode_rewards.mean()))


@pytest.mark.parametrize("policy", ["LinearPolicy", "MlpPolicy"])
def test_run_and_log_every_quantity(tmp_path, policy):
    kwargs = dict(learn_std=True, net_arch=[8]) if policy == "MlpPolicy" else {}
    model = POIS(policy, pendulum(), n_episodes=4, seed=0, policy_kwargs=kwargs)
    model.set_logger(configure(str(tmp_path), ["csv", "tensorboard"]))
    model.learn(300)
    log = pd.read_csv(tmp_path / "progress.csv")
    keys = ["rollout/batch_return_mean", "time/episodes", "train/bound_initial", "train/bound_final", "train/is_return"]
    keys += ["train/penalty", "train/d2", "train/ess_renyi", "train/ess", "train/max_weight", "train/step_length"]
    keys += ["train/epsilon", "train/n_offline_steps", "train/n_evaluations", "train/kl"]
    for key in keys:
        assert key in log.columns, key
        assert log[key].notna().all(), key
    assert (log["time/episodes"].diff().dropna() == 4).all()
    assert (log["train/n_offline_steps"] <= 10).all() and (log["train/n_offline_steps"] > 0).any()
    # the offline optimisation never ends below where it started (up to the float32 rounding of the parameters)
    slack = 1e-6 * (1.0 + log["train/bound_initial"].abs())
    assert (log["train/bound_final"] >= log["train/bound_initial"] - slack).all()
    assert (log["train/d2"] >= 1.0 - 1e-9).all()
    # the surrogate is the importance-weighted return minus the penalty
    assert np.allclose(log["train/bound_final"], log["train/is_return"] - log["train/penalty"], rtol=1e-9, atol=1e-9)
    assert any(f.startswith("events.out.tfevents") for f in os.listdir(tmp_path))
    if policy == "MlpPolicy":
        assert not np.allclose(model.policy.log_std.detach().numpy(), -1.0)  # the std was optimised too


@pytest.mark.parametrize("flip_gradient", [False, True])
def test_learns_a_short_task_and_not_with_the_gradient_flipped(flip_gradient, monkeypatch):
    if flip_gradient:
        evaluate = POISSurrogate.evaluate

        def flipped(self, vector, with_grad=False):
            terms, grad = evaluate(self, vector, with_grad)
            return terms, None if grad is None else -grad

        monkeypatch.setattr(POISSurrogate, "evaluate", flipped)
    recorder = BatchReturns()
    POIS("LinearPolicy", ReachEnv(), n_episodes=20, delta=0.6, seed=0).learn(20 * 20 * 15, callback=recorder)
    returns = recorder.returns
    assert len(returns) == 20 and returns[0] < -12  # the zero policy stays near 0: about -15
    if flip_gradient:
        assert np.mean(returns[-5:]) < -10, returns
    else:
        assert np.mean(returns[-5:]) > -6, returns


def test_same_seed_same_returns():
    def first_returns(seed):
        recorder = BatchReturns()
        POIS("LinearPolicy", ReachEnv(), n_episodes=5, seed=seed).learn(5 * 15 * 4, callback=recorder)
        return recorder.returns

    assert first_returns(7) == first_returns(7)
    assert first_returns(7) != first_returns(8)


def test_batches_of_exactly_n_complete_episodes_with_vec_envs():
    env = make_vec_env(pendulum, n_envs=3, vec_env_cls=DummyVecEnv)
    model = POIS("LinearPolicy", env, n_episodes=5, seed=1)
    recorder = BatchReturns()
    model.learn(300, callback=recorder)
    assert model._last_batch is not None and model._last_batch.n_episodes == 5
    assert model._n_updates == len(recorder.returns) >= 2


@pytest.mark.parametrize("line_search, bound", [("binary", "max-d2"), ("parabola", "std-d2"), ("parabola", "J")])
def test_options_run(line_search, bound):
    model = POIS("LinearPolicy", ReachEnv(), n_episodes=5, line_search=line_search, bound=bound, shift_return=True, seed=0)
    model.learn(5 * 15 * 3)
    assert model._n_updates == 3 and np.any(model._behavioural_parameters() != 0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n_episodes=0), "n_episodes"),
        (dict(n_episodes=2.5), "n_episodes"),
        (dict(delta=0.0), "delta"),
        (dict(delta=1.0), "delta"),
        (dict(delta=float("nan")), "delta"),
        (dict(max_offline_iterations=0), "max_offline_iterations"),
        (dict(bound="student"), "bound"),
        (dict(line_search="newton"), "line_search"),
        (dict(max_line_search_iterations=0), "max_line_search_iterations"),
        (dict(gradient_tolerance=-1.0), "gradient_tolerance"),
        (dict(bound_tolerance=float("inf")), "bound_tolerance"),
        (dict(gamma=0.0), "gamma"),
        (dict(gamma=True), "gamma"),
        (dict(max_episode_length=0), "max_episode_length"),
    ],
)
def test_bad_hyperparameters_fail_at_construction(kwargs, name, monkeypatch):
    # the check runs before the environment is even built
    def no_env(*args, **kwargs):
        raise AssertionError("the environment was built before the hyper-parameters were checked")

    monkeypatch.setattr(gym, "make", no_env)
    with pytest.raises(ValueError, match=name):
        POIS("LinearPolicy", "Pendulum-v1", **kwargs)


def test_hyperparameters_checked_again_on_the_model():
    model = POIS("LinearPolicy", ReachEnv(), n_episodes=3)
    model._check_hyperparameters()
    values = {name: getattr(model, name) for name in HYPERPARAMETERS}
    with pytest.raises(ValueError, match="bound must be one of"):
        check_hyperparameters(**{**values, "bound": "student"})
    model.delta = 1.5
    with pytest.raises(ValueError, match="delta"):
        model._check_hyperparameters()


def test_load_validates_the_base_class_hyperparameters_too(tmp_path):
    model = POIS("LinearPolicy", ReachEnv(), n_episodes=3, max_episode_length=50)
    assert model.max_episode_length == 50
    model.save(tmp_path / "pois")
    assert POIS.load(tmp_path / "pois", env=ReachEnv()).max_episode_length == 50
    for name, value in (("max_episode_length", -5), ("n_episodes", 0), ("delta", 2.0)):
        with pytest.raises(ValueError, match=name):
            POIS.load(tmp_path / "pois", env=ReachEnv(), custom_objects={name: value})


def test_discrete_actions_rejected():
    with pytest.raises(ValueError, match=r"env.*Box"):
        POIS("LinearPolicy", "CartPole-v1")


def test_save_load_round_trip_set_env_and_continue(tmp_path):
    model = POIS("LinearPolicy", ReachEnv(), n_episodes=4, delta=0.7, line_search="binary", seed=0)
    model.learn(4 * 15 * 3)
    model.save(tmp_path / "pois")
    loaded = POIS.load(tmp_path / "pois", env=ReachEnv())
    assert (loaded.delta, loaded.line_search, loaded.n_episodes, loaded.bound) == (0.7, "binary", 4, "max-d2")
    assert not isinstance(loaded.policy.log_std, th.nn.Parameter)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 2)).astype(np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    th.manual_seed(5)
    stochastic = model.predict(obs)[0]
    th.manual_seed(5)
    assert np.array_equal(stochastic, loaded.predict(obs)[0])
    # continue learning, on another env instance set afterwards
    loaded.set_env(make_vec_env(ReachEnv, n_envs=1))
    before = loaded._behavioural_parameters()
    loaded.learn(4 * 15 * 2, reset_num_timesteps=False)
    assert loaded._n_updates == model._n_updates + 2
    assert loaded.num_timesteps > model.num_timesteps
    assert not np.array_equal(before, loaded._behavioural_parameters())


def test_learnable_std_is_saved(tmp_path):
    model = POIS("MlpPolicy", pendulum(), n_episodes=3, seed=1, policy_kwargs=dict(learn_std=True, net_arch=[8]))
    model.learn(150)
    model.save(tmp_path / "m")
    loaded = POIS.load(tmp_path / "m.zip")
    assert th.equal(loaded.policy.log_std, model.policy.log_std)
    assert loaded.policy.net_arch == [8] and loaded.policy.learn_std
