"""
sb3-contrib's TRPO whose batches are exactly ``n`` complete episodes, as the thesis's TRPO baseline was run (the
authors' TRPO updated after every batch of n episodes of a horizon-H task).
"""

import warnings
from typing import Any, ClassVar, TypeVar, Union

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import TRPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize

from sb3_po2pe.common.episode_collection import EpisodeCollection
from sb3_po2pe.common.memory import Batch, EpisodeCollector
from sb3_po2pe.common.validation import check_integer, check_real
from sb3_po2pe.episodic_trpo.advantages import episodic_advantages
from sb3_po2pe.zoo.policies import LinearActorCriticPolicy

SelfEpisodicTRPO = TypeVar("SelfEpisodicTRPO", bound="EpisodicTRPO")


class EpisodicTRPO(EpisodeCollection, TRPO):
    """
    Trust Region Policy Optimization (sb3-contrib's :class:`~sb3_contrib.TRPO`) on batches of exactly ``n_episodes``
    complete episodes.

    SB3's TRPO collects a fixed ``n_steps`` per environment, so a batch holds as many short episodes as fit (and the
    pieces of unfinished ones, bootstrapped by the critic). Here every iteration collects ``n_episodes`` complete
    episodes with the current policy, as the package's PO²PE and POIS do (the same collector: the first n episodes to
    begin over several environments, episodes begun under older parameters discarded), puts exactly their steps into a
    :class:`~stable_baselines3.common.buffers.RolloutBuffer` of that size, and runs TRPO's update on it unchanged.

    Advantages are GAE within each episode with the value after its last step taken as 0
    (:func:`~sb3_po2pe.episodic_trpo.advantages.episodic_advantages`): an episode cut by a time limit is not
    bootstrapped (SB3 bootstraps truncated episodes; here the horizon is part of the task). With the defaults
    ``gamma = gae_lambda = 1`` the advantage is the return-to-go minus the critic's value.

    Continuous (``Box``) actions and array observations only; no gSDE. Every other parameter is sb3-contrib's TRPO's,
    with its defaults.

    :param policy: the policy (``"MlpPolicy"``, ``"LinearActorCriticPolicy"`` — the thesis's fixed-std linear actor
        with an MLP critic, :class:`~sb3_po2pe.zoo.policies.LinearActorCriticPolicy` — or an ``ActorCriticPolicy``
        subclass)
    :param env: the environment (a Gymnasium id, an env or a VecEnv)
    :param n_episodes: n, complete episodes per batch (one TRPO update each)
    :param learning_rate: learning rate of the critic's optimiser
    :param batch_size: minibatch size of the critic's updates
    :param gamma: discount factor
    :param cg_max_steps: maximum number of conjugate-gradient steps
    :param cg_damping: damping of the Fisher-vector product
    :param line_search_shrinking_factor: step reduction of the backtracking line search
    :param line_search_max_iter: maximum number of line-search steps
    :param n_critic_updates: critic epochs per policy update (0: the critic keeps its initial weights; TRPO then logs
        ``train/value_loss`` as nan, the mean of no loss)
    :param gae_lambda: λ of the generalised advantage estimator
    :param normalize_advantage: standardise the advantages of a batch
    :param target_kl: the trust region: maximum mean KL divergence between consecutive policies (the thesis's
        "Max KL")
    :param sub_sampling_factor: use every k-th step of a batch for the policy update
    :param max_episode_length: an episode that has not ended after this many steps stops ``learn()`` with a
        ``ValueError`` (episodes are never cut short; bound them with a ``TimeLimit``). None: 10 000, or the
        environments' ``spec.max_episode_steps`` if that is longer
    :param stats_window_size: window of the ``rollout/ep_*_mean`` statistics
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param policy_kwargs: keyword arguments of the policy
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device
    :param _init_setup_model: build the policy at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {  # type: ignore[misc]
        **TRPO.policy_aliases,
        "LinearActorCriticPolicy": LinearActorCriticPolicy,
    }
    policy: ActorCriticPolicy

    def __init__(
        self,
        policy: Union[str, type[ActorCriticPolicy]],
        env: Union[GymEnv, str],
        n_episodes: int = 100,
        learning_rate: Union[float, Schedule] = 1e-3,
        batch_size: int = 128,
        gamma: float = 1.0,
        cg_max_steps: int = 15,
        cg_damping: float = 0.1,
        line_search_shrinking_factor: float = 0.8,
        line_search_max_iter: int = 10,
        n_critic_updates: int = 10,
        gae_lambda: float = 1.0,
        normalize_advantage: bool = True,
        target_kl: float = 0.01,
        sub_sampling_factor: int = 1,
        max_episode_length: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: Union[th.device, str] = "auto",
        _init_setup_model: bool = True,
    ):
        # Bad input fails here, before the environment is built.
        check_episodic_trpo_hyperparameters(
            n_episodes=n_episodes,
            gamma=gamma,
            gae_lambda=gae_lambda,
            target_kl=target_kl,
            batch_size=batch_size,
            cg_max_steps=cg_max_steps,
            n_critic_updates=n_critic_updates,
            sub_sampling_factor=sub_sampling_factor,
            max_episode_length=max_episode_length,
        )
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=1,  # unused: a batch is n complete episodes, its buffer is made to measure
            batch_size=1,  # set below: TRPO checks it against the fixed rollout
            gamma=gamma,
            cg_max_steps=cg_max_steps,
            cg_damping=cg_damping,
            line_search_shrinking_factor=line_search_shrinking_factor,
            line_search_max_iter=line_search_max_iter,
            n_critic_updates=n_critic_updates,
            gae_lambda=gae_lambda,
            use_sde=False,
            normalize_advantage=False,  # set below: TRPO checks it against the fixed rollout
            target_kl=target_kl,
            sub_sampling_factor=sub_sampling_factor,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        action_space = getattr(self, "action_space", None)  # absent when load() builds the model without env
        if action_space is not None and not isinstance(action_space, spaces.Box):
            raise ValueError(f"env: EpisodicTRPO needs a continuous action space (gymnasium.spaces.Box), got {action_space}")
        observation_space = getattr(self, "observation_space", None)
        if observation_space is not None and not isinstance(observation_space, spaces.Box):
            raise ValueError(f"env: EpisodicTRPO needs array observations (gymnasium.spaces.Box), got {observation_space}")
        self.n_episodes = int(n_episodes)
        self.batch_size = batch_size
        self.normalize_advantage = normalize_advantage
        self._init_episode_collection(max_episode_length)
        self._collector: EpisodeCollector | None = None
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        self._check_hyperparameters()  # also after load(), which restores the attributes and then calls this
        super()._setup_model()  # the policy, and a one-step rollout buffer that the first batch replaces
        self._collector = EpisodeCollector(self.n_episodes, self.n_envs, self.gamma)

    def _check_hyperparameters(self) -> None:
        """Raise a ``ValueError`` naming the first bad hyper-parameter (at construction and after ``load()``)."""
        check_episodic_trpo_hyperparameters(
            n_episodes=self.n_episodes,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            target_kl=self.target_kl,
            batch_size=self.batch_size,
            cg_max_steps=self.cg_max_steps,
            n_critic_updates=self.n_critic_updates,
            sub_sampling_factor=self.sub_sampling_factor,
            max_episode_length=self.max_episode_length,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_collector", "_last_batch"]

    # -----------------------------------------------------------------------------------------------
    # Collection: exactly n complete episodes, then a rollout buffer of exactly their steps
    # -----------------------------------------------------------------------------------------------
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        reset_env = reset_num_timesteps or self._last_obs is None
        total_timesteps, callback = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        assert self.env is not None
        vec_normalize = unwrap_vec_normalize(self.env)
        if vec_normalize is not None and vec_normalize.norm_reward:
            warnings.warn(
                "env: VecNormalize(norm_reward=True): EpisodicTRPO learns from the normalised rewards (as TRPO does), "
                "so rollout/batch_return_mean and last_batch hold normalised returns; rollout/ep_rew_mean (the Monitor's) "
                "holds the task's",
                stacklevel=3,
            )
        if self._setup_episode_collection(self.env, reset_env, self._collector):
            self._collector = EpisodeCollector(self.n_episodes, self.env.num_envs, self.gamma)
        return total_timesteps, callback

    def _sample_actions(self, observations: np.ndarray, step: int) -> np.ndarray:
        """The policy's stochastic actions (flat, unclipped) for one vector step, drawn with torch's generator."""
        with th.no_grad():
            distribution = self.policy.get_distribution(obs_as_tensor(observations, self.device))
            actions = distribution.get_actions()
        return actions.cpu().numpy().reshape(len(observations), -1).astype(np.float64)

    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int = 0,
    ) -> bool:
        """
        Collect exactly ``n_episodes`` complete episodes with the current policy
        (:meth:`~sb3_po2pe.common.episode_collection.EpisodeCollection._collect_episodes`) and make
        ``self.rollout_buffer`` a buffer of exactly their steps, with the policy's log-probabilities, the critic's
        values, and the advantages and value targets of :func:`~sb3_po2pe.episodic_trpo.advantages.episodic_advantages`.

        :param env: the training environment
        :param callback: called once per vectorised step
        :param rollout_buffer: unused (replaced by the new batch's buffer)
        :param n_rollout_steps: unused (batches are counted in episodes)
        :return: False if a callback stopped the collection
        """
        assert self._collector is not None
        if not self._collect_episodes(env, callback, self._collector, self._sample_actions):
            return False
        batch = self._collector.batch(np.zeros(0), np.zeros(0))
        if self.normalize_advantage and batch.n_steps < 2:
            raise ValueError(
                f"n_episodes: a batch of {batch.n_episodes} episode(s) held {batch.n_steps} step; normalize_advantage=True "
                "needs at least 2 steps a batch (raise n_episodes or set normalize_advantage=False)"
            )
        self.rollout_buffer = self._episodes_buffer(batch)
        self._last_batch = batch
        self._n_episodes_seen += batch.n_episodes
        self._record_batch(batch)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _episodes_buffer(self, batch: Batch) -> RolloutBuffer:
        """A full :class:`RolloutBuffer` (one environment, ``batch.n_steps`` steps) holding the batch's episodes."""
        assert self.observation_space.shape is not None
        buffer = RolloutBuffer(
            batch.n_steps,
            self.observation_space,
            self.action_space,
            device=self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=1,
        )
        observations = batch.observations.reshape(batch.n_steps, *self.observation_space.shape)
        with th.no_grad():
            values, log_probs, _ = self.policy.evaluate_actions(
                obs_as_tensor(observations, self.device), th.as_tensor(batch.actions, dtype=th.float32, device=self.device)
            )
        values_np = values.flatten().cpu().numpy().astype(np.float64)
        assert batch.rewards is not None
        advantages, returns = episodic_advantages(batch.rewards, values_np, batch.lengths, self.gamma, self.gae_lambda)
        starts = np.zeros(batch.n_steps)
        starts[np.cumsum(batch.lengths) - batch.lengths] = 1.0
        buffer.observations[:, 0] = observations
        buffer.actions[:, 0] = batch.actions
        buffer.rewards[:, 0] = batch.rewards
        buffer.episode_starts[:, 0] = starts
        buffer.values[:, 0] = values_np
        buffer.log_probs[:, 0] = log_probs.cpu().numpy()
        buffer.advantages[:, 0] = advantages
        buffer.returns[:, 0] = returns
        buffer.pos, buffer.full = batch.n_steps, True
        return buffer

    def learn(  # type: ignore[override]
        self: SelfEpisodicTRPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "EpisodicTRPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfEpisodicTRPO:
        """
        Learn for at least ``total_timesteps`` environment steps (SB3's on-policy loop: collect a batch, log, update).
        A batch is never cut short: the run stops after the batch that reaches ``total_timesteps``, so it may
        overshoot by up to one batch.
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


def check_episodic_trpo_hyperparameters(
    *,
    n_episodes: Any,
    gamma: Any,
    gae_lambda: Any,
    target_kl: Any,
    batch_size: Any,
    cg_max_steps: Any,
    n_critic_updates: Any,
    sub_sampling_factor: Any,
    max_episode_length: Any,
) -> None:
    """Raise a ``ValueError`` naming the first bad hyper-parameter of :class:`EpisodicTRPO`."""
    check_integer("n_episodes", n_episodes, 1)
    if not 0.0 < check_real("gamma", gamma) <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma!r}")
    if not 0.0 <= check_real("gae_lambda", gae_lambda) <= 1.0:
        raise ValueError(f"gae_lambda must lie in [0, 1], got {gae_lambda!r}")
    if not check_real("target_kl", target_kl) > 0.0:
        raise ValueError(f"target_kl must be > 0 (the trust region), got {target_kl!r}")
    check_integer("batch_size", batch_size, 1)
    check_integer("cg_max_steps", cg_max_steps, 1)
    check_integer("n_critic_updates", n_critic_updates, 0)
    check_integer("sub_sampling_factor", sub_sampling_factor, 1)
    if max_episode_length is not None:
        check_integer("max_episode_length", max_episode_length, 1)
