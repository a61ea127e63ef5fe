"""
PDIS-PO²PE's objective on the memory (thesis §5.4, bound "pdis-max"): the upper confidence bound on the second
moment, under the behavioural policy ν, of the per-decision importance-sampling estimate of the target's return.
The derivation and its assumptions are in ``docs/pdis.md``; the math in :mod:`sb3_po2pe.common.importance_sampling`.
"""

import math

import numpy as np
import torch as th

from sb3_po2pe.common.importance_sampling import (
    BoundTerms,
    gaussian_log_prob,
    log_gaussian_penalty_integral,
    log_mixture_density,
    log_moment_weights,
    log_prefix_densities,
    pad_steps,
    per_decision_bound,
    step_positions,
)
from sb3_po2pe.common.memory import BatchMemory
from sb3_po2pe.common.policies import GaussianPolicy
from sb3_po2pe.po2pe.offline_optimisation import RenyiBoundObjective, flat_gradient, objective_log_h


def check_per_decision_settings(alpha: float, power: float) -> None:
    """
    The per-decision objective is the second moment of an estimate that is linear in the rewards: α = 2 and h = Id.

    :raises ValueError: naming ``alpha`` or ``power`` otherwise
    """
    if alpha != 2.0:
        raise ValueError(
            f"alpha must be 2 with estimator='pdis' (the per-decision objective is a second moment), got {alpha!r}"
        )
    if power != 1.0:
        raise ValueError(f"power must be 1 with estimator='pdis' (h = Id: the rewards are weighted one by one), got {power!r}")


def objective_log_rewards(rewards: np.ndarray, positions: np.ndarray, gamma: float, shift_return: bool) -> np.ndarray:
    """
    ``log ρ_t`` per stored step (P.0): ``ρ_t = γ^t (r_t - min r)`` with ``shift_return`` (the minimum over every step
    in the memory: the reward function translated to be non-negative, thesis §4.1), else ``ρ_t = γ^t r_t``;
    ``-inf`` where ρ_t = 0.

    :param rewards: shape ``(T,)``, the stored rewards
    :param positions: shape ``(T,)``, the time step of each within its trajectory
    :param gamma: discount factor
    :param shift_return: translate the rewards by their minimum
    :raises ValueError: on a negative reward without ``shift_return``
    """
    if not np.isfinite(rewards).all():
        raise ValueError("memory: a stored reward is NaN or infinite")
    if not shift_return and (rewards < 0).any():
        raise ValueError(
            f"shift_return: a reward of {rewards.min():.6g} is negative, but estimator='pdis' needs r_t >= 0; "
            "pass shift_return=True (r_t - min r over the memory's steps)"
        )
    # the translation (and the log) of IS-PO²PE's returns, applied to the rewards with h = Id
    return objective_log_h(rewards, 1.0, shift_return) + positions * math.log(gamma)


