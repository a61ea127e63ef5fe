"""
Collection of exactly ``n`` complete episodes from a vectorised environment, shared by every algorithm of the package
whose batches are episodes (:class:`~sb3_po2pe.common.episodic_algorithm.EpisodicAlgorithm`: PO²PE, POIS; and
:class:`~sb3_po2pe.episodic_trpo.EpisodicTRPO`).

:class:`EpisodeCollection` is a mixin for SB3 on-policy algorithms: it runs the loop that feeds an
:class:`~sb3_po2pe.common.memory.EpisodeCollector` (the first ``n`` episodes to begin, over several environments),
with the resets that
keep episodes begun under older parameters out of a batch, the checks for non-finite values (from ``reset()`` and
``step()``) and endless episodes, and SB3's episode statistics (of the batch's episodes only). How actions are drawn is
the algorithm's: it passes an action sampler.
"""

import math
from typing import Any, Callable

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.patch_gym import _patch_env

from sb3_po2pe.common.memory import Batch, EpisodeCollector
from sb3_po2pe.common.policies import integer_actions
from sb3_po2pe.common.vec_env import ShallowInfoDummyVecEnv

#: default longest episode (steps) before learn() stops, unless the environments' time limit is longer
DEFAULT_MAX_EPISODE_LENGTH = 10_000

#: ``sample(observations, step) -> actions``: the flat, unclipped actions ``(n_envs, A)`` for the observations of a
#: vector step (``step`` counts the vector steps of the batch from 0)
ActionSampler = Callable[[np.ndarray, int], np.ndarray]


