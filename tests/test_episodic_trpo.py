"""
EpisodicTRPO (sb3-contrib's TRPO on batches of n complete episodes): exact batches with one and several environments
and episodes of unequal length (the first n episodes to begin, episodes begun before a batch discarded), the
advantages and value targets against independent computations, save / load, callbacks, determinism and bad input.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback

pytest.importorskip("sb3_contrib")

from sb3_po2pe.common.env_util import NativeVecEnv
from sb3_po2pe.common.vec_env import NumpyVectorEnv
from sb3_po2pe.episodic_trpo import EpisodicTRPO, episodic_advantages
from sb3_po2pe.zoo.callbacks import StopTrainingOnMaxIterations

POLICY_KWARGS = dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[8]))
TIME_LIMIT = 6


class Tagged(NumpyVectorEnv):
    """
    Episodes of random length 1..9 (truncated at 6 steps), whatever the actions; the observation of step ``t`` of an
    episode is ``(environment, vector step at which the episode began, t)`` and its reward ``1 + t / 2``. Every
    episode's length is logged under ``(environment, first vector step)``.
    """

    def __init__(self, num_envs: int):
        box = spaces.Box(-np.inf, np.inf, (3,), np.float64)
        super().__init__(num_envs, box, spaces.Box(-1, 1, (2,), np.float32), max_episode_steps=TIME_LIMIT)
        self.clock = 0  # vector steps so far
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.start = np.zeros(num_envs, dtype=np.int64)
        self.length = np.ones(num_envs, dtype=np.int64)
        self.log: dict[tuple[int, int], int] = {}  # (environment, start) -> length (the time limit applied)

    def _reset_envs(self, indices, options):
        self.t[indices] = 0
        self.start[indices] = self.clock
        self.length[indices] = self.np_random.integers(1, 10, size=len(indices))
        for i in indices:
            self.log[(int(i), self.clock)] = int(min(self.length[i], TIME_LIMIT))
        return self._observations()[indices]

    def _observations(self):
        return np.stack([np.arange(self.num_envs), self.start, self.t], axis=1).astype(np.float64)

    def _step_envs(self, actions):
        rewards = 1.0 + self.t / 2.0
        self.t += 1
        self.clock += 1
        return self._observations(), rewards, self.t >= self.length


class BatchRecorder(BaseCallback):
    """Keeps, for every batch, the vector step at which it began and a copy of the rollout buffer's arrays."""

    def __init__(self, env: Tagged):
        super().__init__()
        self.tagged = env
        self.batches: list[dict] = []
        self.steps = 0

    def _on_rollout_start(self) -> None:
        self.began = self.tagged.clock

    def _on_step(self) -> bool:
        self.steps += 1
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        with th.no_grad():
            _, log_probs, _ = self.model.policy.evaluate_actions(
                th.as_tensor(buffer.observations[:, 0]), th.as_tensor(buffer.actions[:, 0])
            )
        self.batches.append(
            {
                "began": self.began,
                "size": buffer.buffer_size,
                **{name: getattr(buffer, name)[:, 0].copy() for name in ("observations", "actions", "rewards", "values")},
                **{name: getattr(buffer, name)[:, 0].copy() for name in ("episode_starts", "advantages", "returns")},
                "log_probs": buffer.log_probs[:, 0].copy(),
                "collecting_log_probs": log_probs.numpy(),
            }
        )


def tagged_model(n_envs: int, n_episodes: int, seed: int = 0, **kwargs) -> tuple[EpisodicTRPO, Tagged]:
    tagged = Tagged(n_envs)
    env = NativeVecEnv(tagged)
    env.seed(seed)
    kwargs = {"batch_size": 16, "policy_kwargs": POLICY_KWARGS, **kwargs}
    model = EpisodicTRPO("LinearActorCriticPolicy", env, n_episodes=n_episodes, seed=seed, **kwargs)
    return model, tagged


