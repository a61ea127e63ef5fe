"""Importance-sampling and Rényi-bound math, shared by every algorithm of the package.

Everything here follows the thesis ("Policy Optimization via Optimal Policy Evaluation"): equation
numbers in the comments refer to it. All densities are handled through their logarithms and every
function works on float64 torch tensors, so that trajectory weights (products of hundreds of per-step
ratios) never overflow before the very last ``exp`` and gradients flow through ``logsumexp``.

Conventions:

- a *trajectory log-density* is the sum over its steps of ``log pi(a_t | s_t)``: the transition model
  cancels in every ratio used below (eq. 3.11), so only policy terms are needed;
- ``N`` trajectories live in the memory, produced by ``K`` behavioural policies ``q_1 .. q_K`` with the
  same number of trajectories each; ``Phi = (1/K) sum_k q_k`` is their mixture (balance heuristic);
- ``p`` is the target policy, ``q_nu`` the behavioural policy being optimised.
"""

import math
from typing import NamedTuple

import numpy as np
import torch as th

#: log of the largest float32 number (≈ 88.72): the overflow point that bounded the original
#: implementation's steps, used as the default trust-region threshold on log D.
LOG_FLOAT32_MAX = float(np.log(np.finfo(np.float32).max))

_LOG_2PI = math.log(2.0 * math.pi)

CONFIDENCE_FORMS = ("cantelli", "bernstein")


# ---------------------------------------------------------------------------------------------------
# Gaussian policies
# ---------------------------------------------------------------------------------------------------
def gaussian_log_prob(actions: th.Tensor, mean: th.Tensor, log_std: th.Tensor) -> th.Tensor:
    """
    Log-density of a diagonal Gaussian, summed over the action dimensions.

    :param actions: sampled (unclipped) actions, shape ``(..., A)``
    :param mean: means, broadcastable to ``actions``
    :param log_std: log standard deviations, broadcastable to ``actions``
    :return: ``log pi(a | s)``, shape ``(...)``
    """
    return gaussian_log_density_from_squares((actions - mean).pow(2), 1.0, log_std)


def gaussian_log_density_from_squares(
    squared_residuals: th.Tensor, n_steps: th.Tensor | float, log_std: th.Tensor
) -> th.Tensor:
    """
    ``Σ_t log N(a_t; μ_t, diag(σ²))`` over ``n_steps`` steps from the sums of squared residuals per action dimension,
    ``Σ_t (a_t - μ_t)²``: with a state-independent σ the log-density of a trajectory (eq. 3.11) depends on the
    actions and means only through these sums.

    :param squared_residuals: ``Σ_t (a_t - μ_t)²``, shape ``(..., A)``
    :param n_steps: the number of steps summed, shape ``(...)`` (or a number)
    :param log_std: log standard deviations, broadcastable to ``squared_residuals``
    :return: shape ``(...)``
    """
    n_steps = th.as_tensor(n_steps, dtype=squared_residuals.dtype)
    per_dimension = -0.5 * squared_residuals * th.exp(-2.0 * log_std) - n_steps[..., None] * (log_std + 0.5 * _LOG_2PI)
    return per_dimension.sum(dim=-1)


def gaussian_kl(mean_p: th.Tensor, log_std_p: th.Tensor, mean_q: th.Tensor, log_std_q: th.Tensor) -> th.Tensor:
    """
    ``KL(N(mean_p, std_p) || N(mean_q, std_q))`` per state, summed over the action dimensions.

    :return: shape ``(...)`` (the leading dimensions of the broadcast inputs without the last one)
    """
    var_p = th.exp(2.0 * log_std_p)
    var_q = th.exp(2.0 * log_std_q)
    kl = log_std_q - log_std_p + (var_p + (mean_p - mean_q).pow(2)) / (2.0 * var_q) - 0.5
    return kl.sum(dim=-1)