class PerDecisionBoundObjective:
    """
    The bound "pdis-max" (P.8 of ``docs/pdis.md``) on the trajectories of a memory as a function of ν, for a fixed
    target policy, with the interface of :class:`~sb3_po2pe.po2pe.offline_optimisation.RenyiBoundObjective`
    (``evaluate``, ``admissible``, ``informative``), whose set-up it reuses: the memory as float64 tensors and
    the target's and the mixture components' means at every stored state. What does not depend on ν (prefix
    log-densities of the target and of the mixture, the integrals ``c2``) is computed once here.

    :param policy: the policy (evaluated in float64 on the CPU, see ``RenyiBoundObjective``)
    :param memory: the batches (all of them form the mixture Φ); they must hold per-step rewards
    :param target_parameters: flat optimised parameters of the target policy θ_i
    :param target_log_std: its log-stds
    :param alpha: moment order; 2 only
    :param delta: confidence δ
    :param penalization: add the confidence term
    :param confidence: ``"cantelli"`` or ``"bernstein"``
    :param power: β of ``h = R^β``; 1 only
    :param shift_return: translate the rewards by their minimum over the memory's steps
    :param gamma: discount of the rewards, ``ρ_t = γ^t r_t``
    """

    def __init__(
        self,
        policy: GaussianPolicy,
        memory: BatchMemory,
        target_parameters: np.ndarray,
        target_log_std: np.ndarray,
        alpha: float = 2.0,
        delta: float = 0.99,
        penalization: bool = True,
        confidence: str = "cantelli",
        power: float = 1.0,
        shift_return: bool = False,
        gamma: float = 1.0,
    ):
        check_per_decision_settings(alpha, power)
        self.delta, self.penalization, self.confidence = delta, penalization, confidence
        rewards = memory.concatenated_rewards()
        _, _, index, _ = memory.concatenated()
        n_trajectories = int(index.max()) + 1
        positions = step_positions(th.as_tensor(index, dtype=th.long), n_trajectories)
        log_rewards = objective_log_rewards(rewards, positions.numpy(), gamma, shift_return)  # raises before any work
        self.trajectories = RenyiBoundObjective(
            policy, memory, target_parameters, target_log_std, alpha, delta, penalization, confidence, 1.0, shift_return
        )
        t = self.trajectories
        horizon = int(positions.max()) + 1
        self._layout = (t.index, positions, t.n_trajectories, horizon)

        self.log_rewards = self.padded(th.as_tensor(log_rewards), fill=-math.inf)  # (N, H), log ρ_t
        # ρ̄_t: the largest ρ_t at time t over the memory, on the steps a trajectory has (P.7)
        alive = th.arange(horizon)[None, :] < th.bincount(t.index, minlength=t.n_trajectories)[:, None]
        bounds = self.log_rewards.max(dim=0, keepdim=True).values.expand_as(self.log_rewards)
        self.log_reward_bounds = th.where(alive, bounds, th.full_like(bounds, -math.inf))
        with th.no_grad():
            self.log_p_prefix = log_prefix_densities(self.padded(gaussian_log_prob(t.actions, t.mean_p, t.log_std_p)))
            log_q_k = gaussian_log_prob(t.actions, t.mean_k, t.log_std_k)  # (K, T)
            log_phi_prefix = log_mixture_density(log_prefix_densities(self.padded(log_q_k)))  # balance heuristic per prefix
            self.log_u = self.log_p_prefix - log_phi_prefix  # (N, H): prefix MIS weights p / Φ (P.3)
            # c2 = ∫ p² / q_k per state (Appendix A.4 with α = 1; it does not depend on ν)
            self.log_c2 = self.padded(
                log_gaussian_penalty_integral(
                    t.mean_p[None], t.log_std_p, t.mean_k, t.log_std_k, t.mean_p[None], t.log_std_p, alpha=1.0
                )
            )

    def padded(self, per_step: th.Tensor, fill: float = 0.0) -> th.Tensor:
        """Per-step values ``(..., T)`` of the memory as ``(..., N, H)`` (:func:`pad_steps`)."""
        return pad_steps(per_step, *self._layout, fill=fill)

    def admissible(self, vector: th.Tensor) -> bool:
        """As :meth:`RenyiBoundObjective.admissible` (α = 2): then ``c2`` with ``q_k = q_ν`` is finite too."""
        return self.trajectories.admissible(vector)

    @property
    def informative(self) -> bool:
        """False when every ρ_t is 0 (e.g. all rewards equal under ``shift_return``): no direction to follow."""
        return bool(th.isfinite(self.log_rewards).any())

    def evaluate(self, vector: th.Tensor, with_grad: bool = False) -> tuple[BoundTerms, th.Tensor | None]:
        """
        The bound at ν = ``vector``, and with ``with_grad`` the gradient of ``log L`` (the direction of the gradient
        of ``L``, free of overflow).
        """
        t = self.trajectories
        vector = vector.detach().to(th.float64)
        with th.set_grad_enabled(with_grad):
            mean_nu = t.mean_actions(vector)
            log_std_nu = t.policy.log_std
            log_q_prefix = log_prefix_densities(self.padded(gaussian_log_prob(t.actions, mean_nu, log_std_nu)))
            log_c4 = log_gaussian_penalty_integral(
                t.mean_p[None], t.log_std_p, t.mean_k, t.log_std_k, mean_nu[None], log_std_nu, 2.0
            )  # (K, T): c4 = ∫ p⁴ / (q_k q_ν²), Appendix A.4
            terms = per_decision_bound(
                self.log_rewards,
                self.log_reward_bounds,
                self.log_p_prefix - log_q_prefix,
                self.log_u,
                self.padded(log_c4),
                self.log_c2,
                log_moment_weights(t.log_p, log_q_prefix[:, -1], t.log_phi, 2.0),
                self.delta,
                self.penalization,
                self.confidence,
            )
        grad = flat_gradient(terms.log_bound, t.params) if with_grad else None
        return BoundTerms(*(term.detach() for term in terms)), grad
