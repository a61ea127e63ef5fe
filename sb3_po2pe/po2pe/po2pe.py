"""PO²PE: Policy Optimization via Optimal Policy Evaluation (thesis Algorithm 4.1) for Stable-Baselines3."""

import io
import math
import os
import pathlib
import warnings
from typing import Any, TypeVar, Union

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_po2pe.common.episodic_algorithm import EpisodicAlgorithm
from sb3_po2pe.common.importance_sampling import (
    CONFIDENCE_FORMS,
    LOG_FLOAT32_MAX,
    PER_STEP_CREDITS,
    effective_sample_size,
    step_positions,
)
from sb3_po2pe.common.memory import Batch, BatchMemory, EpisodeCollector, batch_from_arrays
from sb3_po2pe.common.memory_file import read_memory_file, save_memory_file
from sb3_po2pe.common.policies import GaussianPolicy
from sb3_po2pe.common.validation import check_bool, check_choice, check_integer, check_real
from sb3_po2pe.common.value_function import StateValueFunction, check_critic_kwargs, parse_critic_kwargs
from sb3_po2pe.po2pe.offline_optimisation import (
    DIRECTIONS,
    STEP_RULES,
    STEP_SEARCHES,
    BoundObjective,
    OfflineResult,
    bound_objective,
    linear_parameter_layout,
    objective_log_h,
    optimise_offline,
)
from sb3_po2pe.po2pe.per_decision_objective import PerDecisionBoundObjective, check_per_decision_settings

SelfPO2PE = TypeVar("SelfPO2PE", bound="PO2PE")

#: λ of the advantage credit when ``credit_lambda`` is None: SB3's ``gae_lambda`` default
DEFAULT_CREDIT_LAMBDA = 0.95
#: the state dicts of the critic of ``per_step_credit="advantage"`` in a model zip
CRITIC_STATES = ("critic", "critic.optimizer")


class CriticMismatchError(ValueError, RuntimeError):
    """
    A saved critic whose layers differ from the model's (``critic_kwargs``). A ``ValueError``; also a ``RuntimeError``
    so that SB3's ``load``, which retries a ``ValueError`` as an old DQN zip, passes it on unchanged.
    """


#: ``"is"``: one importance weight per trajectory (eq. 4.5, bound "max-d2"); ``"pdis"``: per-decision weights
#: (thesis §5.4, bound "pdis-max", docs/pdis.md)
ESTIMATORS = ("is", "pdis")