def linear_gaussian_natural_gradient(
    weight_gradient: th.Tensor,
    gram: th.Tensor,
    log_std: th.Tensor,
    log_std_gradient: th.Tensor | None = None,
    damping: float = 1e-6,
) -> tuple[th.Tensor, th.Tensor | None]:
    """
    The natural gradient ``F^-1 g`` of a Gaussian policy with a linear mean ``μ(s) = W x(s)`` (``x`` the flat
    observation, with a trailing 1 when the mean has a bias) and state-independent stds, ``F`` the Fisher information
    of the action distribution averaged over the states (as TRPO's metric, beyond the thesis). It is block diagonal:
    ``E[x xᵀ] / σ_a²`` for the row ``a`` of ``W``, ``2`` for ``log σ_a``, so
    ``(F^-1 g)_a = σ_a² · g_a · E[x xᵀ]^-1`` and ``(F^-1 g)_{log σ_a} = g_{log σ_a} / 2``.

    :param weight_gradient: the gradient with respect to ``W``, shape ``(A, X)``
    :param gram: ``E[x xᵀ]`` over the states, shape ``(X, X)``
    :param log_std: the policy's log-stds, shape ``(A,)``
    :param log_std_gradient: the gradient with respect to them, if they are optimised
    :param damping: added to the diagonal of ``E[x xᵀ]``, relative to its mean diagonal element (a constant
        observation dimension would make it singular)
    :return: the natural gradient's ``W`` part ``(A, X)`` and log-std part (None without ``log_std_gradient``)
    """
    ridge = damping * float(th.diagonal(gram).mean()) + 1e-300
    regularised = gram + ridge * th.eye(gram.shape[0], dtype=gram.dtype)
    weight_part = th.linalg.solve(regularised, weight_gradient.T).T * th.exp(2.0 * log_std)[:, None]
    return weight_part, None if log_std_gradient is None else log_std_gradient / 2.0


def log_gaussian_penalty_integral(
    mean_p: th.Tensor,
    log_std_p: th.Tensor,
    mean_k: th.Tensor,
    log_std_k: th.Tensor,
    mean_nu: th.Tensor,
    log_std_nu: th.Tensor,
    alpha: float = 2.0,
) -> th.Tensor:
    """
    Log of the per-state integral inside the confidence term of Theorem 4.4.1, for Gaussian policies:

    ``log ∫ p(a)^(2α) / (q_k(a) · q_ν(a)^(2(α-1))) da``  (Appendix A.4; α = 2 gives ``p^4 / (q_k q_ν^2)``),

    computed per action dimension and summed over dimensions (a product of one-dimensional integrals,
    the covariances being diagonal); see :func:`log_gaussian_penalty_integral_from_squares`.

    :param mean_p: target means, shape ``(..., A)``
    :param log_std_p: target log-stds, broadcastable
    :param mean_k: mixture-component (old behavioural) means
    :param log_std_k: component log-stds
    :param mean_nu: means of the behavioural policy being optimised
    :param log_std_nu: its log-stds
    :param alpha: the moment order α > 1
    :return: the log-integral, shape ``(...)``
    """
    return log_gaussian_penalty_integral_from_squares(
        (mean_p - mean_k).pow(2),
        (mean_p - mean_nu).pow(2),
        (mean_k - mean_nu).pow(2),
        1.0,
        log_std_p,
        log_std_k,
        log_std_nu,
        alpha,
    )


def log_gaussian_penalty_integral_from_squares(
    squares_p_k: th.Tensor,
    squares_p_nu: th.Tensor,
    squares_k_nu: th.Tensor,
    n_steps: th.Tensor | float,
    log_std_p: th.Tensor,
    log_std_k: th.Tensor,
    log_std_nu: th.Tensor,
    alpha: float = 2.0,
) -> th.Tensor:
    """
    ``Σ_t log c_k(s_t)`` over ``n_steps`` states, with ``c_k(s) = ∫ p(a|s)^(2α) / (q_k(a|s) · q_ν(a|s)^(2(α-1))) da``
    (Theorem 4.4.1, Appendix A.4), from the sums over the states of the squared mean differences per action
    dimension (with state-independent stds nothing else of the means enters).

    The powers of the three densities add up to one, so the integrand is ``C · exp(-x^T M x / 2 + b^T x - c / 2)``
    with precisions weighted by ``λ = (2α, -1, -2(α-1))``: ``M = Σ_i λ_i / σ_i²``. The completed square of
    Appendix A.4, ``(b^T M^-1 b - c) / 2``, is written here through mean *differences* only,
    ``-(1 / 2M) Σ_{i<j} l_i l_j (μ_i - μ_j)²`` with ``l_i = λ_i / σ_i²``, which has no cancellation for large means.
    Where ``M <= 0`` (in any dimension) the integral diverges and ``+inf`` is returned.

    :param squares_p_k: ``Σ_t (μ_p(s_t) - μ_k(s_t))²``, shape ``(..., A)``
    :param squares_p_nu: ``Σ_t (μ_p(s_t) - μ_ν(s_t))²``, broadcastable
    :param squares_k_nu: ``Σ_t (μ_k(s_t) - μ_ν(s_t))²``, broadcastable
    :param n_steps: the number of states summed, shape ``(...)`` (or a number)
    :param log_std_p: target log-stds, broadcastable to ``(..., A)``
    :param log_std_k: component log-stds
    :param log_std_nu: log-stds of the behavioural policy being optimised
    :param alpha: the moment order α > 1
    :return: shape ``(...)``
    """
    l_p = 2.0 * alpha * th.exp(-2.0 * log_std_p)
    l_k = -th.exp(-2.0 * log_std_k)
    l_nu = -2.0 * (alpha - 1.0) * th.exp(-2.0 * log_std_nu)
    m = l_p + l_k + l_nu  # Appendix A.4: M = 4Σ_μ^-1 - Σ_φ^-1 - 2Σ_ν^-1 for α = 2
    finite = m > 0
    m_safe = th.where(finite, m, th.ones_like(m))
    cross = l_p * l_k * squares_p_k + l_p * l_nu * squares_p_nu + l_k * l_nu * squares_k_nu
    n_steps = th.as_tensor(n_steps, dtype=cross.dtype)
    # Appendix A.4: |Σ_φ|^½ |Σ_ν| / (|Σ_μ|² |M|^½) · exp((b^T M^-1 b - c) / 2), generalised to α, once per state
    log_norm = log_std_k + 2.0 * (alpha - 1.0) * log_std_nu - 2.0 * alpha * log_std_p - 0.5 * th.log(m_safe)
    log_c = n_steps[..., None] * log_norm - cross / (2.0 * m_safe)
    log_c = th.where(finite, log_c, th.full_like(log_c, math.inf))
    return log_c.sum(dim=-1)


