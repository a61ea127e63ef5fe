"""
The machinery shared by the package's importance-sampling algorithms (PO²PE, POIS): an SB3 on-policy algorithm
whose iterations are batches of exactly ``n_episodes`` complete episodes collected with a Gaussian policy.
"""

import inspect
import io
import pathlib
import warnings
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, TypeVar, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from sb3_po2pe.common.callbacks import BatchProgressBarCallback
from sb3_po2pe.common.episode_collection import DEFAULT_MAX_EPISODE_LENGTH, EpisodeCollection
from sb3_po2pe.common.importance_sampling import LOG_FLOAT32_MAX, gaussian_kl
from sb3_po2pe.common.memory import Batch, BatchLayout, BatchMemory, EpisodeCollector, memory_mismatches
from sb3_po2pe.common.model_zip import SAVED_BY, check_zip_origin, saved_by
from sb3_po2pe.common.policies import (
    GaussianPolicy,
    LinearPolicy,
    MlpPolicy,
    check_policy_kwargs,
    float64_copy,
)
from sb3_po2pe.common.validation import check_integer, check_real

SelfEpisodicAlgorithm = TypeVar("SelfEpisodicAlgorithm", bound="EpisodicAlgorithm")

_NOISE_BLOCK = 256
__all__ = ["DEFAULT_MAX_EPISODE_LENGTH", "EpisodicAlgorithm", "check_construction_arguments", "check_episodic_hyperparameters"]


