"""The POIS surrogate on one batch, as a function of the candidate target parameters θ' (float64)."""

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_po2pe.common.importance_sampling import (
    POISTerms,
    gaussian_log_prob,
    log_gaussian_renyi,
    pois_bound,
    trajectory_sums,
)
from sb3_po2pe.common.memory import Batch
from sb3_po2pe.common.policies import GaussianPolicy, float64_copy


class POISSurrogate:
    """
    ``L(θ'/θ)`` (:func:`~sb3_po2pe.common.importance_sampling.pois_bound`) on the episodes of one batch collected
    with the behavioural policy θ: everything that does not depend on θ' (the behavioural log-densities and means
    at the stored states, the returns) is computed once here, in float64.

    :param policy: the policy; evaluated in float64 on the CPU (a float64 CPU policy is used in place, its
        parameters overwritten; any other is copied first)
    :param batch: the episodes and the behavioural parameters that produced them
    :param delta: confidence δ of the bound
    :param bound: ``"max-d2"``, ``"std-d2"`` or ``"J"``
    :param shift_return: use ``R - min R`` (over the batch) as the returns, as the authors' code optionally does
    """

    def __init__(self, policy: GaussianPolicy, batch: Batch, delta: float, bound: str = "max-d2", shift_return: bool = False):
        self.delta, self.bound = delta, bound
        is_float64_cpu = policy.log_std.dtype == th.float64 and policy.log_std.device.type == "cpu"
        self.policy = policy if is_float64_cpu else float64_copy(policy)
        self.params = self.policy.optimised_parameters()
        observations = th.as_tensor(batch.observations)
        # Box observations once in float64 (the policy's precision here), not at every evaluation
        self.observations = observations.double() if isinstance(policy.observation_space, spaces.Box) else observations
        self.actions = th.as_tensor(batch.actions, dtype=th.float64)
        self.index = th.as_tensor(batch.episode_index, dtype=th.long)
        self.n_trajectories = batch.n_episodes
        returns = np.asarray(batch.returns, dtype=np.float64)
        self.returns = th.as_tensor(returns - returns.min() if shift_return else returns)
        with th.no_grad():
            self.mean_b = self.policy.mean_actions_at(th.as_tensor(batch.parameters, dtype=th.float64), self.observations)
            self.log_std_b = th.as_tensor(batch.log_std, dtype=th.float64)
            self.log_b = self.trajectory_log_density(self.mean_b, self.log_std_b)

    def trajectory_log_density(self, mean: th.Tensor, log_std: th.Tensor) -> th.Tensor:
        """``log p(τ) = Σ_t log π(a_t|s_t)`` (policy terms only, eq. 3.11) for every stored trajectory."""
        return trajectory_sums(gaussian_log_prob(self.actions, mean, log_std), self.index, self.n_trajectories)

    def evaluate(self, vector: th.Tensor, with_grad: bool = False) -> tuple[POISTerms, th.Tensor | None]:
        """
        The surrogate at θ' = ``vector``, and with ``with_grad`` its gradient with respect to θ' (the plain gradient,
        as the thesis's runs of the original code used).
        """
        vector = vector.detach().to(th.float64)
        with th.set_grad_enabled(with_grad):
            mean_t = self.policy.mean_actions_at(vector, self.observations)
            log_std_t = self.policy.log_std
            log_d_steps = log_gaussian_renyi(mean_t, log_std_t, self.mean_b, self.log_std_b, 2.0)
            terms = pois_bound(
                self.trajectory_log_density(mean_t, log_std_t),
                self.log_b,
                self.returns,
                log_d_steps,
                self.index,
                self.delta,
                self.bound,
            )
        grad = None
        if with_grad:
            grads = th.autograd.grad(terms.bound, self.params, allow_unused=True)
            pairs = zip(grads, self.params, strict=True)
            grad = th.cat([th.zeros_like(p).flatten() if g is None else g.flatten() for g, p in pairs])
        return POISTerms(*(t.detach() for t in terms)), grad
