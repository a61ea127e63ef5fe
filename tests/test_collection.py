"""
The array-based episode collector against a per-environment reference, and NumpyVectorEnv, the base of numpy
vectorised tasks, through NativeVecEnv with PO2PE: exact batches of the first episodes to begin, unbiased, SB3's
episode statistics from the batches' episodes only.
"""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from scipy import stats
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from sb3_po2pe import PO2PE, make_vec_env
from sb3_po2pe.common.env_util import NativeVecEnv
from sb3_po2pe.common.memory import EpisodeCollector
from sb3_po2pe.common.vec_env import NumpyVectorEnv


def reference_batch(stream, n_episodes, n_envs, gamma):
    """
    The batch of the first ``n_episodes`` episodes to begin (ties: lower environment index first), built step by
    step and environment by environment from Python lists.
    """
    in_batch = [i < n_episodes for i in range(n_envs)]
    begun = min(n_envs, n_episodes)
    current = [[] for _ in range(n_envs)]
    episodes = []  # (observations, actions, rewards) in the order they finished
    for obs, actions, rewards, dones in stream:
        for i in range(n_envs):
            current[i].append((obs[i], actions[i], float(rewards[i])))
        for i in range(n_envs):
            if dones[i]:
                if in_batch[i]:
                    episodes.append(current[i])
                current[i] = []
                in_batch[i] = begun < n_episodes  # the next episode of this environment
                begun += int(in_batch[i])
        if len(episodes) == n_episodes:
            break
    returns = [sum(gamma**t * r for t, (_, _, r) in enumerate(ep)) for ep in episodes]
    return episodes, np.array(returns)


def random_stream(rng, n_envs, p_done, obs_shape=(3,)):
    while True:
        yield (
            rng.normal(size=(n_envs, *obs_shape)).astype(np.float32),
            rng.normal(size=(n_envs, 2)),
            rng.normal(size=n_envs).astype(np.float32),
            rng.random(n_envs) < p_done,
        )


@pytest.mark.parametrize(
    "n_episodes, n_envs, p_done, gamma, block_size",
    [
        (10, 1, 0.1, 1.0, 256),
        (10, 3, 0.2, 0.9, 256),
        (7, 7, 0.05, 1.0, 4),
        (5, 8, 0.3, 0.99, 3),
        (100, 100, 0.02, 1.0, 16),
        (100, 20, 0.05, 1.0, 16),
        (9, 4, 0.5, 1.0, 2),
    ],
)
def test_collector_matches_the_per_environment_reference(n_episodes, n_envs, p_done, gamma, block_size):
    rng = np.random.default_rng(n_episodes * n_envs)
    collector = EpisodeCollector(n_episodes, n_envs, gamma, block_size=block_size)
    collector.reset()
    stream = []
    for step in random_stream(rng, n_envs, p_done):
        stream.append(step)
        collector.add(*step)
        if step[3].any():
            collector.end_episodes(step[3])
        if collector.done:
            break
    batch = collector.batch(np.arange(3.0), np.zeros(2))
    episodes, returns = reference_batch(stream, n_episodes, n_envs, gamma)

    assert batch.n_episodes == n_episodes == len(episodes)
    assert batch.lengths.tolist() == [len(ep) for ep in episodes]
    assert np.array_equal(batch.observations, np.array([o for ep in episodes for o, _, _ in ep]))
    assert batch.observations.dtype == np.float32
    assert np.array_equal(batch.actions, np.array([a for ep in episodes for _, a, _ in ep]))
    assert np.array_equal(batch.episode_index, np.repeat(np.arange(n_episodes), batch.lengths))
    assert np.allclose(batch.returns, returns, rtol=1e-12, atol=1e-12)
    assert np.allclose(batch.episode_rewards, [sum(r for _, _, r in ep) for ep in episodes], rtol=1e-12, atol=1e-12)


def test_collector_deadline_follows_the_oldest_running_episode_of_the_batch():
    collector = EpisodeCollector(n_episodes=3, n_envs=3, gamma=1.0)
    collector.reset(max_episode_length=10)
    step = (np.zeros((3, 1)), np.zeros((3, 1)), np.zeros(3))
    for _ in range(4):
        collector.add(*step, np.zeros(3, bool))
    assert collector.deadline == 10
    collector.add(*step, np.array([True, False, False]))  # env 0 delivered its single episode at step 5
    collector.end_episodes(np.array([True, False, False]))
    collector.add(*step, np.array([False, True, False]))
    collector.end_episodes(np.array([False, True, False]))
    assert collector.oldest == 2 and collector.deadline == 10 and not collector.done
    collector.add(*step, np.array([False, False, True]))
    collector.end_episodes(np.array([False, False, True]))
    assert collector.done and collector.deadline is None
    with pytest.raises(RuntimeError, match="only"):
        EpisodeCollector(2, 1, 1.0).batch(np.zeros(1), np.zeros(1))


