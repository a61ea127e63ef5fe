"""PO²PE: Policy Optimization via Optimal Policy Evaluation (thesis Algorithm 4.1) for Stable-Baselines3."""

import math
from typing import Any, ClassVar, TypeVar, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize
from stable_baselines3.common.vec_env.patch_gym import _patch_env
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from sb3_po2pe.common.importance_sampling import CONFIDENCE_FORMS, LOG_FLOAT32_MAX, effective_sample_size, gaussian_kl
from sb3_po2pe.common.memory import Batch, BatchMemory, EpisodeCollector
from sb3_po2pe.common.policies import GaussianPolicy
from sb3_po2pe.common.vec_env import ShallowInfoDummyVecEnv
from sb3_po2pe.po2pe.offline_optimisation import RenyiBoundObjective, float64_copy, optimise_offline
from sb3_po2pe.po2pe.policies import LinearPolicy, MlpPolicy

SelfPO2PE = TypeVar("SelfPO2PE", bound="PO2PE")

STEP_RULES = ("divergence", "bound")
_NOISE_BLOCK = 256


class PO2PE(OnPolicyAlgorithm):
    """
    Policy Optimization via Optimal Policy Evaluation (PO²PE).

    Each outer iteration fixes a *target* policy θ_i; each inner iteration collects ``n_episodes``
    complete episodes with the current *behavioural* policy, stores them in a FIFO memory of
    ``capacity`` batches, and moves the behavioural policy towards the minimum-variance behavioural
    policy for the target, by a normalised gradient step on an upper confidence bound of the α-moment
    of the importance-weighted ``h(R)`` (Theorem 4.4.1). After ``inner_iterations`` inner iterations the
    last behavioural policy becomes the next target. Thesis: "Policy Optimization via Optimal Policy
    Evaluation", Algorithm 4.1.

    :param policy: the policy model (``"LinearPolicy"``: the thesis's, ``"MlpPolicy"``, or a
        :class:`~sb3_po2pe.common.policies.GaussianPolicy` subclass)
    :param env: the environment (a Gymnasium id, an env or a VecEnv); continuous (``Box``) actions only
    :param n_episodes: n, complete episodes per batch
    :param capacity: C, batches kept in the memory (the mixture Φ of eq. 4.5 has C components once full;
        optimisation starts only once the memory is full, as in the original implementation)
    :param inner_iterations: J, inner (evaluation) iterations per outer (optimisation) iteration
    :param max_offline_iterations: gradient steps per inner iteration with ``step_rule="bound"``
    :param delta: δ in (0, 1), confidence of the bound; larger δ gives a smaller penalty
    :param alpha: α > 1, order of the moment (and of the Rényi divergence); 2 in the thesis
    :param power: β > 0, the objective is ``h = R^β`` (thesis §5.3; β = 1: ``h = Id``)
    :param shift_return: use ``R - min R`` (minimum over the memory) instead of ``R``, needed when
        returns can be negative
    :param penalization: add the confidence term of Theorem 4.4.1 to the moment estimate
    :param step_size: ε0 > 0, length of the normalised gradient step before halving
    :param step_rule: ``"divergence"`` (default, the reference behaviour): halve the step until
        ``log D <= max_log_divergence`` and the bound is finite, then take that single step;
        ``"bound"``: halve until the bound improves, for up to ``max_offline_iterations`` steps
    :param max_log_divergence: threshold on ``log D`` (the trajectory divergence of the confidence
        term) for ``step_rule="divergence"``; it defaults to log of the float32 maximum (≈ 88.72), the
        overflow that bounded every step of the original implementation: the effective trust region
    :param confidence: ``"cantelli"`` (default): constant ``(1 - δ)/δ`` as in the original code (the
        thesis's tables were tuned with it); ``"bernstein"``: ``2 log(1/δ)`` as Theorem 4.4.1 writes it
    :param gamma: discount of the returns (1 in the thesis)
    :param max_halvings: how many times a step may be halved before the inner iteration gives up
    :param stats_window_size: window of the ``rollout/ep_*_mean`` statistics
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param policy_kwargs: keyword arguments of the policy (``net_arch``, ``log_std_init``,
        ``learn_std``, ``zero_init``, ``with_bias``, ``activation_fn``)
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device of the policy (the offline optimisation always runs in float64 on CPU)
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
        capacity: int = 1,
        inner_iterations: int = 1,
        max_offline_iterations: int = 10,
        delta: float = 0.99,
        alpha: float = 2.0,
        power: float = 1.0,
        shift_return: bool = False,
        penalization: bool = True,
        step_size: float = 1.0,
        step_rule: str = "divergence",
        max_log_divergence: float = LOG_FLOAT32_MAX,
        confidence: str = "cantelli",
        gamma: float = 1.0,
        max_halvings: int = 30,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: Union[th.device, str] = "cpu",
        _init_setup_model: bool = True,
    ):
        # Bad input fails here, before the environment is built.
        check_hyperparameters(
            n_episodes=n_episodes,
            capacity=capacity,
            inner_iterations=inner_iterations,
            max_offline_iterations=max_offline_iterations,
            delta=delta,
            alpha=alpha,
            power=power,
            step_size=step_size,
            step_rule=step_rule,
            max_log_divergence=max_log_divergence,
            confidence=confidence,
            gamma=gamma,
            max_halvings=max_halvings,
        )
        super().__init__(
            policy,  # type: ignore[arg-type]
            env,
            learning_rate=0.0,  # unused: PO²PE takes normalised steps of length step_size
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
            raise ValueError(f"env: PO2PE needs a continuous action space (gymnasium.spaces.Box), got {self.action_space}")
        self.n_episodes = int(n_episodes)
        self.capacity = int(capacity)
        self.inner_iterations = int(inner_iterations)
        self.max_offline_iterations = int(max_offline_iterations)
        self.delta = float(delta)
        self.alpha = float(alpha)
        self.power = float(power)
        self.shift_return = bool(shift_return)
        self.penalization = bool(penalization)
        self.step_size = float(step_size)
        self.step_rule = step_rule
        self.max_log_divergence = float(max_log_divergence)
        self.confidence = confidence
        self.max_halvings = int(max_halvings)

        self.memory = BatchMemory(self.capacity)
        self._target_parameters: np.ndarray | None = None
        self._target_log_std: np.ndarray | None = None
        self._inner_iteration = 0
        self._outer_iteration = 0
        self._n_episodes_seen = 0
        self._episode_steps: np.ndarray | None = None
        self._last_batch: Batch | None = None
        self._rng: np.random.Generator | None = None
        self._policy64: GaussianPolicy | None = None

        if _init_setup_model:
            self._setup_model()

    # -----------------------------------------------------------------------------------------------
    # Set-up, saving
    # -----------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        self._policy64 = None  # rebuilt from the new policy when first needed
        if not isinstance(self.policy, GaussianPolicy):
            raise ValueError(f"policy: PO2PE needs a GaussianPolicy (LinearPolicy, MlpPolicy), got {type(self.policy)}")
        self.rollout_buffer = EpisodeCollector(self.n_episodes, self.n_envs, self.gamma)
        if self.memory is None or (len(self.memory) == 0 and self.memory.capacity != self.capacity):
            self.memory = BatchMemory(self.capacity)
        if self._target_parameters is None:
            self._target_parameters = self._behavioural_parameters()
            self._target_log_std = self._behavioural_log_std()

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

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "memory", "_last_batch", "_policy64"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy"], []

    def save_memory(self, path: str) -> None:
        """
        Save the memory (the last C batches and their behavioural parameters) to a pickle file; it is
        not part of the model zip.

        :param path: file path
        """
        from stable_baselines3.common.save_util import save_to_pkl

        save_to_pkl(path, self.memory, self.verbose)

    def load_memory(self, path: str) -> None:
        """
        Load a memory saved by :meth:`save_memory`.

        :param path: file path
        """
        from stable_baselines3.common.save_util import load_from_pkl

        memory = load_from_pkl(path, self.verbose)
        if not isinstance(memory, BatchMemory):
            raise ValueError(f"path: {path!r} does not hold a PO2PE memory (got {type(memory)})")
        if memory.capacity != self.capacity:
            raise ValueError(f"path: the memory has capacity {memory.capacity}, the model capacity {self.capacity}")
        self.memory = memory

    # -----------------------------------------------------------------------------------------------
    # Parameters of the policy as flat float64 vectors
    # -----------------------------------------------------------------------------------------------
    def _behavioural_parameters(self) -> np.ndarray:
        return parameters_to_vector(self.policy.optimised_parameters()).detach().cpu().double().numpy().copy()

    def _behavioural_log_std(self) -> np.ndarray:
        return self.policy.log_std.detach().cpu().double().numpy().copy()

    def _set_behavioural_parameters(self, vector: np.ndarray) -> None:
        params = self.policy.optimised_parameters()
        with th.no_grad():
            vector_to_parameters(th.as_tensor(vector, dtype=params[0].dtype, device=self.device), params)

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
                "weights across the memory; use norm_reward=False"
            )
        if reset_env or self._episode_steps is None or len(self._episode_steps) != self.env.num_envs:
            self._episode_steps = np.zeros(self.env.num_envs, dtype=np.int64)
        if self.rollout_buffer is None or self.rollout_buffer.n_envs != self.env.num_envs:
            self.rollout_buffer = EpisodeCollector(self.n_episodes, self.env.num_envs, self.gamma)
        return total_timesteps, callback

    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: EpisodeCollector,
        n_rollout_steps: int = 0,
    ) -> bool:
        """
        Collect exactly ``n_episodes`` complete episodes with the current (behavioural) policy and store
        them, with the policy's parameters, in the memory.

        Environments that are mid-episode when the batch starts (their episode began under older
        parameters) are reset first. The sampled actions are stored unclipped; only what is sent to the
        environment is clipped to the action bounds.

        :param env: the training environment
        :param callback: called once per vectorised step
        :param rollout_buffer: the episode collector
        :param n_rollout_steps: unused (batches are counted in episodes)
        :return: False if a callback stopped the collection
        """
        assert self._last_obs is not None, "No previous observation was provided"
        assert self._episode_steps is not None and self._rng is not None
        self.policy.set_training_mode(False)
        if (self._episode_steps > 0).any():
            self._last_obs = env.reset()  # type: ignore[assignment]
            self._episode_steps[:] = 0
            self._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
        rollout_buffer.reset()

        assert isinstance(self.action_space, spaces.Box)
        mean_fn = self.policy.numpy_mean_fn()
        std = np.exp(self._behavioural_log_std())
        low, high = self.action_space.low, self.action_space.high
        noise_shape = (env.num_envs, *self.action_space.shape)
        noise = np.empty((0, *noise_shape))
        episode_start = np.zeros(env.num_envs, dtype=np.int64)  # step (of this batch) each episode began at
        callback.on_rollout_start()

        n_steps = 0
        while not rollout_buffer.done:
            if n_steps % _NOISE_BLOCK == 0:  # exploration noise drawn in blocks: one array op per step less
                noise = std * self._rng.standard_normal((_NOISE_BLOCK, *noise_shape))
            obs = self._last_obs
            actions = mean_fn(obs)  # type: ignore[arg-type]
            actions += noise[n_steps % _NOISE_BLOCK]
            clipped_actions = np.minimum(np.maximum(actions, low), high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            if not math.isfinite(rewards.sum() + new_obs.sum()):  # type: ignore[union-attr]
                self._report_non_finite(env, new_obs, rewards, n_steps - episode_start)  # type: ignore[arg-type]
            rollout_buffer.add(obs, actions, rewards)  # type: ignore[arg-type]

            callback.update_locals(locals())
            if not callback.on_step():
                # stopped mid-batch: keep the env's current observation and make the next batch start afresh
                self._last_obs = new_obs  # type: ignore[assignment]
                self._last_episode_starts = dones
                self._episode_steps = np.ones(env.num_envs, dtype=np.int64)
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            if dones.any():
                for idx in np.flatnonzero(dones):
                    rollout_buffer.end_episode(int(idx))
                    episode_start[idx] = n_steps
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
        self._episode_steps = n_steps - episode_start  # > 0: mid-episode, to be reset before the next batch

        batch = rollout_buffer.batch(self._behavioural_parameters(), self._behavioural_log_std())
        self.memory.add(batch)
        self._last_batch = batch
        self._n_episodes_seen += batch.n_episodes
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _report_non_finite(self, env: VecEnv, new_obs: np.ndarray, rewards: np.ndarray, episode_steps: np.ndarray) -> None:
        bad_reward = np.flatnonzero(~np.isfinite(rewards))
        bad_obs = np.flatnonzero(~np.isfinite(new_obs.reshape(len(new_obs), -1)).all(axis=1))
        if not len(bad_reward) and not len(bad_obs):
            return  # the quick check overflowed on large but finite values
        idx = int(bad_reward[0]) if len(bad_reward) else int(bad_obs[0])
        try:
            spec = env.get_attr("spec", [idx])[0]
            name = spec.id if spec is not None else type(env.get_attr("unwrapped", [idx])[0]).__name__
        except Exception:  # pragma: no cover - exotic VecEnvs
            name = "?"
        what = f"reward {rewards[idx]!r}" if len(bad_reward) else "observation with NaN or inf"
        raise ValueError(
            f"env: environment {name!r} (index {idx} of the VecEnv) returned a non-finite {what} at step "
            f"{int(episode_steps[idx]) + 1} of its episode (total timesteps {self.num_timesteps})"
        )

    # -----------------------------------------------------------------------------------------------
    # Offline optimisation
    # -----------------------------------------------------------------------------------------------
    def train(self) -> None:
        """One inner iteration of Algorithm 4.1 on the memory, then, every J of them, the new target."""
        assert self._last_batch is not None and self._target_parameters is not None
        batch = self._last_batch
        self.logger.record("rollout/batch_return_mean", float(np.mean(batch.episode_rewards)))
        self.logger.record("rollout/batch_return_std", float(np.std(batch.episode_rewards)))
        self.logger.record("rollout/batch_len_mean", float(np.mean(batch.lengths)))
        self.logger.record("time/episodes", self._n_episodes_seen)
        self.logger.record("train/memory_batches", len(self.memory))

        if self.memory.is_full:  # as in the original implementation, optimise once the memory is full
            self._optimise()

        self._inner_iteration += 1
        if self._inner_iteration >= self.inner_iterations:
            new_target = self._behavioural_parameters()
            new_log_std = self._behavioural_log_std()
            kl = self._mean_kl(batch.observations, self._target_parameters, self._target_log_std, new_target, new_log_std)
            self.logger.record("train/kl_target", kl)
            self._target_parameters, self._target_log_std = new_target, new_log_std
            self._inner_iteration = 0
            self._outer_iteration += 1
        self._n_updates += 1
        self.logger.record("train/n_updates", self._n_updates)
        self.logger.record("train/outer_iteration", self._outer_iteration)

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

    def _optimise(self) -> None:
        """Move the behavioural policy ν down the bound L_i (Theorem 4.4.1) and log what happened."""
        assert self._target_parameters is not None and self._target_log_std is not None
        objective = RenyiBoundObjective(
            self._float64_policy(),
            self.memory,
            self._target_parameters,
            self._target_log_std,
            alpha=self.alpha,
            delta=self.delta,
            penalization=self.penalization,
            confidence=self.confidence,
            power=self.power,
            shift_return=self.shift_return,
        )
        if not objective.informative:
            self.logger.record("train/skipped", 1)
            return
        start = th.as_tensor(self._behavioural_parameters(), dtype=th.float64)
        result = optimise_offline(
            objective,
            start,
            step_size=self.step_size,
            step_rule=self.step_rule,
            max_log_divergence=self.max_log_divergence,
            max_offline_iterations=self.max_offline_iterations,
            max_halvings=self.max_halvings,
        )
        self._set_behavioural_parameters(result.parameters.numpy())
        # report on the float32 parameters that will really act
        final_vector = th.as_tensor(self._behavioural_parameters(), dtype=th.float64)
        final, _ = objective.evaluate(final_vector)
        log_w = final.log_weights
        self.logger.record("train/bound_initial", float(th.exp(result.initial.log_bound)))
        self.logger.record("train/bound_final", float(th.exp(final.log_bound)))
        self.logger.record("train/moment", float(th.exp(final.log_moment)))
        self.logger.record("train/penalty", float(th.exp(final.log_penalty)))
        self.logger.record("train/log_divergence", float(final.log_divergence))
        self.logger.record("train/ess", float(effective_sample_size(log_w)))
        self.logger.record("train/max_weight", float(th.exp(log_w.max())))
        self.logger.record("train/min_weight", float(th.exp(log_w.min())))
        self.logger.record("train/step_length", float((final_vector - start).norm()))
        self.logger.record("train/step_fraction", result.last_fraction)
        self.logger.record("train/n_halvings", result.n_halvings)
        self.logger.record("train/n_offline_steps", result.n_steps)

    # -----------------------------------------------------------------------------------------------
    # Learning loop
    # -----------------------------------------------------------------------------------------------
    def learn(  # type: ignore[override]
        self: SelfPO2PE,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PO2PE",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPO2PE:
        """
        Learn for at least ``total_timesteps`` environment steps. A batch is never cut short: the run
        stops after the batch that reaches ``total_timesteps``, so it may overshoot by up to one batch.
        Unlike SB3's on-policy loop, the logs of an iteration are written after its optimisation, so that
        each row holds the batch and the update it led to.
        """
        iteration = 0
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        assert self.env is not None
        while self.num_timesteps < total_timesteps:
            continue_training = self.collect_rollouts(self.env, callback, self.rollout_buffer)
            if not continue_training:
                break
            iteration += 1
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self.train()
            if log_interval is not None and iteration % log_interval == 0:
                self.dump_logs(self._n_updates)  # batches since the model was created, across learn() calls
        callback.on_training_end()
        return self


def check_hyperparameters(**values: Any) -> None:
    """Raise a ``ValueError`` naming the first bad PO²PE hyper-parameter and what it accepts."""

    def integer_at_least(name: str, minimum: int) -> None:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")

    def real(name: str) -> float:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or math.isnan(value):
            raise ValueError(f"{name} must be a real number, got {value!r}")
        return float(value)

    integer_at_least("n_episodes", 1)
    integer_at_least("capacity", 1)
    integer_at_least("inner_iterations", 1)
    integer_at_least("max_offline_iterations", 1)
    integer_at_least("max_halvings", 0)
    if not 0.0 < real("delta") < 1.0:
        raise ValueError(f"delta must lie in the open interval (0, 1), got {values['delta']!r}")
    if not real("alpha") > 1.0:
        raise ValueError(f"alpha must be > 1 (the moment order; 2 in the thesis), got {values['alpha']!r}")
    if not real("power") > 0.0:
        raise ValueError(f"power must be > 0 (h = R^power), got {values['power']!r}")
    if not (real("step_size") > 0.0 and math.isfinite(values["step_size"])):
        raise ValueError(f"step_size must be a finite number > 0, got {values['step_size']!r}")
    if values["step_rule"] not in STEP_RULES:
        raise ValueError(f"step_rule must be one of {STEP_RULES}, got {values['step_rule']!r}")
    if not real("max_log_divergence") > 0.0:
        raise ValueError(
            f"max_log_divergence must be > 0 (default log of the float32 max), got {values['max_log_divergence']!r}"
        )
    if values["confidence"] not in CONFIDENCE_FORMS:
        raise ValueError(f"confidence must be one of {CONFIDENCE_FORMS}, got {values['confidence']!r}")
    if not 0.0 < real("gamma") <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {values['gamma']!r}")


__all__ = ["PO2PE", "check_hyperparameters"]
