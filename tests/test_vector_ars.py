"""VectorARS: the candidates' returns and steps are sb3-contrib ARS's own, evaluated side by side."""

from collections import deque

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

pytest.importorskip("sb3_contrib")

from sb3_contrib import ARS
from sb3_contrib.ars.policies import ARSLinearPolicy
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_po2pe.vector_ars import VectorARS


class DriftTask(gym.Env):
    """
    A deterministic task whose episodes end at policy-dependent times: a point starts at 0.3, moves by the action
    (in [-1, 1]) plus a drift, earns ``1 - |x|`` a step and ends when ``|x| > 1`` (or at the 30-step time limit).
    """

    observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.3
        return self._obs(), {}

    def _obs(self):
        return np.array([self.x, 1.0], dtype=np.float32)

    def step(self, action):
        self.x += 0.3 * float(np.asarray(action).reshape(-1)[0]) + 0.05
        terminated = abs(self.x) > 1.0
        return self._obs(), 1.0 - min(abs(self.x), 1.0), terminated, False, {}


class DiscreteDriftTask(DriftTask):
    """The same task with three actions: -1, 0, +1."""

    action_space = spaces.Discrete(3)

    def step(self, action):
        return super().step(float(np.asarray(action).reshape(-1)[0]) - 1.0)


def make_env(n_envs: int, task=DriftTask, monitor: bool = True):
    if monitor:
        return make_vec_env(lambda: gym.wrappers.TimeLimit(task(), 30), n_envs=n_envs, seed=0)
    return DummyVecEnv([lambda: gym.wrappers.TimeLimit(task(), 30)] * n_envs)


class CountSteps(BaseCallback):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def _on_step(self) -> bool:
        self.calls += 1
        return True


def _evaluate(model, weights):
    model.ep_success_buffer = deque(maxlen=100)  # as learn() sets it up
    callback = CountSteps()
    callback.init_callback(model)
    before = model.num_timesteps
    with th.no_grad():
        returns = model.evaluate_candidates(weights, callback, None)
    return returns.numpy(), model.num_timesteps - before, list(model.ep_info_buffer)


POLICIES = {
    # the linear policies' actions are computed in float64 (one product for all candidates): equal up to rounding
    "linear": ("LinearPolicy", dict(with_bias=True), 1e-6),
    # any other policy: its own forward on the rows of its sub-environments, exactly as predict() computes it
    "mlp": ("MlpPolicy", dict(net_arch=[8]), 0.0),
}


@pytest.mark.parametrize("monitor", [True, False])
@pytest.mark.parametrize("policy", sorted(POLICIES))
@pytest.mark.parametrize("n_eval_episodes", [1, 2])
@pytest.mark.parametrize("n_envs", [1, 3, 13, None])
def test_the_candidates_returns_and_steps_are_sb3_contribs(n_envs, n_eval_episodes, policy, monitor):
    n_delta = 3
    pop_size = 2 * n_delta
    n_envs = n_envs or pop_size * n_eval_episodes  # 13: more sub-environments than episodes to play
    policy_name, policy_kwargs, rtol = POLICIES[policy]
    kwargs = dict(n_delta=n_delta, n_eval_episodes=n_eval_episodes, policy_kwargs=policy_kwargs, seed=1)
    reference = ARS(policy_name, make_env(1, monitor=monitor), **kwargs)
    vector = VectorARS(policy_name, make_env(n_envs, monitor=monitor), **kwargs)
    assert (vector._linear_weights([vector.policy]) is not None) == (policy == "linear")  # the fast path is taken
    generator = th.Generator().manual_seed(0)
    all_lengths: set[int] = set()
    for _ in range(2):  # a second evaluation with other candidates: their weights are loaded again
        # candidates whose episodes last from 2 steps to the 30-step limit (and actions beyond [-1, 1], clipped)
        weights = th.randn((pop_size, reference.n_params), generator=generator) * 1.5
        expected, expected_steps, expected_log = _evaluate(reference, weights)
        got, steps, log = _evaluate(vector, weights)
        np.testing.assert_allclose(got, expected, rtol=rtol, atol=0.0)
        assert steps == expected_steps
        np.testing.assert_allclose([e["r"] for e in log], [e["r"] for e in expected_log], rtol=rtol, atol=1e-6 if rtol else 0)
        assert [e["l"] for e in log] == [e["l"] for e in expected_log]
        lengths = vector.last_batch.lengths
        assert len(lengths) == pop_size * n_eval_episodes and lengths.sum() == steps
        all_lengths.update(lengths.tolist())
        per_candidate = vector.last_batch.episode_rewards.reshape(pop_size, n_eval_episodes).sum(axis=1)
        np.testing.assert_allclose(per_candidate, got, rtol=1e-6)
    assert len(all_lengths) > 2, "the test needs episodes of different lengths"