class CoinLength(NumpyVectorEnv):
    """Episodes of length 1 or 8 with probability ½ each, whatever the actions; reward 1 per step, obs = step."""

    def __init__(self, num_envs: int, max_episode_steps: int | None = None):
        box = spaces.Box(0, 10, (1,), np.float32)
        super().__init__(num_envs, box, spaces.Box(-1, 1, (1,), np.float32), max_episode_steps)
        self.t = np.zeros(num_envs)
        self.length = np.ones(num_envs)

    def _reset_envs(self, indices, options):
        self.t[indices] = 0
        self.length[indices] = np.where(self.np_random.random(len(indices)) < 0.5, 1, 8)
        return np.zeros((len(indices), 1), np.float32)

    def _step_envs(self, actions):
        self.t += 1
        return self.t[:, None].astype(np.float32), np.ones(self.num_envs), self.t >= self.length


def coin_length_vec_env(num_envs: int, max_episode_steps: int | None = None) -> NativeVecEnv:
    """SB3's view of :class:`CoinLength`."""
    return NativeVecEnv(CoinLength(num_envs, max_episode_steps))


def test_numpy_vector_env_resets_in_the_same_step_like_dummy_vec_env():
    env = coin_length_vec_env(6)
    env.seed(3)
    first = env.reset()
    assert first.shape == (6, 1) and (first == 0).all()
    obs, rewards, dones, infos = env.step(np.zeros((6, 1)))
    assert rewards.dtype == np.float32 and len(infos) == 6
    for i in range(6):
        if dones[i]:
            assert obs[i, 0] == 0 and infos[i]["terminal_observation"][0] == 1
            assert infos[i]["episode"]["l"] == 1 and infos[i]["episode"]["r"] == 1.0
            assert infos[i]["TimeLimit.truncated"] is False
        else:
            assert obs[i, 0] == 1 and infos[i] == {}
    env.seed(3)
    env.reset()
    assert np.array_equal(env.step(np.zeros((6, 1)))[2], dones)  # seed(s) then reset() reproduces the episodes


def test_numpy_vector_env_time_limit_truncates():
    class Forever(CoinLength):
        def _step_envs(self, actions):
            obs, rewards, _ = super()._step_envs(actions)
            return obs, rewards, np.zeros(self.num_envs, bool)

    env = NativeVecEnv(Forever(2, max_episode_steps=3))
    env.reset()
    for _ in range(2):
        assert not env.step(np.zeros((2, 1)))[2].any()
    obs, _, dones, infos = env.step(np.zeros((2, 1)))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert (obs == 0).all() and all(info["terminal_observation"][0] == 3 for info in infos)


def test_many_environments_give_exact_batches_and_sb3_sees_only_episode_ends():
    n_envs = 50

    class Counted(NativeVecEnv):
        ends = 0

        def step_wait(self):
            result = super().step_wait()
            Counted.ends += int(result[2].sum())
            return result

    model = PO2PE("LinearPolicy", Counted(CoinLength(n_envs)), n_episodes=n_envs, seed=2)
    passed = []
    original = model._update_info_buffer

    def record(infos, dones=None):
        passed.extend(infos)
        original(infos, dones)

    model._update_info_buffer = record  # type: ignore[method-assign]
    model.learn(5_000)
    batch = model._last_batch
    assert batch.n_episodes == n_envs and batch.n_steps == batch.lengths.sum() == len(batch.observations)
    assert set(batch.lengths.tolist()) <= {1, 8}
    # SB3's episode statistics (rollout/ep_*_mean) get the info of every episode of the batches, in their order, and
    # of nothing else: not of the episodes the collection discarded
    assert len(passed) == model._n_episodes_seen < Counted.ends
    assert all("episode" in info for info in passed)
    assert [info["episode"]["l"] for info in passed[-n_envs:]] == batch.lengths.tolist()
    assert [info["episode"]["r"] for info in passed[-n_envs:]] == batch.episode_rewards.tolist()


@pytest.mark.parametrize("n_envs, n_episodes", [(40, 40), (10, 40), (40, 10)])
def test_batches_of_many_environments_are_unbiased(n_envs, n_episodes):
    model = PO2PE("LinearPolicy", coin_length_vec_env(n_envs), n_episodes=n_episodes, capacity=1, seed=5)
    batches = []

    def keep(batch):
        batches.append(batch)
        model.memory.add(batch)

    model._on_batch = keep  # type: ignore[method-assign]
    model.learn(60_000)
    lengths = np.concatenate([b.lengths for b in batches])
    short = float(np.mean(lengths == 1))
    assert len(lengths) >= 1500
    assert all(b.n_episodes == n_episodes for b in batches)
    # "the first n to finish" would keep mostly 1-step episodes; the first n to begin are 1 step long with probability ½
    assert abs(short - 0.5) < 4 * np.sqrt(0.25 / len(lengths)), short


class _Batches(BaseCallback):
    """Keeps every batch; stops learn() after ``n`` of them."""

    def __init__(self, n):
        super().__init__()
        self.n, self.batches = n, []

    def _on_step(self):
        return len(self.batches) < self.n

    def _on_rollout_end(self):
        self.batches.append(self.model.last_batch)