# ---------------------------------------------------------------------------------------------------
# Trajectories and mixtures
# ---------------------------------------------------------------------------------------------------
def trajectory_sums(per_step: th.Tensor, episode_index: th.Tensor, n_trajectories: int, dim: int = -1) -> th.Tensor:
    """
    Sum per-step quantities over each trajectory (eq. 3.11: a trajectory's log-density is the sum of its
    per-step policy log-densities).

    :param per_step: shape ``(..., T, ...)``, dimension ``dim`` running over all stored steps
    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) each step belongs to
    :param n_trajectories: N
    :param dim: the dimension of the steps
    :return: ``per_step``'s shape with N in place of T
    """
    shape = list(per_step.shape)
    shape[dim] = n_trajectories
    return per_step.new_zeros(shape).index_add(dim, episode_index, per_step)


def log_mixture_density(log_q_components: th.Tensor) -> th.Tensor:
    """
    ``log Φ(x)`` with ``Φ = (1/K) Σ_k q_k`` (eq. 3.5 with equal weights, as the balance heuristic of
    eq. 3.8 gives when every component contributed the same number of trajectories).

    :param log_q_components: shape ``(K, N)``, ``log q_k(x_j)`` for every component and trajectory
    :return: shape ``(N,)``
    """
    n_components = log_q_components.shape[0]
    return th.logsumexp(log_q_components, dim=0) - math.log(n_components)


def log_balance_heuristic_weights(log_p: th.Tensor, log_q_components: th.Tensor) -> th.Tensor:
    """
    Log of the balance-heuristic MIS weights ``w(x) = p(x) / Φ(x)`` (eq. 3.9).

    :param log_p: shape ``(N,)``, target log-densities
    :param log_q_components: shape ``(K, N)``
    :return: shape ``(N,)``
    """
    return log_p - log_mixture_density(log_q_components)


def log_mean_exp(log_values: th.Tensor, dim: int = -1) -> th.Tensor:
    """``log mean exp(x)`` along ``dim``, stably."""
    return th.logsumexp(log_values, dim=dim) - math.log(log_values.shape[dim])


def log_harmonic_mean(log_values: th.Tensor, dim: int = -1) -> th.Tensor:
    """``log`` of the harmonic mean ``K / Σ_k 1/v_k`` of positive values given by their logs."""
    return math.log(log_values.shape[dim]) - th.logsumexp(-log_values, dim=dim)


def effective_sample_size(log_weights: th.Tensor) -> th.Tensor:
    """Kish's effective sample size ``(Σ w)² / Σ w²`` of weights given by their logs."""
    return th.exp(2.0 * th.logsumexp(log_weights, dim=-1) - th.logsumexp(2.0 * log_weights, dim=-1))


# ---------------------------------------------------------------------------------------------------
# The moment estimate and its upper confidence bound
# ---------------------------------------------------------------------------------------------------
def log_moment_weights(log_p: th.Tensor, log_q_nu: th.Tensor, log_phi: th.Tensor, alpha: float) -> th.Tensor:
    """
    Log of the weight multiplying ``h(x)^α`` in the MIS moment estimate (eq. 4.5):
    ``(q_ν / Φ)(x) · (p / q_ν)(x)^α = p^α / (q_ν^(α-1) Φ)``.
    """
    return alpha * log_p - (alpha - 1.0) * log_q_nu - log_phi


