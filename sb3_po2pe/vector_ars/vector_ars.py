"""
sb3-contrib's ARS whose candidates are evaluated together, one episode per sub-environment of one vector env.
"""

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import ARS
from sb3_contrib.ars.policies import ARSLinearPolicy, ARSPolicy
from sb3_contrib.common.vec_env.async_eval import AsyncEval
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, is_vecenv_wrapped
from torch import nn


@dataclass(frozen=True)
class CandidateEpisodes:
    """
    The episodes of one evaluation of the candidates (one ARS update), candidate after candidate.

    :param episode_rewards: the return of each episode (float)
    :param lengths: the length of each episode (steps)
    """

    episode_rewards: np.ndarray
    lengths: np.ndarray


class VectorARS(ARS):
    """
    Augmented Random Search (sb3-contrib's :class:`~sb3_contrib.ARS`) with its ``2 n_delta`` candidates evaluated
    side by side on the sub-environments of one VecEnv.

    sb3-contrib's synchronous ARS evaluates the candidates one after the other with
    :func:`~stable_baselines3.common.evaluation.evaluate_policy`: one policy call and one environment step at a time.
    Here every sub-environment plays one episode of one candidate at a time (the ``pop_size * n_eval_episodes``
    episodes, candidate after candidate, go to the sub-environments as they become free), and a step of the VecEnv
    steps all of them at once, each candidate's policy called once on the observations of its sub-environments. On
    the package's native vector envs (``n_envs = pop_size * n_eval_episodes``) the whole evaluation is then about one
    episode's worth of vector steps. sb3-contrib's own linear policies on flat observations
    (``LinearPolicy`` without squashing) are applied to all sub-environments in one product, in float64 on the float32
    observations the policy sees, then rounded to float32 and clipped. Everything else — the perturbations, the
    top-``n_top`` selection, the step scaled by the returns' std, ``alive_bonus_offset``, the Monitor-like episode log
    and the logger — is ARS's, unchanged.

    The evaluation computes what :meth:`ARS.evaluate_candidates` computes: each candidate's return is the sum of the
    returns of ``n_eval_episodes`` complete episodes from a reset, with the deterministic policy and the action
    clipped (or unsquashed) as ``BasePolicy.predict`` does, the Monitor's episode return where the env is
    Monitor-wrapped (as ``evaluate_policy`` uses it), and ``num_timesteps`` grows by the steps of those episodes; the
    episode log and the update follow. It is the same computation up to the floating-point rounding of the policy's
    output: a batch of rows (the product above, or several sub-environments of one candidate) rounds differently
    from one row at a time by about 1e-7, which on a chaotic task (MuJoCo's) grows into other episodes, as another
    seed would, so the runs are the same in distribution, not bit for bit. Tested against sb3-contrib's evaluation
    on a deterministic, non-chaotic task: the same steps, episode log and returns (to the last bit where each
    candidate's policy sees one row at a time). The episodes start from the VecEnv's resets: the first ones from the
    ``reset()`` at the start of the evaluation, the others from the sub-environment's automatic reset. A
    sub-environment without an episode to play is stepped along with a zero action (clipped to the action space)
    and its steps are not counted; where such an idle sub-environment finishes an episode, the Monitor file records
    it, so the candidates' own episodes of the last evaluation are in :attr:`last_batch`. The callback's
    ``on_step`` is called once per step of the VecEnv (SB3's convention for a VecEnv; sb3-contrib's synchronous
    evaluation calls it once per environment step), after ``num_timesteps`` has grown by the candidates' steps in it.

    With ``VecNormalize`` and several sub-environments the idle ones would update the normalisation statistics, so
    that combination is refused (:class:`ValueError`); with one environment VectorARS plays the candidates one after
    the other, as sb3-contrib does. With ``async_eval`` (several processes), the evaluation is sb3-contrib's
    asynchronous one, unchanged.

    Every parameter is :class:`~sb3_contrib.ARS`'s.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        #: the candidates' episodes of the last evaluation (returns and lengths, candidate after candidate)
        self.last_batch: CandidateEpisodes | None = None
        self._candidate_policies: list[ARSPolicy] = []
        self._check_env()

    def _check_env(self) -> None:
        """Refuse VecNormalize with several sub-environments (the idle ones would update its statistics)."""
        if self.env is not None and self._vec_normalize_env is not None and self.env.num_envs > 1:
            raise ValueError(
                f"env: VectorARS with VecNormalize needs n_envs=1 (got {self.env.num_envs}): sub-environments without a "
                "candidate's episode to play would update the normalisation statistics; use one environment or "
                "sb3-contrib's ARS"
            )

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        self._check_env()

    def _policies_for(self, candidate_weights: th.Tensor) -> list[ARSPolicy]:
        """One policy per candidate (copies of :attr:`policy`, made once), holding that candidate's weights."""
        while len(self._candidate_policies) < len(candidate_weights):
            policy = copy.deepcopy(self.policy)
            assert isinstance(policy, ARSPolicy)
            self._candidate_policies.append(policy)
        policies = self._candidate_policies[: len(candidate_weights)]
        for policy, weights in zip(policies, candidate_weights, strict=True):
            policy.load_from_vector(weights.cpu())
            policy.set_training_mode(False)
        return policies

    @staticmethod
    def _linear_weights(policies: list[ARSPolicy]) -> tuple[np.ndarray, np.ndarray] | None:
        """
        The candidates' weights ``(pop_size, action_dim, obs_dim)`` and biases ``(pop_size, action_dim)`` (float64)
        where their policies are linear maps of the flattened observation to a clipped Box action
        (sb3-contrib's ``LinearPolicy`` without squashing); None otherwise.
        """
        policy = policies[0]
        net = policy.action_net
        if not (
            type(policy) in (ARSPolicy, ARSLinearPolicy)  # a subclass may change forward() or the features
            and not is_image_space(policy.observation_space)  # (images are scaled by 1/255 first)
            and isinstance(policy.action_space, spaces.Box)
            and isinstance(policy.observation_space, spaces.Box)
            and not policy.squash_output
            and isinstance(policy.features_extractor, FlattenExtractor)
            and len(net) == 1
            and isinstance(net[0], nn.Linear)
        ):
            return None
        layers: list[nn.Linear] = [p.action_net[0] for p in policies]  # type: ignore[misc]
        weights = np.stack([layer.weight.detach().cpu().numpy() for layer in layers]).astype(np.float64)
        bias = np.stack(
            [np.zeros(weights.shape[1]) if layer.bias is None else layer.bias.detach().cpu().numpy() for layer in layers]
        )
        return weights, bias.astype(np.float64)

    @staticmethod
    def _actions(policy: ARSPolicy, observations: np.ndarray) -> np.ndarray:
        """The deterministic actions of ``policy`` on some rows of observations, post-processed as ``predict`` does."""
        obs_tensor, _ = policy.obs_to_tensor(observations)
        with th.no_grad():
            tensor = policy._predict(obs_tensor, deterministic=True)
        space = policy.action_space
        actions: np.ndarray = tensor.cpu().numpy().reshape((-1, *(space.shape or ())))
        if isinstance(space, spaces.Box):
            if policy.squash_output:
                return policy.unscale_action(actions)
            return np.clip(actions, space.low, space.high)
        return actions

    def evaluate_candidates(
        self, candidate_weights: th.Tensor, callback: BaseCallback, async_eval: AsyncEval | None
    ) -> th.Tensor:
        """
        Evaluate each candidate on ``n_eval_episodes`` episodes, the candidates side by side on the sub-environments.

        :param candidate_weights: the candidates' weights, one row each
        :param callback: called at every step of the VecEnv (after ``num_timesteps`` has grown by the steps of the
            candidates' episodes in it)
        :param async_eval: sb3-contrib's asynchronous evaluation (then used unchanged), or None
        :return: the return of each candidate
        """
        if async_eval is not None:
            self.last_batch = None
            return super().evaluate_candidates(candidate_weights, callback, async_eval)
        env = self.env
        assert isinstance(env, VecEnv)
        pop_size, n_eval = len(candidate_weights), self.n_eval_episodes
        n_jobs, n_envs = pop_size * n_eval, env.num_envs
        policies = self._policies_for(candidate_weights)
        monitored = is_vecenv_wrapped(env, VecMonitor) or bool(env.env_is_wrapped(Monitor)[0])
        self.ep_info_buffer = []  # type: ignore[assignment]  # as ARS: the log shows the mean over one evaluation
        callback.on_rollout_start()

        # job j: episode j % n_eval of candidate j // n_eval; a sub-environment plays one job at a time
        job_of_env = np.full(n_envs, -1, dtype=np.int64)
        first = min(n_envs, n_jobs)
        job_of_env[:first] = np.arange(first)
        next_job, finished = first, 0
        job_returns = np.zeros(n_jobs)
        job_lengths = np.zeros(n_jobs, dtype=np.int64)
        running_returns = np.zeros(n_envs)
        running_lengths = np.zeros(n_envs, dtype=np.int64)
        idle_action = self._idle_action()
        linear = self._linear_weights(policies)
        observations = env.reset()
        assigned = True  # the jobs of the sub-environments changed since the last step
        while finished < n_jobs:
            if assigned:
                active = job_of_env >= 0
                candidate_of_env = np.where(active, job_of_env // n_eval, -1)
                candidates = np.unique(candidate_of_env[active]).tolist()
                if linear is not None:  # each sub-environment's candidate's map (zero for the idle ones)
                    rows_weight = np.where(active[:, None, None], linear[0][np.maximum(candidate_of_env, 0)], 0.0)
                    rows_bias = np.where(active[:, None], linear[1][np.maximum(candidate_of_env, 0)], 0.0)
                assigned = False
            if linear is not None:
                # the linear policies of all candidates in one product, in float64 on the float32 observations the
                # policies would see, then clipped as predict() clips (an idle sub-environment gets clip(0))
                obs = np.asarray(observations, dtype=np.float32).reshape(n_envs, -1).astype(np.float64)
                mean = np.einsum("nij,nj->ni", rows_weight, obs) + rows_bias
                space = self.action_space
                assert isinstance(space, spaces.Box)
                actions = np.clip(mean.astype(np.float32).reshape((n_envs, *space.shape)), space.low, space.high)
            else:
                actions = np.repeat(idle_action[None], n_envs, axis=0)
                for candidate in candidates:
                    rows = np.flatnonzero(candidate_of_env == candidate)
                    actions[rows] = self._actions(policies[candidate], np.asarray(observations)[rows])
            observations, rewards, dones, infos = env.step(actions)
            running_returns[active] += rewards[active]
            running_lengths[active] += 1
            self.num_timesteps += int(active.sum())
            callback.on_step()
            for i in np.flatnonzero(dones & active).tolist():
                episode = infos[i].get("episode") if monitored else None
                if monitored and episode is None:
                    continue  # as evaluate_policy: a done without the Monitor's episode end (e.g. a lost life) goes on
                job = int(job_of_env[i])
                job_returns[job] = float(episode["r"]) if episode is not None else running_returns[i]
                job_lengths[job] = int(episode["l"]) if episode is not None else running_lengths[i]
                finished += 1
                running_returns[i], running_lengths[i] = 0.0, 0
                job_of_env[i] = next_job if next_job < n_jobs else -1
                next_job += 1
                assigned = True

        candidate_returns = th.zeros(pop_size, device=self.device)
        for candidate in range(pop_size):
            episodes = slice(candidate * n_eval, (candidate + 1) * n_eval)
            rewards_c, lengths_c = job_returns[episodes], job_lengths[episodes]
            # as ARS: Python sums of the episodes' returns and lengths
            candidate_returns[candidate] = sum(rewards_c.tolist()) + self.alive_bonus_offset * sum(lengths_c.tolist())
            self._mimic_monitor_wrapper(rewards_c.tolist(), lengths_c.tolist())
        self.last_batch = CandidateEpisodes(job_returns, job_lengths)
        callback.on_rollout_end()
        return candidate_returns

    def _idle_action(self) -> np.ndarray:
        """The action of a sub-environment without an episode to play: zero, clipped to the action space."""
        space = self.action_space
        zero = np.zeros(space.shape or (), dtype=space.dtype or np.float32)
        if isinstance(space, spaces.Box):
            return np.clip(zero, space.low, space.high)
        return zero

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_candidate_policies", "last_batch"]