def _cartpole_model(n_envs, seed, capacity=2):
    env = gym.make("RllabCartPole-v0") if n_envs == 1 else make_vec_env("RllabCartPole-v0", n_envs=n_envs, seed=seed)
    return PO2PE("LinearPolicy", env, n_episodes=5, capacity=capacity, seed=seed)


def test_an_iteration_depends_on_its_batches_only_not_on_the_number_of_environments():
    # the chain (parameters, memory) -> next parameters is the same function of the batches on 5 sub-environments
    # and on one: 5 sub-environments' batches replayed through a one-environment model give the same parameters
    several = _cartpole_model(5, seed=3)
    after = []
    train = several.train

    def train_and_keep():
        train()
        after.append(several._behavioural_parameters())

    several.train = train_and_keep  # type: ignore[method-assign]
    recorder = _Batches(8)
    several.learn(10**7, callback=recorder)
    assert len(after) == 8 and np.abs(after[-1] - recorder.batches[0].parameters).max() > 1e-3  # it did learn

    one = _cartpole_model(1, seed=3)
    one.set_logger(configure(None, [""]))
    for batch, expected in zip(recorder.batches, after, strict=True):
        np.testing.assert_array_equal(batch.parameters, one._behavioural_parameters())
        one._last_batch = batch
        one._on_batch(batch)
        one.train()
        np.testing.assert_allclose(one._behavioural_parameters(), expected, rtol=0, atol=1e-12)


def test_batches_of_a_trained_policy_show_no_difference_in_law_on_one_and_five_environments():
    # at a fixed, slightly trained policy that balances for about 24 steps (from the zero policy: 9), the batches'
    # episodes on 5 sub-environments and on one show no difference in law: mean return within 4 standard errors,
    # lengths by a KS test (other seeds for the two layouts: sub-environment i of seed s is seeded s + i)
    returns, lengths = {}, {}
    for n_envs, seed in ((1, 1), (5, 7)):
        model = _cartpole_model(n_envs, seed=seed, capacity=1)
        model._set_behavioural_parameters(np.array([-1.24, -0.14, -1.19, -1.36]))
        model.train = lambda: None  # type: ignore[method-assign]
        recorder = _Batches(120)
        model.learn(10**7, callback=recorder)
        returns[n_envs] = np.concatenate([b.episode_rewards for b in recorder.batches])
        lengths[n_envs] = np.concatenate([b.lengths for b in recorder.batches])
        assert len(returns[n_envs]) == 600 and np.mean(lengths[n_envs]) > 15
    standard_error = np.sqrt(sum(r.var(ddof=1) / len(r) for r in returns.values()))
    assert abs(returns[1].mean() - returns[5].mean()) < 4 * standard_error
    assert stats.ks_2samp(lengths[1], lengths[5]).pvalue > 1e-3


def _episodes_reordered(batch, order):
    """The batch with its episodes in ``order`` (the steps of each episode kept together and in time order)."""
    starts = np.r_[0, np.cumsum(batch.lengths)[:-1]]
    steps = np.concatenate([np.arange(starts[k], starts[k] + batch.lengths[k]) for k in order])
    return dataclasses.replace(
        batch,
        observations=batch.observations[steps],
        actions=batch.actions[steps],
        episode_index=np.repeat(np.arange(len(order)), batch.lengths[order]),
        returns=batch.returns[order],
        episode_rewards=batch.episode_rewards[order],
        lengths=batch.lengths[order],
        rewards=batch.rewards[steps],
    )


@pytest.mark.parametrize("estimator", ["is", "pdis"])
def test_an_update_does_not_depend_on_the_order_of_a_batchs_episodes(estimator):
    # on several environments a batch's episodes come in the order they finished (roughly by length), on one in the
    # order they were played: one update from the same state, on a batch and on its episodes reversed, is the same
    # up to rounding
    models = []
    for reverse in (False, True):
        model = PO2PE("LinearPolicy", gym.make("RllabCartPole-v0"), n_episodes=5, capacity=2, seed=4, estimator=estimator)
        recorder = _Batches(3)
        model.train = lambda: None  # type: ignore[method-assign]
        model.learn(10**7, callback=recorder)  # fills the memory (2 batches) without updating
        newest = recorder.batches[-1]
        assert model.memory.batches[-1] is newest and len(set(newest.lengths.tolist())) > 1
        if reverse:
            model.memory.clear()
            model.memory.add(recorder.batches[-2])
            model.memory.add(_episodes_reordered(newest, np.arange(newest.n_episodes)[::-1]))
        model._last_batch = model.memory.batches[-1]
        model.set_logger(configure(None, [""]))
        type(model).train(model)
        models.append(model)
    start = models[0].memory.batches[-1].parameters
    moved, reordered = (m._behavioural_parameters() for m in models)
    assert np.abs(moved - start).max() > 1e-3  # the update did move
    np.testing.assert_allclose(reordered, moved, rtol=1e-9, atol=1e-12)