def log_moment_estimate(log_h: th.Tensor, log_weights: th.Tensor, alpha: float) -> th.Tensor:
    """
    ``log d̂_α = log (1/N) Σ_x h(x)^α · w(x)`` (eq. 4.5), with ``w`` from :func:`log_moment_weights`.
    ``log_h`` may hold ``-inf`` where ``h = 0``.
    """
    return log_mean_exp(alpha * log_h + log_weights)


def confidence_constant(delta: float, confidence: str = "cantelli") -> float:
    """
    The constant under the square root of the confidence term.

    :param delta: confidence level δ in (0, 1); larger δ gives a smaller penalty
    :param confidence: ``"cantelli"``: ``(1 - δ) / δ``, the form the original code used and with which
        the thesis's tables were tuned; ``"bernstein"``: ``2 log(1/δ)``, as Theorem 4.4.1 writes it
    """
    if not 0.0 < delta < 1.0:
        raise ValueError(f"delta must lie in the open interval (0, 1), got {delta!r}")
    if confidence == "cantelli":
        return (1.0 - delta) / delta
    if confidence == "bernstein":
        return 2.0 * math.log(1.0 / delta)
    raise ValueError(f"confidence must be one of {CONFIDENCE_FORMS}, got {confidence!r}")


def log_divergence(log_c_steps: th.Tensor, episode_index: th.Tensor, n_trajectories: int) -> th.Tensor:
    """
    ``log D``: the variance integral of Theorem 4.4.1 estimated on the stored trajectories, from the per-state
    integrals ``log c_k(s_t)`` of :func:`log_gaussian_penalty_integral` (see :func:`log_divergence_from_products`).

    :param log_c_steps: shape ``(K, T)``, ``log c_k(s_t)`` for every component and stored step
    :param episode_index: shape ``(T,)``
    :param n_trajectories: N
    :return: scalar ``log D`` (``+inf`` when an integral diverges)
    """
    return log_divergence_from_products(trajectory_sums(log_c_steps, episode_index, n_trajectories))


def log_divergence_from_products(log_products: th.Tensor) -> th.Tensor:
    """
    ``log D`` from ``log Π_t c_k(s_t)`` per component and trajectory.

    For each component ``k``, ``D_k = (1/N) Σ_x Π_t c_k(s_t)``; the mixture is then bounded by the harmonic mean
    of the components, ``D = K / Σ_k D_k^-1`` (as the original implementation did); a component with a divergent
    integral (``D_k = +inf``) adds nothing to ``Σ_k D_k^-1``, and ``D = +inf`` only when every component diverges.

    :param log_products: shape ``(K, N)``, ``log Π_{t ∈ x} c_k(s_t)`` for every component and trajectory ``x``
    :return: scalar ``log D``
    """
    # A component whose integral diverges somewhere has D_k = +inf and drops out of the harmonic mean (1/D_k = 0).
    # It is masked rather than fed to logsumexp as +inf, whose gradient would be NaN for every component.
    finite = th.isfinite(log_products)
    log_d_k = log_mean_exp(th.where(finite, log_products, th.zeros_like(log_products)), dim=-1)  # (K,)
    log_d_k = th.where(finite.all(dim=-1), log_d_k, th.full_like(log_d_k, math.inf))
    return log_harmonic_mean(log_d_k, dim=-1)


def log_penalty(
    log_m_bar: float, log_d: th.Tensor, n_trajectories: int, delta: float, alpha: float, confidence: str = "cantelli"
) -> th.Tensor:
    """
    Log of the confidence term of Theorem 4.4.1: ``m̄^α · sqrt(c_δ · D / N)``.

    :param log_m_bar: ``log max |h|`` over the memory
    :param log_d: ``log D`` from :func:`log_divergence`
    :param n_trajectories: N = n · K
    :param delta: confidence δ
    :param alpha: moment order α
    :param confidence: form of ``c_δ``, see :func:`confidence_constant`
    """
    log_const = math.log(confidence_constant(delta, confidence))
    return alpha * log_m_bar + 0.5 * (log_const + log_d - math.log(n_trajectories))