class EpisodicAlgorithm(EpisodeCollection, OnPolicyAlgorithm):
    """
    Base class of the package's algorithms: each iteration collects exactly ``n_episodes`` complete episodes with
    the current Gaussian policy (:meth:`collect_rollouts`), then :meth:`train` updates the policy from them.

    Subclasses implement :meth:`train` (the offline optimisation; the batch just collected is ``self._last_batch``)
    and may override :meth:`_on_batch` (called with every complete batch, e.g. to store it in a memory) and
    :meth:`_check_hyperparameters` (called at construction and again after ``load()`` restored the attributes).

    Guarantees, for every subclass (``docs/reliability.md``): a batch holds only complete episodes begun under the
    current parameters, also after a ``learn()`` interrupted by an exception or a callback; the same seed (at
    construction or through :meth:`set_random_seed`) gives the same run; actions of any ``Box`` shape are sent to
    the environment in that shape and stored flat; an episode that does not end stops ``learn()`` with an error.

    :param policy: the policy model (``"LinearPolicy"``, ``"MlpPolicy"`` or a
        :class:`~sb3_po2pe.common.policies.GaussianPolicy` subclass)
    :param env: the environment (a Gymnasium id, an env or a VecEnv); continuous (``Box``) actions only
    :param n_episodes: n, complete episodes per batch
    :param gamma: discount of the returns
    :param max_episode_length: an episode that has not ended after this many steps stops ``learn()`` with a
        ``ValueError`` (episodes are never cut short: the horizon is part of the objective; bound them with a
        ``TimeLimit``). None: 10 000, or the environments' ``spec.max_episode_steps`` if that is longer
    :param stats_window_size: window of the ``rollout/ep_*_mean`` statistics
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param policy_kwargs: keyword arguments of the policy
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device of the policy (the offline optimisations run in float64 on CPU)
    :param _init_setup_model: build the policy at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {  # type: ignore[misc]
        "MlpPolicy": MlpPolicy,
        "LinearPolicy": LinearPolicy,
    }
    policy: GaussianPolicy  # type: ignore[assignment]
    rollout_buffer: EpisodeCollector  # type: ignore[assignment]

    def __init__(
        self,
        policy: Union[str, type[GaussianPolicy]],
        env: Union[GymEnv, str],
        n_episodes: int = 100,
        gamma: float = 1.0,
        max_episode_length: int | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: Union[th.device, str] = "cpu",
        _init_setup_model: bool = True,
    ):
        # Bad input fails here, before the environment is built.
        check_episodic_hyperparameters(
            n_episodes=n_episodes, gamma=gamma, max_episode_length=max_episode_length, policy_kwargs=policy_kwargs
        )
        super().__init__(
            policy,  # type: ignore[arg-type]
            env,
            learning_rate=0.0,  # unused: the algorithms choose their own step lengths
            n_steps=1,  # unused: batches are n complete episodes
            gamma=gamma,
            gae_lambda=1.0,
            ent_coef=0.0,
            vf_coef=0.0,
            max_grad_norm=0.0,
            use_sde=False,
            sde_sample_freq=-1,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            device=device,
            seed=seed,
            _init_setup_model=False,
            supported_action_spaces=None,  # checked below, with a clearer message
        )
        action_space = getattr(self, "action_space", None)  # absent when load() builds the model without env
        if action_space is not None and not isinstance(action_space, spaces.Box):
            name = type(self).__name__
            raise ValueError(f"env: {name} needs a continuous action space (gymnasium.spaces.Box), got {self.action_space}")
        self.n_episodes = int(n_episodes)
        self._init_episode_collection(max_episode_length)
        self._rng: np.random.Generator | None = None
        self._policy64: GaussianPolicy | None = None
        self._n_no_step = 0  # inner iterations whose optimisation did not move the policy
        self._warned_no_step = False
        self._warned_short_learn = False

    # -----------------------------------------------------------------------------------------------
    # Set-up, saving
    # -----------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self._check_hyperparameters()  # also after load(), which restores the attributes and then calls this
        self._setup_lr_schedule()
        restored_rng = self._rng  # load() restores the noise generator's state: keep it
        self.set_random_seed(self.seed)
        if restored_rng is not None:
            self._rng = restored_rng
        elif self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        self._policy64 = None  # rebuilt from the new policy when first needed
        if not isinstance(self.policy, GaussianPolicy):
            name = type(self).__name__
            raise ValueError(f"policy: {name} needs a GaussianPolicy (LinearPolicy, MlpPolicy), got {type(self.policy)}")
        self.rollout_buffer = EpisodeCollector(self.n_episodes, self.n_envs, self.gamma)

    def _check_hyperparameters(self) -> None:
        """
        Raise a ``ValueError`` naming the first bad hyper-parameter. Called by :meth:`_setup_model`, so at
        construction and again after ``load()`` has restored the saved attributes (or ``custom_objects``).
        Subclasses extend it with their own (:meth:`_hyperparameters` gives them by name).
        """
        check_episodic_hyperparameters(
            n_episodes=self.n_episodes,
            gamma=self.gamma,
            max_episode_length=self.max_episode_length,
            policy_kwargs=self.policy_kwargs,
        )

    def _hyperparameters(self) -> dict[str, Any]:
        """The current value of every constructor argument stored under its own name."""
        names = inspect.signature(type(self).__init__).parameters
        return {name: getattr(self, name) for name in names if name != "self" and hasattr(self, name)}

    def set_random_seed(self, seed: int | None = None) -> None:
        """
        Seed the pseudo-random generators (python, numpy, torch, the action space, the environments at their next
        reset, and the exploration noise): the run from here on is reproducible. The environments are reset
        before the next batch.

        :param seed: the seed (None: leave the generators as they are)
        """
        super().set_random_seed(seed)  # the mixin's: the environments are reset before the next batch
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def save(
        self,
        path: Union[str, pathlib.Path, io.BufferedIOBase],
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """SB3's ``save``; the zip also records the class and the package version that saved it (checked by ``load``)."""
        setattr(self, SAVED_BY, saved_by(self))
        super().save(path, exclude, include)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfEpisodicAlgorithm],
        path: Union[str, pathlib.Path, io.BufferedIOBase],
        env: GymEnv | None = None,
        device: Union[th.device, str] = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfEpisodicAlgorithm:
        """
        SB3's ``load``, for a zip this class saved (or one of its base classes): a zip of another algorithm (a PO2PE
        zip given to ``POIS.load``, an SB3 algorithm's zip) is refused before anything in it is deserialised, naming
        the class that saved it. The hyper-parameters are checked again once restored (:meth:`_check_hyperparameters`).
        """
        check_zip_origin(cls, EpisodicAlgorithm, path)
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_last_batch", "_policy64", "_warned_no_step", "_warned_short_learn"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy"], []

    # -----------------------------------------------------------------------------------------------
    # Parameters of the policy as flat float64 vectors
    # -----------------------------------------------------------------------------------------------
    def _behavioural_parameters(self) -> np.ndarray:
        """The policy's optimised parameters (:meth:`GaussianPolicy.optimised_parameters`) as a float64 vector."""
        return parameters_to_vector(self.policy.optimised_parameters()).detach().cpu().double().numpy().copy()

    def _behavioural_log_std(self) -> np.ndarray:
        return self.policy.log_std.detach().cpu().double().numpy().copy()

    def _set_behavioural_parameters(self, vector: np.ndarray) -> None:
        params = self.policy.optimised_parameters()
        with th.no_grad():
            vector_to_parameters(th.as_tensor(vector, dtype=params[0].dtype, device=self.device), params)

    def _float64_policy(self) -> GaussianPolicy:
        """A float64 CPU shadow of the policy, kept between iterations, with the policy's current state."""
        if self._policy64 is None:
            self._policy64 = float64_copy(self.policy)
        else:
            self._policy64.load_state_dict(self.policy.state_dict())
        return self._policy64

    def _mean_kl(
        self, observations: np.ndarray, params_p: np.ndarray, log_std_p: Any, params_q: np.ndarray, log_std_q: Any
    ) -> float:
        """Mean over ``observations`` of ``KL(π_p(.|s) || π_q(.|s))``: the step in policy space."""
        policy64 = self._float64_policy()
        obs = th.as_tensor(observations)
        with th.no_grad():
            mean_p = policy64.mean_actions_at(th.as_tensor(params_p, dtype=th.float64), obs)
            mean_q = policy64.mean_actions_at(th.as_tensor(params_q, dtype=th.float64), obs)
            kl = gaussian_kl(mean_p, th.as_tensor(log_std_p), mean_q, th.as_tensor(log_std_q))
        return float(kl.mean())

    # -----------------------------------------------------------------------------------------------
    # Collection: exactly n complete episodes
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
            raise ValueError(
                "env: VecNormalize(norm_reward=True) rescales rewards from batch to batch, which breaks the importance "
                "weights across batches; use norm_reward=False"
            )
        if self._batches_in_memory() > 1 and vec_normalize is not None and vec_normalize.norm_obs and vec_normalize.training:
            warnings.warn(
                "env: VecNormalize(norm_obs=True) updates its statistics while training, so with capacity > 1 the "
                "memory's older batches hold observations normalised with other statistics than the newest one's, "
                "which biases the importance weights across the memory. Freeze the statistics after a warm-up "
                "(env.training = False) or use capacity=1.",
                stacklevel=3,
            )
        if self._setup_episode_collection(self.env, reset_env, self.rollout_buffer):
            self.rollout_buffer = EpisodeCollector(self.n_episodes, self.env.num_envs, self.gamma)
        return total_timesteps, callback

    def _batches_in_memory(self) -> int:
        """How many batches the optimisation weighs together (1: only the newest; PO²PE: its ``capacity``)."""
        return 1

    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: EpisodeCollector,
        n_rollout_steps: int = 0,
    ) -> bool:
        """
        Collect exactly ``n_episodes`` complete episodes with the current policy, keep them as ``self._last_batch``
        (with the policy's parameters) and pass them to :meth:`_on_batch`. The loop, its resets and checks are
        :meth:`~sb3_po2pe.common.episode_collection.EpisodeCollection._collect_episodes`; the actions are the
        policy's mean plus Gaussian noise drawn in blocks from the model's own generator.

        :param env: the training environment
        :param callback: called once per vectorised step
        :param rollout_buffer: the episode collector
        :param n_rollout_steps: unused (batches are counted in episodes)
        :return: False if a callback stopped the collection
        """
        assert self._rng is not None and isinstance(self.action_space, spaces.Box)
        rng = self._rng
        mean_fn = self.policy.numpy_mean_fn()
        std = self._exploration_std()
        noise_shape = (_NOISE_BLOCK, env.num_envs, len(std))
        noise = [np.empty(noise_shape)]

        def sample_actions(observations: np.ndarray, step: int) -> np.ndarray:
            if step % _NOISE_BLOCK == 0:  # exploration noise drawn in blocks: one array op per step less
                noise[0] = std * rng.standard_normal(noise_shape)
            actions = mean_fn(observations)
            actions += noise[0][step % _NOISE_BLOCK]
            return actions

        if not self._collect_episodes(env, callback, rollout_buffer, sample_actions):
            return False
        batch = rollout_buffer.batch(self._behavioural_parameters(), self._behavioural_log_std())
        self._last_batch = batch
        self._n_episodes_seen += batch.n_episodes
        self._on_batch(batch)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _exploration_std(self) -> np.ndarray:
        """
        ``exp(log_std)`` of the policy; a ``ValueError`` if it is 0 or inf in float32 (a learnable std that ran away),
        where no action could be weighted (the densities would be NaN).
        """
        log_std = self._behavioural_log_std()
        if not (np.abs(log_std) < LOG_FLOAT32_MAX).all():
            raise ValueError(
                f"policy: the exploration std exp(log_std) is 0 or inf in float32 (log_std = {log_std.tolist()}), so "
                "no action can be weighted; a learnable std has run away: fix it (learn_std=False) or lower "
                "log_std_init"
            )
        return np.exp(log_std)

    def _on_batch(self, batch: Batch) -> None:
        """Called with every complete batch, before :meth:`train`. Nothing by default."""

    def _record_optimisation_outcome(self, moved: bool, likely_cause: str | None) -> None:
        """
        Log whether the offline optimisation of this iteration moved the policy (``train/no_step``) and how many
        iterations have not (``train/n_no_step``); when it has not and a ``likely_cause`` is given, warn (once per
        model) with it.
        """
        self._n_no_step += int(not moved)
        self.logger.record("train/no_step", int(not moved))
        self.logger.record("train/n_no_step", self._n_no_step)
        if not moved and likely_cause is not None and not self._warned_no_step:
            self._warned_no_step = True
            warnings.warn(
                f"{type(self).__name__}: the offline optimisation took no step at iteration {self._n_updates + 1}, so the "
                f"policy did not change (logged as train/no_step, counted in train/n_no_step). {likely_cause}",
                stacklevel=2,
            )

    def _large_observations(self) -> float | None:
        """The largest absolute observation of the last batch when it is large (> 1e3: normalising would help)."""
        if self._last_batch is None:
            return None
        scale = float(np.abs(self._last_batch.observations).max(initial=0.0))
        return scale if scale > 1e3 else None

    def _check_memory(self, memory: BatchMemory) -> None:
        """
        Raise a ``ValueError`` naming every field of every stored batch that does not fit this model (observation
        shape and dtype, action size, parameter-vector length, log-std size, batch size, internal consistency).
        """
        assert self.observation_space is not None
        layout = BatchLayout(
            n_episodes=self.n_episodes,
            observation_shape=tuple(self.observation_space.shape or ()),
            observation_dtype=np.dtype(self.observation_space.dtype),
            action_dim=len(self._behavioural_log_std()),
            n_parameters=len(self._behavioural_parameters()),
            gamma=self.gamma,
        )
        found = memory_mismatches(memory, layout)
        if found:
            raise ValueError("path: the memory does not belong to this model: " + "; ".join(found))

    # -----------------------------------------------------------------------------------------------
    # Learning loop
    # -----------------------------------------------------------------------------------------------
    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """SB3's callbacks, with a progress bar that knows that batches are never cut short."""
        if not progress_bar:
            return super()._init_callback(callback, progress_bar=False)
        if isinstance(callback, list):
            callback = CallbackList(callback)
        if not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        callback = CallbackList([callback, BatchProgressBarCallback()])
        callback.init_callback(self)
        return callback

    def _warn_short_learn(self, requested: int, collected: int) -> None:
        """Warn (once per model) that ``learn()`` asked for fewer steps than its first batch took."""
        if self._warned_short_learn:
            return
        self._warned_short_learn = True
        warnings.warn(
            f"total_timesteps: learn() asked for {requested} steps, fewer than one batch, which took {collected} "
            f"steps ({type(self).__name__} collects n_episodes={self.n_episodes} complete episodes per batch and "
            f"never cuts a batch short), so learn() ran {collected} steps. Ask for several batches' worth of steps, "
            "or lower n_episodes (this warning is given once per model).",
            stacklevel=4,
        )

    def learn(  # type: ignore[override]
        self: SelfEpisodicAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfEpisodicAlgorithm:
        """
        Learn for at least ``total_timesteps`` environment steps. A batch is never cut short: the run
        stops after the batch that reaches ``total_timesteps``, so it may overshoot by up to one batch (a
        ``total_timesteps`` below one batch gives one batch, with a warning once per model; the progress bar
        counts the steps really taken).
        Unlike SB3's on-policy loop, the logs of an iteration are written after its optimisation, so that
        each row holds the batch and the update it led to.
        """
        iteration = 0
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        assert self.env is not None
        start_timesteps = self.num_timesteps
        while self.num_timesteps < total_timesteps:
            continue_training = self.collect_rollouts(self.env, callback, self.rollout_buffer)
            if not continue_training:
                break
            iteration += 1
            if iteration == 1 and self.num_timesteps > total_timesteps:
                self._warn_short_learn(total_timesteps - start_timesteps, self.num_timesteps - start_timesteps)
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self.train()
            if log_interval is not None and iteration % log_interval == 0:
                self.dump_logs(self._n_updates)  # batches since the model was created, across learn() calls
        callback.on_training_end()
        return self


def check_episodic_hyperparameters(
    n_episodes: Any, gamma: Any, max_episode_length: Any, policy_kwargs: dict[str, Any] | None
) -> None:
    """Raise a ``ValueError`` naming the first bad hyper-parameter of :class:`EpisodicAlgorithm`."""
    check_integer("n_episodes", n_episodes, 1)
    if not 0.0 < check_real("gamma", gamma) <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma!r}")
    if max_episode_length is not None:
        check_integer("max_episode_length", max_episode_length, 1)
    check_policy_kwargs(policy_kwargs)


def check_construction_arguments(cls: type, check: Callable[..., None], **given: Any) -> None:
    """
    Raise the ``ValueError`` that constructing ``cls`` with the keyword arguments ``given`` would raise, without
    building anything: ``given`` over the defaults of ``cls``'s signature (other keys ignored), checked by
    :func:`check_episodic_hyperparameters` and by ``check``, the algorithm's own ``check_hyperparameters``.

    :param cls: an :class:`EpisodicAlgorithm` subclass
    :param check: its module's ``check_hyperparameters``
    :param given: keyword arguments of ``cls``
    """
    defaults = {
        name: parameter.default
        for name, parameter in inspect.signature(cls).parameters.items()
        if parameter.default is not inspect.Parameter.empty
    }
    values = {**defaults, **{key: value for key, value in given.items() if key in defaults}}
    check_episodic_hyperparameters(
        n_episodes=values["n_episodes"],
        gamma=values["gamma"],
        max_episode_length=values["max_episode_length"],
        policy_kwargs=values["policy_kwargs"],
    )
    check(**values)