def test_discrete_actions_give_sb3_contribs_returns():
    kwargs = dict(n_delta=2, policy_kwargs=dict(net_arch=[8]), seed=1)
    reference = ARS("MlpPolicy", make_env(1, DiscreteDriftTask), **kwargs)
    vector = VectorARS("MlpPolicy", make_env(4, DiscreteDriftTask), **kwargs)
    weights = th.randn((4, reference.n_params), generator=th.Generator().manual_seed(2)) * 2.0
    expected, expected_steps, _ = _evaluate(reference, weights)
    got, steps, _ = _evaluate(vector, weights)
    np.testing.assert_array_equal(got, expected)
    assert steps == expected_steps


def test_vec_normalize_with_several_sub_environments_is_refused_before_any_step(tmp_path):
    with pytest.raises(ValueError, match="VecNormalize needs n_envs=1"):
        VectorARS("LinearPolicy", VecNormalize(make_env(4)), n_delta=2)
    model = VectorARS("LinearPolicy", VecNormalize(make_env(1)), n_delta=2, seed=0)  # one env: allowed
    model.save(tmp_path / "ars")
    with pytest.raises(ValueError, match="VecNormalize needs n_envs=1"):
        VectorARS.load(tmp_path / "ars", env=VecNormalize(make_env(4)))


def test_policies_the_linear_product_does_not_reproduce_take_the_policys_own_forward():
    class Scaled(ARSLinearPolicy):
        def forward(self, obs):
            return 0.1 * super().forward(obs)

    image_space = spaces.Box(0, 255, shape=(8, 8, 1), dtype=np.uint8)
    scaled = Scaled(DriftTask.observation_space, DriftTask.action_space, with_bias=True)
    images = ARSLinearPolicy(image_space, DriftTask.action_space, with_bias=True)
    assert VectorARS._linear_weights([scaled]) is None and VectorARS._linear_weights([images]) is None


def test_the_side_by_side_evaluation_takes_one_vector_step_per_step_of_the_longest_episode():
    n_delta = 2
    model = VectorARS("LinearPolicy", make_env(2 * n_delta), n_delta=n_delta, seed=0)
    model.ep_success_buffer = deque(maxlen=100)
    callback = CountSteps()
    callback.init_callback(model)
    weights = th.randn((2 * n_delta, model.n_params), generator=th.Generator().manual_seed(3))
    with th.no_grad():
        model.evaluate_candidates(weights, callback, None)
    assert callback.calls == int(model.last_batch.lengths.max())


def test_learn_updates_the_policy_and_save_load_keeps_it(tmp_path):
    env = make_env(4)
    model = VectorARS("LinearPolicy", env, n_delta=2, learning_rate=0.05, delta_std=0.1, seed=0)
    start = model.weights.clone()
    model.learn(2_000)
    assert model.num_timesteps >= 2_000 and not th.equal(model.weights, start)
    model.save(tmp_path / "ars")
    loaded = VectorARS.load(tmp_path / "ars", env=env)
    th.testing.assert_close(loaded.weights, model.weights)
    obs = env.reset()
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