class BoundTerms(NamedTuple):
    """The pieces of the PO²PE objective for one behavioural policy ν (all logs, float64)."""

    log_bound: th.Tensor  #: log(d̂ + penalty), or log d̂ without penalisation
    log_moment: th.Tensor  #: log d̂_α (eq. 4.5)
    log_penalty: th.Tensor  #: log of the confidence term (-inf without penalisation)
    log_divergence: th.Tensor  #: log D, the trust-region quantity
    log_weights: th.Tensor  #: per-trajectory log weights p^α / (q_ν^(α-1) Φ)


def renyi_bound(
    log_h: th.Tensor,
    log_p: th.Tensor,
    log_phi: th.Tensor,
    log_q_nu: th.Tensor,
    log_c_steps: th.Tensor,
    episode_index: th.Tensor,
    alpha: float,
    delta: float,
    penalization: bool = True,
    confidence: str = "cantelli",
    log_m_bar: float | None = None,
) -> BoundTerms:
    """
    The upper confidence bound ``L_i`` on the α-moment minimised by PO²PE's offline optimisation
    (Theorem 4.4.1, ``L_i = d̂_α + m̄^α sqrt(c_δ D / N)``), from per-state integrals: the other parameters as
    :func:`renyi_bound_from_products`.

    :param log_c_steps: shape ``(K, T)``, per-state log-integrals (differentiable through ν)
    :param episode_index: shape ``(T,)``
    """
    log_products = trajectory_sums(log_c_steps, episode_index, log_h.shape[0])
    return renyi_bound_from_products(
        log_h, log_p, log_phi, log_q_nu, log_products, alpha, delta, penalization, confidence, log_m_bar
    )


def renyi_bound_from_products(
    log_h: th.Tensor,
    log_p: th.Tensor,
    log_phi: th.Tensor,
    log_q_nu: th.Tensor,
    log_c_products: th.Tensor,
    alpha: float,
    delta: float,
    penalization: bool = True,
    confidence: str = "cantelli",
    log_m_bar: float | None = None,
) -> BoundTerms:
    """
    The upper confidence bound ``L_i`` on the α-moment minimised by PO²PE's offline optimisation
    (Theorem 4.4.1, ``L_i = d̂_α + m̄^α sqrt(c_δ D / N)``).

    :param log_h: shape ``(N,)``, ``log h(f(x))`` (``-inf`` where h = 0)
    :param log_p: shape ``(N,)``, target trajectory log-densities
    :param log_phi: shape ``(N,)``, mixture log-densities (:func:`log_mixture_density`)
    :param log_q_nu: shape ``(N,)``, trajectory log-densities under ν (differentiable)
    :param log_c_products: shape ``(K, N)``, ``log Π_t c_k(s_t)`` per trajectory (differentiable through ν)
    :param alpha: moment order α > 1
    :param delta: confidence δ
    :param penalization: add the confidence term
    :param confidence: ``"cantelli"`` or ``"bernstein"``
    :param log_m_bar: ``log max h`` (computed from ``log_h`` when omitted)
    """
    n_trajectories = log_h.shape[0]
    log_w = log_moment_weights(log_p, log_q_nu, log_phi, alpha)
    log_moment = log_moment_estimate(log_h, log_w, alpha)
    log_d = log_divergence_from_products(log_c_products)
    if penalization:
        if log_m_bar is None:
            log_m_bar = float(log_h.max())
        log_pen = log_penalty(log_m_bar, log_d, n_trajectories, delta, alpha, confidence)
        log_bound = th.logaddexp(log_moment, log_pen)
    else:
        log_pen = th.full_like(log_moment, -math.inf)
        log_bound = log_moment
    return BoundTerms(log_bound, log_moment, log_pen, log_d, log_w)


# ---------------------------------------------------------------------------------------------------
# The unconstrained policy-improvement operator (thesis §4.2)
# ---------------------------------------------------------------------------------------------------
def improvement_operator(log_density: th.Tensor, log_h: th.Tensor, log_cell: th.Tensor | None = None) -> th.Tensor:
    """
    ``(I_{h∘f}[P])(x) = p(x) h(f(x)) / E_P[h(f(x))]`` (§4.2) on a discretised space, in log space: the
    minimum-variance behavioural density for the IS estimate of ``E_P[h(f(x))]`` (eq. 4.1).

    :param log_density: ``log p`` at the grid points
    :param log_h: ``log h(f(x))`` at the same points
    :param log_cell: log of the quadrature weight of each point (uniform grid when omitted)
    :return: ``log I[P]`` at the grid points, normalised so that ``Σ exp(. + log_cell) = 1``
    """
    unnormalised = log_density + log_h
    if log_cell is None:
        log_cell = th.zeros_like(unnormalised)
    return unnormalised - th.logsumexp(unnormalised + log_cell, dim=-1)