class PO2PE(EpisodicAlgorithm):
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
    :param inner_iterations: J, inner (evaluation) iterations per outer (optimisation) iteration. With J > 1 and the
        equations as written, the steps j >= 2 minimise a bound ruled by its confidence term, whose minimiser lies
        behind the target, and on the Cartpole the policy unlearns; the original's float32 limit
        (``max_start_log_divergence=LOG_FLOAT32_MAX / 2``) learns, more slowly than J = 1 (docs/chapter5.md, claim 7)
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
        ``"bound"``: halve until the bound improves, for up to ``max_offline_iterations`` steps;
        ``"trust_region"`` (beyond the thesis): halve until both hold, for up to ``max_offline_iterations`` steps
    :param max_log_divergence: threshold on ``log D`` (the trajectory divergence of the confidence
        term) for ``step_rule="divergence"``; it defaults to log of the float32 maximum (≈ 88.72), the
        overflow that bounded every step of the original implementation: the effective trust region
    :param max_log_divergence_per_step: beyond the thesis: when set, the threshold is this value times the
        length of the longest episode in the memory (``log D`` grows with the episode length for the same
        per-step change), replacing ``max_log_divergence``
    :param max_log_divergence_final: beyond the thesis: when set, the threshold moves linearly with the progress of
        ``learn()``, from ``max_log_divergence`` at its start to this value at its end (SB3's ``progress_remaining``, as
        a linear learning-rate schedule: the first update already sits one batch along it, and with
        ``reset_num_timesteps=False`` the progress counts the earlier steps too): long steps while far from a good
        policy, short ones near it (a final value above the start makes it grow). None (default): a constant threshold
    :param max_start_log_divergence: when set, no offline step starts from a behavioural policy whose ``log D`` exceeds
        it (the update keeps ν). The original float32 implementation had such a limit without saying so: its gradient
        of the bound is NaN, and it took no step, when ``log D`` at the start is above half the log of the float32
        maximum (≈ 44.36, :data:`~sb3_po2pe.common.importance_sampling.LOG_FLOAT32_MAX` / 2; in its logs every
        finite-bound inner iteration without a step starts above it). It only matters where ν can start away from the
        target: inner iterations ``j >= 2`` (``inner_iterations > 1``) or ``capacity > 1``; with J = C = 1, ``log D`` is 0
        at the start. None (default): no limit, the equations as the thesis writes them (docs/chapter5.md, claim 7)
    :param step_search: ``"halving"`` (default, the reference behaviour) or, beyond the thesis, ``"bisection"``:
        refine the halved step by bisection to (nearly) the largest one within the threshold
    :param direction: ``"gradient"`` (default, the thesis) or, beyond the thesis, ``"natural"``: precondition the
        gradient by the policy's Fisher information averaged over the memory's states, or ``"scaled"``: take the
        normalised step where every observation input has unit root mean square over the memory's states (the
        observations rescaled by the memory's statistics, frozen for the update, as a change of coordinates: the
        policies are unchanged; uncentred, not VecNormalize's standardisation;
        :func:`~sb3_po2pe.common.importance_sampling.observation_scaled_gradient`; ``step_size`` is then a length in
        those coordinates, ``train/step_length`` stays one in the policy's). Both need a policy whose mean is linear
        in its parameters, e.g. ``LinearPolicy``; ``"scaled"`` is not available with ``estimator="pdis"``
    :param control_variate: beyond the thesis: subtract from the moment estimate's part of the search gradient the
        control variate ``b Σ_j ρ_j ∇ log q_ν(x_j)``, ``ρ = q_ν / Φ`` (zero mean over the memory's sampling for a fixed
        b; b is fitted by least squares on the same trajectories, which shrinks the direction by O(1/N) along itself,
        :func:`~sb3_po2pe.common.importance_sampling.moment_control_variate`). For the first step from the target with
        C = 1 it is REINFORCE's mean baseline on the trajectories' weights ``h(R_j)^α``. The bound is unchanged, but the
        direction need not lower it, so only with ``step_rule="divergence"``. With ``estimator="pdis"``, the per-decision
        analogue: a baseline per time step, ``Σ_τ b_j^{(-τ)} ρ_{τ,j} ∇ log q_ν(a_j|s_j)`` with ``ρ`` the prefixes' ``q_ν / Φ``
        and ``b_j^{(-τ)}`` fitted on the other trajectories (leave one out;
        :func:`~sb3_po2pe.common.importance_sampling.per_decision_control_variate`, P.10 of ``docs/pdis.md``); for the
        first step with C = 1, G(PO)MDP on the squared reward-to-go with a per-time-step mean baseline. False
        (default): the gradient of the bound, as the thesis
    :param per_step_credit: beyond the thesis, with ``estimator="pdis"`` and ``control_variate=True``: ``"moment"``
        (default) credits every step's action as the bound's gradient does, which weights step j by its mean reward-to-go
        (the early steps dominate); ``"return"`` divides each step's credit by its scale of the reward-to-go (fitted on
        the other trajectories), so that all time steps weigh alike: for the first step with C = 1, G(PO)MDP on the
        return with a per-time-step baseline
        (:func:`~sb3_po2pe.common.importance_sampling.per_decision_credit_scale`, P.11 of ``docs/pdis.md``);
        ``"policy_gradient"`` replaces the direction by the per-decision policy gradient of the return at ν, every
        action credited with the ``credit_discount``-discounted rewards that follow it minus a per-time-step baseline
        (:func:`~sb3_po2pe.common.importance_sampling.per_decision_reward_to_go`, P.12): the bound only sets the step's
        length, through the divergence rule; ``"advantage"``, the same with each action credited with a generalised
        advantage estimate on a learned state value ``V(s, t)`` (the critic of TRPO and PPO, regressed on the λ-returns
        of every collected batch when it arrives, before the update; its temporal differences weighted per decision,
        :func:`~sb3_po2pe.common.importance_sampling.generalised_advantages`, P.13)
    :param credit_discount: with ``per_step_credit="policy_gradient"``, the discount of each action's reward-to-go in
        (0, 1] (TRPO and PPO discount their advantages the same way, each step weighted alike), with ``"advantage"`` the
        γ of the temporal differences and of the critic's targets (TRPO's is 0.99); 1 (default): none
    :param credit_lambda: with ``per_step_credit="advantage"``, the λ of the advantage estimate in [0, 1]; None
        (default): 0.95, SB3's ``gae_lambda``. 1: the discounted reward-to-go with V as a baseline (unbiased for a V
        that does not depend on the memory's trajectories; the fitted one does, through the newest batch)
    :param critic_kwargs: with ``per_step_credit="advantage"``, the value function's settings, keys among ``net_arch``
        (default ``[64, 64]``), ``learning_rate`` (``1e-3``), ``n_epochs`` (10 passes over the newest batch per update),
        ``batch_size`` (64) and ``time_scale`` (1000: the time step's divisor in V's input); None: those defaults
        (:data:`~sb3_po2pe.common.value_function.CRITIC_DEFAULTS`)
    :param confidence: ``"cantelli"`` (default): constant ``(1 - δ)/δ`` as in the original code (the
        thesis's tables were tuned with it); ``"bernstein"``: ``2 log(1/δ)`` as Theorem 4.4.1 writes it
    :param estimator: ``"is"`` (default): the objective is the α-moment of the trajectory-wise importance-weighted
        ``h(R)`` (eq. 4.5, bound "max-d2"); ``"pdis"``: the second moment of the per-decision importance-sampling
        estimate of the target's return (thesis §5.4, bound "pdis-max"; needs ``alpha=2``, ``power=1`` and
        per-step rewards ``r_t >= 0``, or ``shift_return`` to translate them; derivation in ``docs/pdis.md``)
    :param gamma: discount of the returns (1 in the thesis)
    :param max_halvings: how many times a step may be halved before the inner iteration gives up
    :param max_episode_length: an episode that has not ended after this many steps stops ``learn()`` with an
        error (PO²PE never cuts an episode short); None: 10 000, or the environments' time limit if longer
    :param stats_window_size: window of the ``rollout/ep_*_mean`` statistics
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param policy_kwargs: keyword arguments of the policy (``net_arch``, ``log_std_init``,
        ``learn_std``, ``zero_init``, ``with_bias``, ``activation_fn``)
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device of the policy (the offline optimisation always runs in float64 on CPU)
    :param _init_setup_model: build the policy at construction
    """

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
        max_log_divergence_per_step: float | None = None,
        max_log_divergence_final: float | None = None,
        max_start_log_divergence: float | None = None,
        step_search: str = "halving",
        direction: str = "gradient",
        control_variate: bool = False,
        per_step_credit: str = "moment",
        credit_discount: float = 1.0,
        credit_lambda: float | None = None,
        critic_kwargs: dict[str, Any] | None = None,
        confidence: str = "cantelli",
        estimator: str = "is",
        gamma: float = 1.0,
        max_halvings: int = 30,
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
            max_log_divergence_per_step=max_log_divergence_per_step,
            max_log_divergence_final=max_log_divergence_final,
            max_start_log_divergence=max_start_log_divergence,
            step_search=step_search,
            direction=direction,
            control_variate=control_variate,
            per_step_credit=per_step_credit,
            credit_discount=credit_discount,
            credit_lambda=credit_lambda,
            critic_kwargs=critic_kwargs,
            confidence=confidence,
            estimator=estimator,
            gamma=gamma,
            max_halvings=max_halvings,
        )
        super().__init__(
            policy,
            env,
            n_episodes=n_episodes,
            gamma=gamma,
            max_episode_length=max_episode_length,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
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
        self.max_log_divergence_per_step = None if max_log_divergence_per_step is None else float(max_log_divergence_per_step)
        self.max_log_divergence_final = None if max_log_divergence_final is None else float(max_log_divergence_final)
        self.max_start_log_divergence = None if max_start_log_divergence is None else float(max_start_log_divergence)
        self.step_search = step_search
        self.direction = direction
        self.control_variate = bool(control_variate)
        self.per_step_credit = per_step_credit
        self.credit_discount = float(credit_discount)
        self.credit_lambda = None if credit_lambda is None else float(credit_lambda)
        self.critic_kwargs = parse_critic_kwargs(critic_kwargs)  # the zoo passes a string on as it is
        self.critic: StateValueFunction | None = None
        #: the critic's minibatch shuffles (its own generator: the exploration noise does not depend on the critic)
        self._critic_rng: np.random.Generator | None = None
        self.confidence = confidence
        self.estimator = estimator
        self.max_halvings = int(max_halvings)

        self.memory = BatchMemory(self.capacity)
        self._target_parameters: np.ndarray | None = None
        self._target_log_std: np.ndarray | None = None
        self._inner_iteration = 0
        self._outer_iteration = 0

        if _init_setup_model:
            self._setup_model()

    # -----------------------------------------------------------------------------------------------
    # Set-up, saving
    # -----------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        super()._setup_model()
        if self.direction in ("natural", "scaled") and linear_parameter_layout(self.policy) is None:
            raise ValueError(
                f"direction: {self.direction!r} needs a policy whose mean is linear in its parameters (e.g. LinearPolicy); "
                "use direction='gradient'"
            )
        if self.memory is None or (len(self.memory) == 0 and self.memory.capacity != self.capacity):
            self.memory = BatchMemory(self.capacity)
        if self._target_parameters is None:
            self._target_parameters = self._behavioural_parameters()
            self._target_log_std = self._behavioural_log_std()
        self.critic = None
        if getattr(self, "per_step_credit", "moment") == "advantage":
            self.critic = self._new_critic()
            if getattr(self, "_critic_rng", None) is None:  # load() restores it
                self._critic_rng = np.random.default_rng(None if self.seed is None else [self.seed, 1])

    def _new_critic(self) -> StateValueFunction:
        """The advantage credit's value function, its weights drawn from the seed's own stream (not torch's global one)."""
        observation_dim = int(np.prod(self.observation_space.shape))  # type: ignore[arg-type]
        with th.random.fork_rng(devices=[]):
            if self.seed is not None:
                th.manual_seed(int(np.random.SeedSequence([self.seed, 1]).generate_state(1)[0]))
            return StateValueFunction(observation_dim, **check_critic_kwargs(self.critic_kwargs))

    def _batches_in_memory(self) -> int:
        return self.capacity

    def _check_hyperparameters(self) -> None:
        super()._check_hyperparameters()
        check_hyperparameters(**self._hyperparameters())

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "memory"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names, variables = super()._get_torch_save_params()
        if getattr(self, "critic", None) is not None:
            names = [*names, *CRITIC_STATES]
        return names, variables

    def set_random_seed(self, seed: int | None = None) -> None:
        """
        As :meth:`EpisodicAlgorithm.set_random_seed`; with the advantage credit also the critic's shuffles and, while it
        has not been fitted yet, its initial weights (so that seeding after construction reproduces ``seed=...``).
        """
        super().set_random_seed(seed)
        critic = getattr(self, "critic", None)
        if seed is not None and critic is not None:
            self._critic_rng = np.random.default_rng([seed, 1])
            if int(critic.n_fits) == 0:
                self.seed = seed
                self.critic = self._new_critic()

    def set_parameters(
        self,
        load_path_or_dict: Union[str, pathlib.Path, io.BufferedIOBase, dict[str, Any]],
        exact_match: bool = True,
        device: Union[th.device, str] = "auto",
    ) -> None:
        """
        SB3's ``set_parameters``, with the critic reconciled: a saved critic this model does not use (another
        ``per_step_credit`` given to ``load``) is ignored; a model with a critic given parameters with neither of its
        state dicts (a zip of another credit, to continue with ``per_step_credit="advantage"``) keeps its own, new
        critic, which learns from the next batch on. The critic's learning rate is this model's ``critic_kwargs``'
        (a saved optimiser state keeps its moments, not its rate).

        :raises ValueError: naming ``critic_kwargs`` when the saved critic's layers or ``time_scale`` differ from this
            model's
        """
        params = load_path_or_dict
        if not isinstance(params, dict):
            _, params, _ = load_from_zip_file(params, device=device, load_data=False)
        params = dict(params or {})
        critic = getattr(self, "critic", None)
        if critic is None:
            for name in CRITIC_STATES:
                params.pop(name, None)
        elif not any(name in params for name in CRITIC_STATES):
            params["critic"], params["critic.optimizer"] = critic.state_dict(), critic.optimizer.state_dict()
        elif "critic" in params:
            _check_saved_critic(params["critic"], critic, exact_match)
        super().set_parameters(params, exact_match, device)
        if critic is not None:
            for group in critic.optimizer.param_groups:
                group["lr"] = check_critic_kwargs(self.critic_kwargs)["learning_rate"]

    def save_memory(self, path: str | os.PathLike) -> None:
        """
        Save the memory (the last C batches: observations, actions, per-step rewards, behavioural parameters) to a
        numpy ``.npz`` file of plain arrays (:mod:`sb3_po2pe.common.memory_file`); it is not part of the model zip.

        :param path: file path (written as given, no suffix added)
        """
        save_memory_file(path, self.memory)

    def load_memory(self, path: str | os.PathLike, allow_pickle: bool = False) -> None:
        """
        Load a memory saved by :meth:`save_memory`. The file is read as plain arrays (``allow_pickle=False``: nothing
        in it runs); the returns are recomputed from the stored rewards at this model's ``gamma``. It must belong to
        this model: every stored field of every batch is compared with the model (observation shape and dtype, action
        size, parameter-vector length, log-std size, batch size, capacity) and a memory that differs is refused,
        naming every batch and field that differs. These checks tell a memory that fits from one that does not; they do
        not make a file from an untrusted source trustworthy (its data still steer the optimisation).

        :param path: file path
        :param allow_pickle: also read a memory in the pickle format of sb3_po2pe before 0.2.0. Unpickling runs any
            code the file holds, before any check: only for a file you trust; :meth:`save_memory` then rewrites it in
            the new format
        """
        stored = read_memory_file(path, allow_pickle=allow_pickle)
        if stored.capacity != self.capacity:
            raise ValueError(f"path: the memory has capacity {stored.capacity}, the model capacity {self.capacity}")
        memory = BatchMemory(self.capacity)
        problems = []
        for k, arrays in enumerate(stored.batches):
            try:
                memory.add(batch_from_arrays(arrays, self.gamma))
            except ValueError as error:
                problems.append(f"batch {k}: {error}")
        if problems:
            raise ValueError("path: the memory does not belong to this model: " + "; ".join(problems))
        self._check_memory(memory)
        self.memory = memory

    def _on_episodes_end(self, env: VecEnv, collector: EpisodeCollector, ended: np.ndarray) -> None:
        """Without ``shift_return``, refuse a negative return at the end of its episode, not after a whole batch."""
        if self.shift_return:
            return
        returns = collector.ending_returns(ended)
        if (returns < 0).any():
            index = int(ended[int(np.argmin(returns))])
            raise ValueError(
                f"shift_return: an episode of {self._env_name(env, index)!r} (index {index} of the VecEnv) ended with the "
                f"return {returns.min():.6g} < 0 after {self.num_timesteps} environment steps, but PO2PE with "
                "shift_return=False needs returns R >= 0 (h = R^power); pass shift_return=True (h = (R - min R)^power "
                "over the memory; in the zoo: -params shift_return:True), or make the rewards non-negative"
            )

    def _on_batch(self, batch: Batch) -> None:
        objective_log_h(batch.returns, self.power, self.shift_return)  # negative returns need shift_return
        self.memory.add(batch)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        if self.capacity > 1 and len(self.memory) == 0 and self.num_timesteps > 0:
            warnings.warn(
                f"PO2PE: this model has trained ({self.num_timesteps} steps) but its memory is empty, as after load(): "
                f"save() does not store the memory (as SB3's replay buffers), so with capacity={self.capacity} the next "
                f"{self.capacity - 1} batch(es) only refill it and the policy is not updated until it holds "
                f"{self.capacity} batches. To continue where the saved model was, save_memory(path) with save() and "
                "load_memory(path) after load().",
                stacklevel=4,
            )
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)

    # -----------------------------------------------------------------------------------------------
    # Offline optimisation
    # -----------------------------------------------------------------------------------------------
    def train(self) -> None:
        """One inner iteration of Algorithm 4.1 on the memory, then, every J of them, the new target."""
        assert self._last_batch is not None and self._target_parameters is not None
        batch = self._last_batch
        self._record_batch(batch)
        self.logger.record("train/memory_batches", len(self.memory))
        if self.critic is not None:  # per_step_credit="advantage": V on the newest batch first, as TRPO's critic
            assert self._critic_rng is not None
            loss, explained = self.critic.fit_batch(batch, self.credit_discount, self._credit_lambda(), self._critic_rng)
            self.logger.record("train/value_loss", loss)
            self.logger.record("train/explained_variance", explained)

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

    def _bound_objective(self) -> BoundObjective:
        """The bound L_i (Theorem 4.4.1) of the current target on the memory, as a function of ν (IS or PDIS)."""
        assert self._target_parameters is not None and self._target_log_std is not None
        policy, memory, target, target_log_std = (
            self._float64_policy(),
            self.memory,
            self._target_parameters,
            self._target_log_std,
        )
        options: dict[str, Any] = dict(
            alpha=self.alpha,
            delta=self.delta,
            penalization=self.penalization,
            confidence=self.confidence,
            power=self.power,
            shift_return=self.shift_return,
        )
        if self.estimator == "pdis":
            return PerDecisionBoundObjective(
                policy,
                memory,
                target,
                target_log_std,
                gamma=self.gamma,
                control_variate=self.control_variate,
                per_step_credit=getattr(self, "per_step_credit", "moment"),  # models saved before they existed
                credit_discount=getattr(self, "credit_discount", 1.0),
                step_values=self._memory_values(),
                credit_lambda=self._credit_lambda(),
                **options,
            )
        return bound_objective(policy, memory, target, target_log_std, control_variate=self.control_variate, **options)

    def _credit_lambda(self) -> float:
        """λ of the advantage credit: ``credit_lambda``, or SB3's default 0.95."""
        value = getattr(self, "credit_lambda", None)  # None in models saved before it existed
        return DEFAULT_CREDIT_LAMBDA if value is None else value

    def _memory_values(self) -> np.ndarray | None:
        """With the critic: ``V(s_t, t)`` at every stored step, in the memory's order; else None."""
        if self.critic is None:
            return None
        values = []
        for batch in self.memory.batches:
            positions = step_positions(th.as_tensor(batch.episode_index, dtype=th.long), batch.n_episodes).numpy()
            values.append(self.critic.predict(batch.observations, positions))
        return np.concatenate(values)

    def _optimise(self) -> None:
        """Move the behavioural policy ν down the bound L_i (Theorem 4.4.1) and log what happened."""
        objective = self._bound_objective()
        if not objective.informative:
            self.logger.record("train/skipped", 1)
            return
        start = th.as_tensor(self._behavioural_parameters(), dtype=th.float64)
        threshold = self._divergence_threshold()
        result = optimise_offline(
            objective,
            start,
            step_size=self.step_size,
            step_rule=self.step_rule,
            max_log_divergence=threshold,
            max_offline_iterations=self.max_offline_iterations,
            max_halvings=self.max_halvings,
            step_search=self.step_search,
            direction=self.direction,
            max_start_log_divergence=self.max_start_log_divergence,
        )
        self._set_behavioural_parameters(result.parameters.numpy())
        self.logger.record("train/start_too_far", int(result.start_too_far))
        self._record_optimisation_outcome(result.n_steps > 0, self._no_step_cause(result, threshold))
        # report on the float32 parameters that will really act
        final_vector = th.as_tensor(self._behavioural_parameters(), dtype=th.float64)
        final, _ = objective.evaluate(final_vector)
        log_w = final.log_weights
        self.logger.record("train/bound_initial", float(th.exp(result.initial.log_bound)))
        self.logger.record("train/bound_final", float(th.exp(final.log_bound)))
        self.logger.record("train/moment", float(th.exp(final.log_moment)))
        self.logger.record("train/penalty", float(th.exp(final.log_penalty)))
        self.logger.record("train/log_divergence", float(final.log_divergence))
        self.logger.record("train/max_log_divergence", threshold)
        self.logger.record("train/ess", float(effective_sample_size(log_w)))
        self.logger.record("train/max_weight", float(th.exp(log_w.max())))
        self.logger.record("train/min_weight", float(th.exp(log_w.min())))
        self.logger.record("train/step_length", float((final_vector - start).norm()))
        self.logger.record("train/step_fraction", result.last_fraction)
        self.logger.record("train/n_halvings", result.n_halvings)
        self.logger.record("train/n_offline_steps", result.n_steps)

    def _divergence_threshold(self) -> float:
        """The threshold on ``log D`` for this update: constant, per step of the longest episode, or on its schedule."""
        if self.max_log_divergence_per_step is not None:
            return self.max_log_divergence_per_step * max(int(batch.lengths.max()) for batch in self.memory.batches)
        final = getattr(self, "max_log_divergence_final", None)  # None in models saved before it existed
        if final is None:
            return self.max_log_divergence
        # linear in the progress: max_log_divergence at the start of learn() (1 remaining), final at its end (0); the last
        # batch can end past total_timesteps (episodes are never cut), where the remaining progress is below 0: final
        remaining = min(max(self._current_progress_remaining, 0.0), 1.0)
        return final + (self.max_log_divergence - final) * remaining

    def _no_step_cause(self, result: OfflineResult, threshold: float | None = None) -> str | None:
        """
        The likely reason why an offline optimisation took no step; None when it took one, or when the gradient of
        the bound vanished (nothing to follow: no warning). ``threshold``: the one used (default
        ``max_log_divergence``).
        """
        threshold = self.max_log_divergence if threshold is None else threshold
        if result.n_steps > 0 or result.n_halvings == 0:
            return None
        start_log_divergence = float(result.initial.log_divergence)
        if self.step_rule != "bound" and not start_log_divergence <= threshold:
            return (
                f"Already the current policy has log D = {start_log_divergence:.4g} > max_log_divergence="
                f"{threshold:.4g}, so no step can satisfy the divergence rule: the policies in the memory "
                "are too far apart (lower capacity) or max_log_divergence is too strict."
            )
        scale = self._large_observations()
        advice = (
            f"Every candidate step was rejected after {self.max_halvings} halvings (max_halvings): step_size="
            f"{self.step_size:g} is too long for this problem"
        )
        if scale is not None:
            return (
                f"{advice}, most likely because the observations are large (up to {scale:.3g}): normalise them, "
                "e.g. with VecNormalize(norm_obs=True, norm_reward=False) (with capacity > 1, frozen after a warm-up)."
            )
        return f"{advice}: lower step_size or raise max_halvings."

    def learn(  # type: ignore[override]
        self: SelfPO2PE,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PO2PE",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPO2PE:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)


def check_hyperparameters(**values: Any) -> None:
    """
    Raise a ``ValueError`` naming the first bad PO²PE hyper-parameter and what it accepts (those of the base class,
    ``n_episodes``, ``gamma``, ``max_episode_length``, ``policy_kwargs``, are checked by
    :func:`~sb3_po2pe.common.episodic_algorithm.check_episodic_hyperparameters`).
    """
    check_integer("capacity", values["capacity"], 1)
    check_integer("inner_iterations", values["inner_iterations"], 1)
    check_integer("max_offline_iterations", values["max_offline_iterations"], 1)
    check_integer("max_halvings", values["max_halvings"], 0)
    if not 0.0 < check_real("delta", values["delta"]) < 1.0:
        raise ValueError(f"delta must lie in the open interval (0, 1), got {values['delta']!r}")
    if not (check_real("alpha", values["alpha"]) > 1.0 and math.isfinite(values["alpha"])):
        raise ValueError(f"alpha must be a finite number > 1 (the moment order; 2 in the thesis), got {values['alpha']!r}")
    if not (check_real("power", values["power"]) > 0.0 and math.isfinite(values["power"])):
        raise ValueError(f"power must be a finite number > 0 (h = R^power), got {values['power']!r}")
    if not (check_real("step_size", values["step_size"]) > 0.0 and math.isfinite(values["step_size"])):
        raise ValueError(f"step_size must be a finite number > 0, got {values['step_size']!r}")
    check_choice("step_rule", values["step_rule"], STEP_RULES)
    _check_divergence_thresholds(values)
    check_choice("step_search", values.get("step_search", "halving"), STEP_SEARCHES)
    if values.get("step_search") == "bisection" and values["step_rule"] == "bound":
        raise ValueError("step_search: 'bisection' needs a divergence threshold (step_rule 'divergence' or 'trust_region')")
    check_choice("direction", values.get("direction", "gradient"), DIRECTIONS)
    control_variate = values.get("control_variate", False)
    check_bool("control_variate", control_variate)
    if control_variate and values["step_rule"] != "divergence":
        raise ValueError(
            f"control_variate: True needs step_rule='divergence' (its direction need not lower the bound, which "
            f"step_rule={values['step_rule']!r} asks of every step); use step_rule='divergence' or control_variate=False"
        )
    check_choice("confidence", values["confidence"], CONFIDENCE_FORMS)
    check_choice("estimator", values.get("estimator", "is"), ESTIMATORS)
    if values.get("estimator") == "pdis":
        check_per_decision_settings(values["alpha"], values["power"])
        if values.get("direction", "gradient") == "scaled":
            raise ValueError("direction: 'scaled' is not available with estimator='pdis'; use 'gradient' or 'natural'")
    credit = values.get("per_step_credit", "moment")
    check_choice("per_step_credit", credit, PER_STEP_CREDITS)
    _check_advantage_settings(values, credit)
    if credit != "moment" and not (values.get("estimator") == "pdis" and control_variate):
        raise ValueError(
            f"per_step_credit: {credit!r} needs estimator='pdis' and control_variate=True (its factors weight the "
            "per-decision credits beside their baseline); use those or per_step_credit='moment'"
        )
    discount = values.get("credit_discount", 1.0)
    if not 0.0 < check_real("credit_discount", discount) <= 1.0:
        raise ValueError(f"credit_discount must lie in (0, 1] (1: no discount), got {discount!r}")
    if discount != 1.0 and credit not in ("policy_gradient", "advantage"):
        raise ValueError(
            f"credit_discount: {discount!r} has an effect only with per_step_credit 'policy_gradient' or 'advantage', not "
            f"{credit!r}; use one of those or credit_discount=1.0"
        )


def _check_saved_critic(saved_state: dict[str, Any], critic: StateValueFunction, exact_match: bool) -> None:
    """Refuse a saved critic whose layers (the keys given, all of them with ``exact_match``) or time scale differ."""
    own_state = critic.state_dict()
    saved = {key: tuple(value.shape) for key, value in saved_state.items()}
    own = {key: tuple(value.shape) for key, value in own_state.items()}
    if exact_match:
        differs = saved != own
    else:
        differs = any(key not in own or own[key] != shape for key, shape in saved.items())
    if differs:
        raise CriticMismatchError(
            f"critic_kwargs: the saved critic's layers {saved} differ from this model's {own}; load it with the "
            "critic_kwargs it was saved with"
        )
    if "time_scale" in saved_state and float(saved_state["time_scale"]) != float(own_state["time_scale"]):
        raise CriticMismatchError(
            f"critic_kwargs: the saved critic reads the time step divided by {float(saved_state['time_scale']):g}, this "
            f"model's by {float(own_state['time_scale']):g} (time_scale); load it with the time_scale it was saved with"
        )


def _check_advantage_settings(values: dict[str, Any], credit: str) -> None:
    """``credit_lambda`` and ``critic_kwargs``: in range, and given only with ``per_step_credit="advantage"``."""
    credit_lambda = values.get("credit_lambda")
    if credit_lambda is not None and not 0.0 <= check_real("credit_lambda", credit_lambda) <= 1.0:
        raise ValueError(f"credit_lambda must be None (0.95, SB3's default) or lie in [0, 1], got {credit_lambda!r}")
    critic_kwargs = values.get("critic_kwargs")
    check_critic_kwargs(critic_kwargs)
    if credit != "advantage" and (credit_lambda is not None or critic_kwargs is not None):
        name = "credit_lambda" if credit_lambda is not None else "critic_kwargs"
        raise ValueError(
            f"{name}: has an effect only with per_step_credit='advantage' (the learned value's advantage credit), not "
            f"{credit!r}; use per_step_credit='advantage' or {name}=None"
        )


def _check_divergence_thresholds(values: dict[str, Any]) -> None:
    """The checks of ``max_log_divergence``, its per-step and scheduled forms, and ``max_start_log_divergence``."""
    if not check_real("max_log_divergence", values["max_log_divergence"]) > 0.0:
        raise ValueError(
            f"max_log_divergence must be > 0 (default log of the float32 max), got {values['max_log_divergence']!r}"
        )
    per_step = values.get("max_log_divergence_per_step")
    if per_step is not None and not (check_real("max_log_divergence_per_step", per_step) > 0.0 and math.isfinite(per_step)):
        raise ValueError(f"max_log_divergence_per_step must be None or a finite number > 0, got {per_step!r}")
    if per_step is not None and values["step_rule"] == "bound":
        raise ValueError(
            "max_log_divergence_per_step: a divergence threshold has no effect with step_rule='bound' (which compares "
            "bounds); use step_rule 'divergence' or 'trust_region', or max_log_divergence_per_step=None"
        )
    final = values.get("max_log_divergence_final")
    if final is not None:
        if not (check_real("max_log_divergence_final", final) > 0.0 and math.isfinite(final)):
            raise ValueError(f"max_log_divergence_final must be None or a finite number > 0, got {final!r}")
        if not math.isfinite(values["max_log_divergence"]):
            raise ValueError(
                "max_log_divergence_final: the schedule starts at max_log_divergence, which must then be finite, got "
                f"{values['max_log_divergence']!r}"
            )
        if per_step is not None:
            raise ValueError(
                "max_log_divergence_final: a schedule of max_log_divergence cannot be combined with "
                "max_log_divergence_per_step (which replaces it); set one of them to None"
            )
        if values["step_rule"] == "bound":
            raise ValueError(
                "max_log_divergence_final: a divergence threshold has no effect with step_rule='bound' (which compares "
                "bounds); use step_rule 'divergence' or 'trust_region', or max_log_divergence_final=None"
            )
    start_limit = values.get("max_start_log_divergence")
    if start_limit is not None and not (
        check_real("max_start_log_divergence", start_limit) > 0.0 and math.isfinite(start_limit)
    ):
        raise ValueError(
            "max_start_log_divergence must be None or a finite number > 0 (the original's float32 limit: LOG_FLOAT32_MAX / 2 "
            f"≈ 44.36), got {start_limit!r}"
        )


__all__ = ["ESTIMATORS", "PO2PE", "check_hyperparameters"]