def split_episodes(batch: dict) -> list[slice]:
    starts = np.flatnonzero(batch["episode_starts"])
    ends = np.r_[starts[1:], batch["size"]]
    return [slice(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


# -------------------------------------------------------------------------------------------------
# Advantages
# -------------------------------------------------------------------------------------------------
def test_advantages_are_return_to_go_minus_value_without_bootstrap() -> None:
    rng = np.random.default_rng(0)
    lengths = np.array([1, 5, 2, 9, 1, 3])
    rewards, values = rng.normal(size=lengths.sum()), rng.normal(size=lengths.sum())
    advantages, returns = episodic_advantages(rewards, values, lengths, gamma=1.0, gae_lambda=1.0)
    expected_returns = []
    for start, length in zip(np.cumsum(lengths) - lengths, lengths, strict=True):
        episode = rewards[start : start + length]
        expected_returns.extend(sum(episode[t:]) for t in range(length))  # the return-to-go, nothing after the end
    assert np.allclose(returns, expected_returns, rtol=1e-12, atol=1e-12)
    assert np.allclose(advantages, np.array(expected_returns) - values, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("gamma, gae_lambda", [(0.9, 0.8), (0.99, 1.0), (1.0, 0.0), (0.5, 0.95)])
def test_advantages_equal_sb3_gae_on_episodes_that_end_in_the_buffer(gamma: float, gae_lambda: float) -> None:
    rng = np.random.default_rng(1)
    lengths = np.array([4, 1, 7, 3])
    n_steps = int(lengths.sum())
    rewards, values = rng.normal(size=n_steps), rng.normal(size=n_steps)
    advantages, returns = episodic_advantages(rewards, values, lengths, gamma, gae_lambda)
    box = spaces.Box(-1, 1, (1,))
    buffer = RolloutBuffer(n_steps, box, box, device="cpu", gamma=gamma, gae_lambda=gae_lambda, n_envs=1)
    buffer.rewards[:, 0], buffer.values[:, 0] = rewards, values
    buffer.episode_starts[np.cumsum(lengths) - lengths, 0] = 1.0
    buffer.compute_returns_and_advantage(last_values=th.zeros(1), dones=np.ones(1))
    assert np.allclose(advantages, buffer.advantages[:, 0], rtol=1e-5, atol=1e-5)
    assert np.allclose(returns, buffer.returns[:, 0], rtol=1e-5, atol=1e-5)


def test_advantages_refuse_bad_input() -> None:
    with pytest.raises(ValueError, match="gae_lambda"):
        episodic_advantages(np.zeros(2), np.zeros(2), np.array([2]), 1.0, 1.5)
    with pytest.raises(ValueError, match="lengths"):
        episodic_advantages(np.zeros(2), np.zeros(2), np.array([2, 0]), 1.0, 1.0)
    with pytest.raises(ValueError, match="sum"):
        episodic_advantages(np.zeros(3), np.zeros(3), np.array([2]), 1.0, 1.0)


# -------------------------------------------------------------------------------------------------
# Exact batches
# -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_envs, n_episodes", [(1, 5), (3, 10), (7, 7), (6, 4)])
def test_every_batch_is_the_first_n_complete_episodes_to_begin(n_envs: int, n_episodes: int) -> None:
    model, tagged = tagged_model(n_envs, n_episodes)
    recorder = BatchRecorder(tagged)
    model.learn(600, callback=recorder)
    assert len(recorder.batches) >= 5 and model._n_episodes_seen == n_episodes * len(recorder.batches)
    for batch in recorder.batches:
        episodes = split_episodes(batch)
        assert len(episodes) == n_episodes
        keys = []
        for episode in episodes:
            obs = batch["observations"][episode]
            env, start = int(obs[0, 0]), int(obs[0, 1])
            assert (obs[:, 0] == env).all() and (obs[:, 1] == start).all()
            assert obs[:, 2].tolist() == list(range(len(obs)))  # from its first step, in order
            assert len(obs) == tagged.log[(env, start)]  # to its end (termination or time limit)
            keys.append((env, start))
        # the first n episodes begun in this batch (by step, then environment): none begun before, none after them
        begun = sorted((start, i) for (i, start) in tagged.log if start >= batch["began"])
        assert sorted((start, i) for (i, start) in keys) == begun[:n_episodes]
        assert batch["size"] == sum(tagged.log[key] for key in keys)


@pytest.mark.parametrize("n_envs", [1, 4])
def test_buffer_holds_return_to_go_minus_value_and_the_collecting_log_probs(n_envs: int) -> None:
    model, tagged = tagged_model(n_envs, 6)
    recorder = BatchRecorder(tagged)
    model.learn(300, callback=recorder)
    truncated = 0
    for batch in recorder.batches:
        for episode in split_episodes(batch):
            t = batch["observations"][episode][:, 2]
            length = len(t)
            truncated += int(length == TIME_LIMIT)
            assert np.allclose(batch["rewards"][episode], 1.0 + t / 2.0)
            # return-to-go of r_t = 1 + t/2 to the episode's last step L-1, nothing bootstrapped beyond it
            to_go = (length - t) + (length * (length - 1) / 2 - t * (t - 1) / 2) / 2.0
            assert np.allclose(batch["returns"][episode], to_go, rtol=1e-6)
            assert np.allclose(batch["advantages"][episode], to_go - batch["values"][episode], rtol=1e-5, atol=1e-4)
        assert np.allclose(batch["log_probs"], batch["collecting_log_probs"], atol=1e-5)
    assert truncated > 0  # time-limited episodes were among them, and were not bootstrapped


def test_actions_are_stored_unclipped() -> None:
    model, tagged = tagged_model(2, 4, policy_kwargs=dict(log_std_init=1.0, net_arch=dict(pi=[], vf=[8])))
    recorder = BatchRecorder(tagged)
    model.learn(100, callback=recorder)
    actions = np.concatenate([batch["actions"] for batch in recorder.batches])
    assert np.abs(actions).max() > 1.0  # std e: many samples beyond the bounds ±1, sent clipped, stored as sampled


# -------------------------------------------------------------------------------------------------
# The update, callbacks, save / load, determinism, bad input
# -------------------------------------------------------------------------------------------------
def test_each_batch_gives_one_trpo_update_within_the_trust_region() -> None:
    model, tagged = tagged_model(3, 8, target_kl=0.005)
    recorder = BatchRecorder(tagged)
    model.learn(400, callback=recorder)
    assert model._n_updates == len(recorder.batches)
    assert recorder.steps * 3 == model.num_timesteps  # on_step once per vector step
    kl = model.logger.name_to_value.get("train/kl_divergence_loss")
    # sb3-contrib logs the KL of an accepted step (0 when the line search fails): the last update moved, inside the region
    assert kl is not None and 0.0 < kl < 0.005
    assert model.logger.name_to_value["train/is_line_search_success"] == 1.0


def test_a_callback_stops_learn_and_the_next_batch_starts_afresh() -> None:
    class StopAt(BaseCallback):
        def __init__(self, n: int):
            super().__init__()
            self.n, self.calls = n, 0

        def _on_step(self) -> bool:
            self.calls += 1
            return self.calls < self.n

    model, tagged = tagged_model(3, 6)
    model.learn(10_000, callback=StopAt(5))
    assert model._n_updates == 0 and model._n_episodes_seen == 0 and model.num_timesteps == 15
    recorder = BatchRecorder(tagged)
    model.learn(200, callback=recorder, reset_num_timesteps=False)
    assert recorder.batches
    for batch in recorder.batches:  # the interrupted batch's episodes never enter one
        assert all(batch["observations"][episode][0, 1] >= batch["began"] for episode in split_episodes(batch))
    limited, _ = tagged_model(1, 3)
    stop = StopTrainingOnMaxIterations(max_iterations=4)
    limited.learn(10_000, callback=stop)
    assert limited._n_updates == 4


def test_same_seed_same_run() -> None:
    runs = []
    for _ in range(2):
        model, _ = tagged_model(3, 5, seed=7)
        model.learn(300)
        runs.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().numpy())
    assert np.array_equal(runs[0], runs[1])
    other, _ = tagged_model(3, 5, seed=8)
    other.learn(300)
    assert not np.array_equal(runs[0], th.nn.utils.parameters_to_vector(other.policy.parameters()).detach().numpy())


def test_save_load_round_trip_and_continue(tmp_path) -> None:
    model, tagged = tagged_model(2, 4, gae_lambda=0.9, target_kl=0.02)
    model.learn(200)
    path = tmp_path / "episodic_trpo.zip"
    model.save(path)
    loaded = EpisodicTRPO.load(path, env=model.get_env())
    assert (loaded.n_episodes, loaded.gae_lambda, loaded.target_kl, loaded.batch_size) == (4, 0.9, 0.02, 16)
    assert loaded._n_episodes_seen == model._n_episodes_seen and loaded._n_updates == model._n_updates
    observations = np.random.default_rng(0).normal(size=(5, 3))
    assert np.array_equal(
        loaded.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )
    assert th.equal(loaded.policy.log_std, model.policy.log_std)  # the fixed std (a buffer) is saved
    updates = loaded._n_updates
    recorder = BatchRecorder(tagged)
    loaded.learn(200, callback=recorder, reset_num_timesteps=False)
    assert loaded._n_updates > updates and all(len(split_episodes(b)) == 4 for b in recorder.batches)
    with pytest.raises(ValueError, match="n_episodes"):
        EpisodicTRPO.load(path, env=model.get_env(), custom_objects={"n_episodes": 0})


def test_bad_input_is_refused_before_the_environment_is_built() -> None:
    with pytest.raises(ValueError, match="n_episodes"):
        EpisodicTRPO("MlpPolicy", "NoSuchEnv-v0", n_episodes=0)
    with pytest.raises(ValueError, match="gae_lambda"):
        EpisodicTRPO("MlpPolicy", "NoSuchEnv-v0", gae_lambda=2.0)
    with pytest.raises(ValueError, match="target_kl"):
        EpisodicTRPO("MlpPolicy", "NoSuchEnv-v0", target_kl=0.0)
    with pytest.raises(ValueError, match="continuous"):
        EpisodicTRPO("MlpPolicy", "CartPole-v1")

    class DiscreteObservations(gym.Env):
        observation_space = spaces.Discrete(3)
        action_space = spaces.Box(-1, 1, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return 0, {}

        def step(self, action):
            return 0, 0.0, True, False, {}

    with pytest.raises(ValueError, match="array observations"):
        EpisodicTRPO("MlpPolicy", DiscreteObservations())


def test_normalised_rewards_are_said_to_reach_the_batch_statistics() -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(NativeVecEnv(Tagged(3)), norm_obs=False, norm_reward=True)
    model = EpisodicTRPO("LinearActorCriticPolicy", env, n_episodes=4, batch_size=16, policy_kwargs=POLICY_KWARGS)
    with pytest.warns(UserWarning, match="norm_reward=True"):
        model.learn(30)


def test_the_padded_diagnostic_lays_episodes_out_as_the_original_did() -> None:
    """benchmarks/trpo_original_check.py: every episode in a slot of `horizon` rows, its last row repeated, zeros."""
    from benchmarks.trpo_original_check import padded_trpo_class

    padded_class = padded_trpo_class()
    padded_class.horizon = TIME_LIMIT
    tagged = Tagged(3)
    env = NativeVecEnv(tagged)
    env.seed(0)
    model = padded_class("LinearActorCriticPolicy", env, n_episodes=6, batch_size=16, policy_kwargs=POLICY_KWARGS, seed=0)
    captured = []

    class Capture(BaseCallback):
        def _on_rollout_end(self) -> None:
            batch = self.locals["batch"]
            real = EpisodicTRPO._episodes_buffer(self.model, batch)  # the unpadded rows of the same batch
            names = ("observations", "actions", "log_probs", "advantages", "returns", "rewards", "values", "episode_starts")
            arrays = [
                {name: getattr(buffer, name)[:, 0].copy() for name in names} for buffer in (real, self.model.rollout_buffer)
            ]
            captured.append((batch.lengths.copy(), *arrays))

        def _on_step(self) -> bool:
            return True

    model.learn(100, callback=Capture())
    lengths, real, padded = captured[0]
    assert len(padded["observations"]) == 6 * TIME_LIMIT
    starts = np.cumsum(lengths) - lengths
    for episode, (start, length) in enumerate(zip(starts, lengths, strict=True)):
        rows = slice(episode * TIME_LIMIT, episode * TIME_LIMIT + length)
        pad = slice(episode * TIME_LIMIT + length, (episode + 1) * TIME_LIMIT)
        for name in ("observations", "actions", "log_probs", "advantages", "returns", "rewards"):
            assert np.array_equal(padded[name][rows], real[name][start : start + length])
        last = start + length - 1
        assert (padded["observations"][pad] == real["observations"][last]).all()
        assert (padded["actions"][pad] == real["actions"][last]).all()
        assert (padded["log_probs"][pad] == real["log_probs"][last]).all()
        for name in ("advantages", "returns", "rewards", "values"):
            assert (padded[name][pad] == 0).all()
        assert padded["episode_starts"][episode * TIME_LIMIT] == 1 and padded["episode_starts"][rows][1:].sum() == 0
    assert any(length < TIME_LIMIT for length in lengths)  # some episodes were padded