class EpisodeCollection:
    """
    Mixin of an SB3 :class:`~stable_baselines3.common.on_policy_algorithm.OnPolicyAlgorithm` (put it first among the
    bases) whose batches are exactly ``n`` complete episodes.

    The algorithm calls :meth:`_init_episode_collection` in its constructor, :meth:`_setup_episode_collection` in
    ``_setup_learn`` and :meth:`_collect_episodes` in ``collect_rollouts``. The mixin keeps ``_needs_reset`` (the
    environments may be mid-episode: reset them before the next batch) up to date through ``set_random_seed`` and
    ``set_env``, wraps a plain environment in a :class:`~sb3_po2pe.common.vec_env.ShallowInfoDummyVecEnv`, and logs
    the statistics of a batch (:meth:`_record_batch`, with the count ``_n_episodes_seen`` the algorithm keeps).
    """

    # provided by OnPolicyAlgorithm
    num_timesteps: int
    _last_obs: Any
    _last_episode_starts: Any
    action_space: spaces.Space
    policy: Any
    logger: Any
    _update_info_buffer: Callable[..., None]

    def _init_episode_collection(self, max_episode_length: int | None) -> None:
        """
        :param max_episode_length: an episode still owed that has not ended after this many steps stops ``learn()``
            with a ``ValueError`` (None: see :meth:`_max_episode_length`)
        """
        self.max_episode_length = max_episode_length
        self._n_episodes_seen = 0  # episodes that entered a batch, across learn() calls
        self._needs_reset = True  # the environments may be mid-episode: reset them before the next batch
        self._episode_length_limit: int | None = None
        self._last_batch: Batch | None = None

    @property
    def last_batch(self) -> Batch | None:
        """The batch collected last (the episodes the current iteration learns from), None before the first."""
        return self._last_batch

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's ``set_random_seed``; with a seed, the environments are also reset before the next batch."""
        super().set_random_seed(seed)  # type: ignore[misc]
        if seed is not None:
            self._needs_reset = True

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's ``set_env``; the new environments are reset before the next batch in any case."""
        super().set_env(env, force_reset)  # type: ignore[misc]
        self._needs_reset = True

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        """SB3's wrapping (Monitor, then a single-env VecEnv), with infos copied shallowly, not deeply."""
        if not isinstance(env, VecEnv):
            env = _patch_env(env)
            if not is_wrapped(env, Monitor) and monitor_wrapper:
                env = Monitor(env)
            wrapped = env
            env = ShallowInfoDummyVecEnv([lambda: wrapped])
        return OnPolicyAlgorithm._wrap_env(env, verbose, monitor_wrapper)

    def _setup_episode_collection(self, env: VecEnv, was_reset: bool, collector: EpisodeCollector | None) -> bool:
        """
        Called by ``_setup_learn`` after SB3's own set-up.

        :param env: the training environment
        :param was_reset: SB3's ``_setup_learn`` has just reset the environments
        :param collector: the algorithm's collector
        :return: whether the collector must be rebuilt (there is none, or it was made for another number of envs)
        """
        if was_reset:
            self._needs_reset = False  # SB3 has just reset the environments
        self._episode_length_limit = self._max_episode_length(env)
        return collector is None or collector.n_envs != env.num_envs

    def _max_episode_length(self, env: VecEnv) -> int:
        """``max_episode_length``, or by default 10 000 steps or the environments' own time limit if longer."""
        if self.max_episode_length is not None:
            return int(self.max_episode_length)
        try:
            limits = [getattr(spec, "max_episode_steps", None) for spec in env.get_attr("spec")]
        except Exception:  # pragma: no cover - VecEnvs that cannot report their specs
            limits = []
        return max([DEFAULT_MAX_EPISODE_LENGTH, *(int(limit) for limit in limits if limit is not None)])

    def _collect_episodes(
        self, env: VecEnv, callback: BaseCallback, collector: EpisodeCollector, sample_actions: ActionSampler
    ) -> bool:
        """
        Run the environments until ``collector`` holds its ``n_episodes`` complete episodes (read them with
        ``collector.batch(...)``).

        The environments are reset first unless every one of them has just started an episode: episodes begun
        under older parameters, or left unfinished by an interrupted batch (an exception, a callback that stopped
        the collection), never enter a batch. The sampled actions are stored flat and unclipped; what is sent to
        the environment is clipped to the action bounds and shaped like the action space. A vector step costs
        the same few array operations whatever the number of environments. ``callback.on_rollout_start`` and
        ``on_step`` are called here; ``on_rollout_end`` is the caller's, once it has used the batch.

        :param env: the training environment
        :param callback: called once per vectorised step
        :param collector: the episode collector
        :param sample_actions: the algorithm's action sampler (see :data:`ActionSampler`)
        :return: False if a callback stopped the collection
        """
        assert self._last_obs is not None, "No previous observation was provided"
        assert isinstance(self.action_space, spaces.Box)
        self.policy.set_training_mode(False)
        if self._needs_reset:
            self._last_obs = env.reset()
            self._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
        self._needs_reset = True  # until the batch is complete: if it is cut short, the next one starts afresh
        self._check_reset_observations(env, self._last_obs)
        collector.reset(self._episode_length_limit)

        low, high = self.action_space.low.reshape(-1), self.action_space.high.reshape(-1)
        env_action_shape = (env.num_envs, *self.action_space.shape)
        flat_actions = len(self.action_space.shape) == 1
        integer = bool(np.issubdtype(self.action_space.dtype, np.integer))  # rounded for the env, stored as sampled
        callback.on_rollout_start()

        n_steps = 0
        dones = np.ones(env.num_envs, dtype=bool)
        while not collector.done:
            actions = sample_actions(self._last_obs, n_steps)
            clipped_actions = np.minimum(np.maximum(actions, low), high)
            if integer:
                clipped_actions = integer_actions(clipped_actions, self.action_space)
            new_obs, rewards, dones, infos = env.step(
                clipped_actions if flat_actions else clipped_actions.reshape(env_action_shape)
            )
            self.num_timesteps += env.num_envs
            if not math.isfinite(rewards.sum() + new_obs.sum()):  # type: ignore[union-attr]
                self._report_non_finite(env, new_obs, rewards, dones, collector)  # type: ignore[arg-type]
            collector.add(self._last_obs, actions, rewards, dones)

            callback.update_locals(locals())
            if not callback.on_step():
                self._last_obs = new_obs
                self._last_episode_starts = dones
                return False
            n_steps += 1
            if np.count_nonzero(dones):
                ended = np.flatnonzero(dones)
                self._on_episodes_end(env, collector, ended)
                kept = collector.end_episodes(dones)
                if len(kept):  # SB3's episode statistics (rollout/ep_*_mean): the episodes of the batch only
                    self._update_info_buffer([infos[i] for i in kept], np.ones(len(kept), dtype=bool))
            self._last_obs = new_obs
            self._last_episode_starts = dones
            if collector.n_steps >= (collector.deadline or math.inf):
                self._report_endless_episode(env, collector)
        self._needs_reset = not dones.all()  # the environments mid-episode are reset before the next batch
        return True

    def _record_batch(self, batch: Batch) -> None:
        """Log the statistics of the batch just collected (the thesis plots ``rollout/batch_return_mean``)."""
        self.logger.record("rollout/batch_return_mean", float(np.mean(batch.episode_rewards)))
        self.logger.record("rollout/batch_return_std", float(np.std(batch.episode_rewards)))
        self.logger.record("rollout/batch_len_mean", float(np.mean(batch.lengths)))
        self.logger.record("time/episodes", self._n_episodes_seen)

    def _env_name(self, env: VecEnv, index: int) -> str:
        try:
            spec = env.get_attr("spec", [index])[0]
            return spec.id if spec is not None else type(env.get_attr("unwrapped", [index])[0]).__name__
        except Exception:  # pragma: no cover - exotic VecEnvs
            return "?"

    def _on_episodes_end(self, env: VecEnv, collector: EpisodeCollector, ended: np.ndarray) -> None:
        """
        Called when the environments ``ended`` have just ended an episode, before the collector closes it (its
        :meth:`~sb3_po2pe.common.memory.EpisodeCollector.ending_returns` gives the returns): a subclass may refuse
        the episodes at once instead of after a whole batch. Nothing by default.
        """

    def _check_reset_observations(self, env: VecEnv, observations: np.ndarray) -> None:
        """
        Raise a ``ValueError`` naming the environment whose first observation of the batch (from ``reset()``) holds
        NaN or inf, before any action is taken from it (the observations of ``step`` are checked as they arrive).
        """
        if math.isfinite(observations.sum()):
            return
        bad = _non_finite_rows(observations)
        if len(bad):
            idx = int(bad[0])
            raise ValueError(
                f"env: environment {self._env_name(env, idx)!r} (index {idx} of the VecEnv) returned an observation with "
                f"NaN or inf from reset(), before the first step of its episode (total timesteps {self.num_timesteps})"
            )

    def _report_non_finite(
        self, env: VecEnv, new_obs: np.ndarray, rewards: np.ndarray, dones: np.ndarray, collector: EpisodeCollector
    ) -> None:
        bad_reward = np.flatnonzero(~np.isfinite(rewards))
        bad_obs = _non_finite_rows(new_obs)
        if not len(bad_reward) and not len(bad_obs):
            return  # the quick check overflowed on large but finite values
        idx = int(bad_reward[0]) if len(bad_reward) else int(bad_obs[0])
        prefix = f"env: environment {self._env_name(env, idx)!r} (index {idx} of the VecEnv) returned "
        step = collector.n_steps - int(collector.episode_start[idx]) + 1
        suffix = f" at step {step} of its episode (total timesteps {self.num_timesteps})"
        if not len(bad_reward):
            if dones[idx]:  # the VecEnv reset the environment at the end of its episode: that is the observation's origin
                raise ValueError(
                    prefix + "an observation with NaN or inf from reset(), the first of its next episode, after step "
                    f"{step} of its episode (total timesteps {self.num_timesteps})"
                )
            raise ValueError(prefix + "an observation with NaN or inf" + suffix)
        reward = float(rewards[idx])
        if not (math.isinf(reward) and rewards.dtype == np.float32):
            raise ValueError(prefix + f"a non-finite reward {reward!r}" + suffix)
        raw = _monitor_last_reward(env, idx)
        if raw is not None and math.isfinite(raw):
            what = f"a reward of {raw!r}, beyond the float32 range (±3.4e38), which overflowed to {reward!r} in the VecEnv"
        else:
            what = (
                f"a reward that is {reward!r} in the VecEnv's float32 rewards (an infinite reward, or a finite one beyond "
                "the float32 range ±3.4e38 that overflowed when SB3's VecEnv stored it)"
            )
        raise ValueError(prefix + what + suffix + "; rescale the rewards")

    def _report_endless_episode(self, env: VecEnv, collector: EpisodeCollector) -> None:
        idx = collector.oldest
        length = collector.n_steps - int(collector.episode_start[idx])
        raise ValueError(
            f"env: an episode of environment {self._env_name(env, idx)!r} (index {idx} of the VecEnv) has run {length} "
            f"steps without ending (max_episode_length={self._episode_length_limit}). {type(self).__name__} learns from "
            "complete episodes and never cuts one short: bound the episodes with a time limit "
            "(gymnasium.wrappers.TimeLimit, or gym.make(..., max_episode_steps=...)), or raise max_episode_length "
            "if they really are that long"
        )


def _non_finite_rows(observations: np.ndarray) -> np.ndarray:
    """The environments (rows of a vector of observations) whose observation holds NaN or inf."""
    return np.flatnonzero(~np.isfinite(observations.reshape(len(observations), -1)).all(axis=1))


def _monitor_last_reward(env: VecEnv, index: int) -> float | None:
    """The last raw reward the ``Monitor`` of environment ``index`` recorded, if there is one."""
    try:
        rewards = env.get_attr("rewards", [index])[0]
        return float(rewards[-1]) if isinstance(rewards, list) and rewards else None
    except Exception:
        return None
