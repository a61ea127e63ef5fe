"""
PDIS-PO²PE's objective on the memory (thesis §5.4, bound "pdis-max"): the upper confidence bound on the second
moment, under the behavioural policy ν, of the per-decision importance-sampling estimate of the target's return.
The derivation and its assumptions are in ``docs/pdis.md``; the math in :mod:`sb3_po2pe.common.importance_sampling`.
"""

import math

import numpy as np
import torch as th

from sb3_po2pe.common.importance_sampling import (
    PER_STEP_CREDITS,
    BoundTerms,
    PerDecisionTerms,
    TrajectoryBlocks,
    gaussian_log_prob,
    generalised_advantages,
    log_gaussian_penalty_integral,
    log_mixture_density,
    log_moment_weights,
    log_prefix_densities,
    per_decision_bound_from_terms,
    per_decision_control_variate,
    per_decision_credit_scale,
    per_decision_reward_to_go,
    per_decision_trajectory_terms,
    temporal_differences,
)
from sb3_po2pe.common.memory import BatchMemory
from sb3_po2pe.common.policies import GaussianPolicy
from sb3_po2pe.common.validation import check_bool, check_choice
from sb3_po2pe.po2pe.offline_optimisation import (
    LinearRenyiBoundObjective,
    RenyiBoundObjective,
    flat_gradient,
    objective_log_h,
)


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
    log-densities of the target and of the mixture, the integrals ``c2``) is computed once here. The running sums
    along the trajectories work on :class:`~sb3_po2pe.common.importance_sampling.TrajectoryBlocks`, blocks of
    trajectories of similar lengths: the memory it takes grows with the stored steps (less than twice them padded),
    not with N × the longest episode.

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
    :param control_variate: beyond the thesis: the gradient of :meth:`evaluate` subtracts the per-time-step control
        variate of :func:`~sb3_po2pe.common.importance_sampling.per_decision_control_variate` from the moment estimate's
        part (P.10; the bound itself is unchanged)
    :param per_step_credit: beyond the thesis, with ``control_variate``: ``"moment"`` (default) credits each step's action
        as the bound's gradient does; ``"return"`` divides every step's credit by that step's scale of the reward-to-go
        (:func:`~sb3_po2pe.common.importance_sampling.per_decision_credit_scale`, P.11), so that all time steps weigh
        alike; ``"policy_gradient"`` replaces the direction by the per-decision policy gradient of the return at ν, each
        action credited with the (``credit_discount``-discounted) rewards that follow it, minus the per-time-step
        baseline (P.12); the bound then only sets the step's length (through the divergence rule); ``"advantage"``,
        the same with each action credited with the per-decision generalised advantage estimate on the learned values
        ``step_values`` (:func:`~sb3_po2pe.common.importance_sampling.generalised_advantages`, P.13)
    :param credit_discount: the discount of the reward-to-go with ``per_step_credit="policy_gradient"`` or of the
        temporal differences with ``"advantage"``, in (0, 1]
    :param step_values: with ``per_step_credit="advantage"``: ``V(s_t)`` at every stored step, shape ``(T,)`` in the
        memory's order
    :param credit_lambda: λ of the advantage estimate, in [0, 1]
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
        control_variate: bool = False,
        per_step_credit: str = "moment",
        credit_discount: float = 1.0,
        step_values: np.ndarray | None = None,
        credit_lambda: float = 1.0,
    ):
        check_per_decision_settings(alpha, power)
        check_bool("control_variate", control_variate)
        check_choice("per_step_credit", per_step_credit, PER_STEP_CREDITS)
        if per_step_credit != "moment" and not control_variate:
            raise ValueError(
                f"per_step_credit: {per_step_credit!r} needs control_variate=True (its factors are fitted beside the "
                "baseline's); use control_variate=True or per_step_credit='moment'"
            )
        if not 0.0 < float(credit_discount) <= 1.0:
            raise ValueError(f"credit_discount must lie in (0, 1], got {credit_discount!r}")
        if not 0.0 <= float(credit_lambda) <= 1.0:
            raise ValueError(f"credit_lambda must lie in [0, 1], got {credit_lambda!r}")
        if (step_values is None) != (per_step_credit != "advantage"):
            raise ValueError("step_values: give the values V(s_t) with per_step_credit='advantage', and only then")
        self.control_variate = bool(control_variate)
        self.per_step_credit, self.credit_discount = per_step_credit, float(credit_discount)
        self.credit_lambda = float(credit_lambda)
        self.delta, self.penalization, self.confidence = delta, penalization, confidence
        rewards = memory.concatenated_rewards()
        _, _, index, _ = memory.concatenated()
        self._episode_index = th.as_tensor(index, dtype=th.long)
        self._natural_setup = (policy, memory, target_parameters, target_log_std)
        self._shift_return = bool(shift_return)
        self._linear: LinearRenyiBoundObjective | None = None
        #: the trajectories in blocks of similar lengths: the padded size stays below twice the stored steps
        self.blocks = TrajectoryBlocks(th.as_tensor(index, dtype=th.long), int(index.max()) + 1)
        log_rewards = objective_log_rewards(rewards, self.blocks.positions.numpy(), gamma, shift_return)  # raises early
        #: the stored rewards, untranslated and undiscounted: the policy-gradient credit's (it needs no r >= 0, and a
        #: translation would reward or punish the episode's length where it depends on the policy)
        self._rewards = th.as_tensor(rewards, dtype=th.float64)
        #: with the advantage credit, the temporal differences δ of every stored step (they do not depend on ν)
        self._deltas = None
        if step_values is not None:
            values = th.as_tensor(np.asarray(step_values, dtype=np.float64))
            if values.shape != self._rewards.shape or not th.isfinite(values).all():
                raise ValueError(
                    f"step_values: need one finite value per stored step, shape {tuple(self._rewards.shape)}, got shape "
                    f"{tuple(values.shape)}" + ("" if values.shape != self._rewards.shape else " with NaN or inf")
                )
            self._deltas = temporal_differences(
                self._rewards, values, self._episode_index, self.blocks.positions, self.blocks.horizon, self.credit_discount
            )
        self.trajectories = RenyiBoundObjective(
            policy, memory, target_parameters, target_log_std, alpha, delta, penalization, confidence, 1.0, shift_return
        )
        t = self.trajectories
        flat_log_rewards = th.as_tensor(log_rewards)
        self._informative = bool(th.isfinite(flat_log_rewards).any())
        self.log_rewards = self.blocks.pad(flat_log_rewards, fill=-math.inf)  # per block (N_b, H_b), log ρ_t
        # ρ̄_t: the largest ρ_t at time t over the memory, on the steps a trajectory has (P.7)
        self.log_reward_bounds = self.blocks.pad(self.blocks.per_time_step_max(flat_log_rewards), fill=-math.inf)
        with th.no_grad():
            self.log_p_prefix = [
                log_prefix_densities(b) for b in self.blocks.pad(gaussian_log_prob(t.actions, t.mean_p, t.log_std_p))
            ]
            log_q_k = gaussian_log_prob(t.actions, t.mean_k, t.log_std_k)  # (K, T)
            # balance heuristic per prefix: p / Φ over prefixes (P.3)
            self.log_u = [
                log_p - log_mixture_density(log_prefix_densities(log_q))
                for log_p, log_q in zip(self.log_p_prefix, self.blocks.pad(log_q_k), strict=True)
            ]
            # c2 = ∫ p² / q_k per state (Appendix A.4 with α = 1; it does not depend on ν)
            self.log_c2 = self.blocks.pad(
                log_gaussian_penalty_integral(
                    t.mean_p[None], t.log_std_p, t.mean_k, t.log_std_k, t.mean_p[None], t.log_std_p, alpha=1.0
                )
            )

    def natural_gradient(self, vector: th.Tensor, grad: th.Tensor) -> th.Tensor:
        """
        ``F^-1 grad`` (``direction="natural"``, beyond the thesis): the policy's Fisher information averaged over the
        memory's states, as :meth:`LinearRenyiBoundObjective.natural_gradient` (whose objective is built once, for its
        Gram matrix of the observations; it raises for a policy whose mean is not linear).
        """
        if self._linear is None:
            # shift_return as here: PDIS allows negative rewards with it, whose returns the IS objective would refuse
            self._linear = LinearRenyiBoundObjective(
                *self._natural_setup, alpha=2.0, delta=self.delta, shift_return=self._shift_return
            )
        return self._linear.natural_gradient(vector, grad)

    def admissible(self, vector: th.Tensor) -> bool:
        """As :meth:`RenyiBoundObjective.admissible` (α = 2): then ``c2`` with ``q_k = q_ν`` is finite too."""
        return self.trajectories.admissible(vector)

    @property
    def informative(self) -> bool:
        """False when every ρ_t is 0 (e.g. all rewards equal under ``shift_return``): no direction to follow."""
        return self._informative

    def evaluate(self, vector: th.Tensor, with_grad: bool = False) -> tuple[BoundTerms, th.Tensor | None]:
        """
        The bound at ν = ``vector``, and with ``with_grad`` the gradient of ``log L`` (the direction of the gradient
        of ``L``, free of overflow). The per-trajectory pieces are computed block by block (:class:`TrajectoryBlocks`).
        """
        t = self.trajectories
        vector = vector.detach().to(th.float64)
        with th.set_grad_enabled(with_grad):
            mean_nu = t.mean_actions(vector)
            log_std_nu = t.policy.log_std
            log_q_flat = gaussian_log_prob(t.actions, mean_nu, log_std_nu)  # (T,): log q_ν(a_j|s_j)
            log_q_steps = self.blocks.pad(log_q_flat)
            log_c4 = self.blocks.pad(
                log_gaussian_penalty_integral(
                    t.mean_p[None], t.log_std_p, t.mean_k, t.log_std_k, mean_nu[None], log_std_nu, 2.0
                )
            )  # (K, T) per block: c4 = ∫ p⁴ / (q_k q_ν²), Appendix A.4
            pieces, log_q_prefixes = [], []
            for b in range(len(self.blocks.blocks)):
                log_q_prefixes.append(log_prefix_densities(log_q_steps[b]))
                pieces.append(
                    per_decision_trajectory_terms(
                        self.log_rewards[b],
                        self.log_reward_bounds[b],
                        self.log_p_prefix[b] - log_q_prefixes[b],
                        self.log_u[b],
                        log_c4[b],
                        self.log_c2[b],
                        self.penalization,
                    )
                )
            join = self.blocks.per_trajectory
            terms = PerDecisionTerms(
                join([piece.log_y for piece in pieces]),
                join([piece.log_g for piece in pieces]),
                join([piece.log_s for piece in pieces]) if self.penalization else None,  # type: ignore[misc]
            )
            bound = per_decision_bound_from_terms(
                terms,
                log_moment_weights(t.log_p, join([prefix[:, -1] for prefix in log_q_prefixes]), t.log_phi, 2.0),
                self.delta,
                self.penalization,
                self.confidence,
            )
            output = self._search_output(bound, log_q_flat, log_q_prefixes) if with_grad else None
        grad = flat_gradient(output, t.params) if output is not None else None
        return BoundTerms(*(term.detach() for term in bound)), grad

    def _search_output(self, bound: BoundTerms, log_q_flat: th.Tensor, log_q_prefixes: list[th.Tensor]) -> th.Tensor:
        """
        The scalar whose gradient is the search gradient: ``log L``, minus ``Σ κ log q_ν(a_j|s_j)`` over the stored steps
        (κ held constant, :func:`~sb3_po2pe.common.importance_sampling.per_decision_control_variate`) with
        ``control_variate``; with ``per_step_credit="return"``, minus ``Σ (g - c (g - κ)) log q_ν(a_j|s_j)`` instead, so that
        every step's credit ``g - κ`` is multiplied by its factor c
        (:func:`~sb3_po2pe.common.importance_sampling.per_decision_credit_scale`); with ``"policy_gradient"``,
        ``-Σ (Q - κ_Q) log q_ν(a_j|s_j)`` alone, Q the discounted reward-to-go of
        :func:`~sb3_po2pe.common.importance_sampling.per_decision_reward_to_go` and κ_Q its per-time-step baseline; with
        ``"advantage"``, Q replaced by the per-decision advantage estimate of
        :func:`~sb3_po2pe.common.importance_sampling.generalised_advantages`.
        """
        if not self.control_variate:
            return bound.log_bound
        with th.no_grad():
            # log ρ = log q_ν(τ_{0:j}) - log Φ(τ_{0:j}), with log Φ = log p - log u over prefixes
            prefixes = zip(self.log_u, log_q_prefixes, self.log_p_prefix, strict=True)
            log_rho = self.blocks.unpad([log_u + log_q - log_p for log_u, log_q, log_p in prefixes])
        positions, horizon = self.blocks.positions, self.blocks.horizon
        if self.per_step_credit in ("policy_gradient", "advantage"):
            with th.no_grad():
                if self._deltas is not None:
                    to_go = generalised_advantages(
                        log_rho,
                        self._deltas,
                        self._episode_index,
                        positions,
                        horizon,
                        self.credit_discount,
                        self.credit_lambda,
                    )
                else:
                    to_go = per_decision_reward_to_go(
                        log_rho, self._rewards, self._episode_index, positions, horizon, self.credit_discount
                    )
                credit = to_go - per_decision_control_variate(to_go, log_rho, positions, horizon)
            return -(credit * log_q_flat).sum()  # the search descends: along +Σ credit ∇ log q_ν
        (g,) = th.autograd.grad(bound.log_bound, log_q_flat, retain_graph=True)
        with th.no_grad():
            kappa = per_decision_control_variate(g, log_rho, positions, horizon)
            if self.per_step_credit == "return":
                scale = per_decision_credit_scale(g, log_rho, self._episode_index, positions, horizon)
                kappa = g - scale * (g - kappa)
        return bound.log_bound - (kappa * log_q_flat).sum()
