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
from collections.abc import Sequence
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


def _pairs(n_densities: int) -> list[tuple[int, int]]:
    """The pairs ``i < j`` of ``n_densities`` densities, in the order ``(0, 1), (0, 2), ..., (1, 2), ...``."""
    return [(i, j) for i in range(n_densities) for j in range(i + 1, n_densities)]


def log_gaussian_power_integral(
    means: Sequence[th.Tensor], log_stds: Sequence[th.Tensor], powers: Sequence[float]
) -> th.Tensor:
    """
    ``log ∫ Π_i N(a; μ_i, σ_i²)^(λ_i) da`` for diagonal Gaussians whose powers add up to one (``Σ_i λ_i = 1``),
    per action dimension and summed over dimensions (the covariances being diagonal, the integral is a product
    of one-dimensional ones). Both Gaussian closed forms of the package are of this kind: the confidence term of
    Theorem 4.4.1 (Appendix A.4, :func:`log_gaussian_penalty_integral`) and the exponentiated Rényi divergence
    of Definition 3.6.1 (:func:`log_gaussian_renyi`). One state: :func:`log_gaussian_power_integral_from_squares`
    with ``n_steps = 1``.

    :param means: the means ``μ_i``, each of shape ``(..., A)`` (broadcastable to each other)
    :param log_stds: the log-stds ``log σ_i``, broadcastable to the means
    :param powers: the powers ``λ_i`` (negative ones allowed), adding up to one
    :return: the log-integral, shape ``(...)``
    """
    squares = [(means[i] - means[j]).pow(2) for i, j in _pairs(len(means))]
    return log_gaussian_power_integral_from_squares(squares, 1.0, log_stds, powers)


def log_gaussian_power_integral_from_squares(
    squares: Sequence[th.Tensor], n_steps: th.Tensor | float, log_stds: Sequence[th.Tensor], powers: Sequence[float]
) -> th.Tensor:
    """
    ``Σ_t log ∫ Π_i N(a; μ_i(s_t), σ_i²)^(λ_i) da`` over ``n_steps`` states, for state-independent diagonal stds and
    powers adding up to one, from the sums over the states of the squared mean differences of every pair of
    densities: nothing else of the means enters. The one closed form of the package.

    The integrand is ``C · exp(-M a² / 2 + b a - c / 2)`` with precisions weighted by the powers,
    ``l_i = λ_i / σ_i²`` and ``M = Σ_i l_i``. The completed square of Appendix A.4, ``(b² / M - c) / 2``, is written
    here through mean *differences* only, ``-(1 / 2M) Σ_{i<j} l_i l_j (μ_i - μ_j)²``, which has no cancellation
    for large means (and is linear in the squares, so that sums over states can be passed); the normalising
    constants leave ``-Σ_i λ_i log σ_i - ½ log M`` per state. Where ``M <= 0`` the integral diverges and ``+inf`` is
    returned.

    :param squares: for every pair ``i < j`` in the order ``(0, 1), (0, 2), ..., (1, 2), ...``:
        ``Σ_t (μ_i(s_t) - μ_j(s_t))²``, shape ``(..., A)`` (broadcastable to each other)
    :param n_steps: the number of states summed, shape ``(...)`` (or a number)
    :param log_stds: the log-stds ``log σ_i``, broadcastable to ``(..., A)``
    :param powers: the powers ``λ_i`` (negative ones allowed), adding up to one
    :return: the summed log-integrals, shape ``(...)``
    """
    if not math.isclose(sum(powers), 1.0, abs_tol=1e-12):
        raise ValueError(f"powers must add up to one (the integral is finite only then), got {tuple(powers)}")
    pairs = _pairs(len(powers))
    if len(squares) != len(pairs):
        raise ValueError(f"squares: one per pair of the {len(powers)} densities ({len(pairs)}), got {len(squares)}")
    precisions = [lam * th.exp(-2.0 * log_std) for lam, log_std in zip(powers, log_stds, strict=True)]
    m = sum(precisions[1:], precisions[0])  # Appendix A.4: M = 4Σ_μ^-1 - Σ_φ^-1 - 2Σ_ν^-1 for the penalty, α = 2
    finite = m > 0
    m_safe = th.where(finite, m, th.ones_like(m))
    cross = sum(
        (precisions[i] * precisions[j] * square for (i, j), square in zip(pairs, squares, strict=True)),
        th.zeros_like(m),
    )
    # Appendix A.4: |Σ_φ|^½ |Σ_ν| / (|Σ_μ|² |M|^½) · exp((b^T M^-1 b - c) / 2), for any powers adding up to one,
    # once per state; summed from the second term on, then the first
    norm_terms = [-lam * log_std for lam, log_std in zip(powers, log_stds, strict=True)]
    log_norm = sum(norm_terms[1:], th.zeros_like(norm_terms[0])) + norm_terms[0] - 0.5 * th.log(m_safe)
    n_steps = th.as_tensor(n_steps, dtype=cross.dtype)
    log_c = n_steps[..., None] * log_norm - cross / (2.0 * m_safe)
    log_c = th.where(finite, log_c, th.full_like(log_c, math.inf))
    return log_c.sum(dim=-1)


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


def observation_scaled_gradient(
    weight_gradient: th.Tensor,
    mean_square: th.Tensor,
    other_gradient: th.Tensor | None = None,
    damping: float = 1e-6,
) -> tuple[th.Tensor, float]:
    """
    The normalised gradient step of a linear mean ``μ(s) = W x(s)`` taken where every input has unit root mean square
    over the stored states, mapped back to ``W`` (beyond the thesis: the observations rescaled by statistics of the
    memory's states, frozen for the update; an uncentred rescaling, not VecNormalize's standardisation, which would
    also move a bias). With ``r_i² = E[x_i²]``, ``x'_i = x_i / r_i`` and ``W' = W diag(r)``, ``W' x' = W x``: the same
    policy in other coordinates, where the gradient is ``g' = g / r`` (column by column). The step
    ``-ε g' / ‖g'‖`` there is ``ΔW = -ε (g / r²) / ‖g'‖`` here: the gradient preconditioned by the inverse diagonal
    of ``E[x xᵀ]`` (a Jacobi approximation of the natural gradient's weight block, without its ``σ_a²``), its length
    measured by ``‖g'‖``, which includes the parameters that are not rescaled (``other_gradient``).

    :param weight_gradient: the gradient with respect to ``W``, shape ``(A, X)``
    :param mean_square: ``E[x_i²]`` over the states of the observation inputs, shape ``(X,)`` (a bias is not an input
        here: its gradient belongs in ``other_gradient``, its constant input already has ``r = 1``)
    :param other_gradient: the gradient with respect to the parameters that are not rescaled (bias, log-std), if any
    :param damping: added to every ``E[x_i²]``, relative to their mean (a constant zero input would divide by 0)
    :return: the direction's ``W`` part ``(A, X)`` (its other part is ``other_gradient`` itself) and ``‖g'‖``, by
        which both are divided to make the step of length ``ε`` in the scaled coordinates
    """
    scale = mean_square + (damping * float(mean_square.mean()) + 1e-300)
    scaled = weight_gradient / th.sqrt(scale)  # g' = g / r
    squared_norm = float((scaled**2).sum()) + (0.0 if other_gradient is None else float((other_gradient**2).sum()))
    return weight_gradient / scale, math.sqrt(squared_norm)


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

    the :func:`log_gaussian_power_integral` with powers ``(2α, -1, -2(α-1))``, which add up to one. Where
    ``M = 2α/σ_p² - 1/σ_k² - 2(α-1)/σ_ν² <= 0`` the integral diverges and ``+inf`` is returned.

    :param mean_p: target means, shape ``(..., A)``
    :param log_std_p: target log-stds, broadcastable
    :param mean_k: mixture-component (old behavioural) means
    :param log_std_k: component log-stds
    :param mean_nu: means of the behavioural policy being optimised
    :param log_std_nu: its log-stds
    :param alpha: the moment order α > 1
    :return: the log-integral, shape ``(...)``
    """
    return log_gaussian_power_integral(
        (mean_p, mean_k, mean_nu), (log_std_p, log_std_k, log_std_nu), (2.0 * alpha, -1.0, -2.0 * (alpha - 1.0))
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
    dimension (with state-independent stds nothing else of the means enters): the summed form of
    :func:`log_gaussian_penalty_integral`, through :func:`log_gaussian_power_integral_from_squares`.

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
    return log_gaussian_power_integral_from_squares(
        (squares_p_k, squares_p_nu, squares_k_nu),
        n_steps,
        (log_std_p, log_std_k, log_std_nu),
        (2.0 * alpha, -1.0, -2.0 * (alpha - 1.0)),
    )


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


def moment_control_variate(
    terms: BoundTerms, log_h: th.Tensor, log_q_nu: th.Tensor, log_phi: th.Tensor, alpha: float
) -> th.Tensor:
    """
    Beyond the thesis: the per-trajectory coefficients ``κ_j = b ρ_j`` of a control variate for the moment estimate's
    part of ``∇_ν log L`` (L the bound of Theorem 4.4.1; j runs over the N trajectories of the memory).

    - By eq. 4.5, ``log d̂_α`` depends on ν through ``-(α-1) log q_ν(x_j)`` in every weight, so that part of the gradient
      is ``Σ_j g_j ∇ log q_ν(x_j)`` with ``g_j = ∂ log L / ∂ log q_ν(x_j) = -(α-1) (d̂_α / L) s_j`` and
      ``s_j = h_j^α w_j / Σ_k h_k^α w_k`` (:func:`renyi_bound_from_products`; the confidence term depends on ν through
      its per-state integrals only, not through ``q_ν(x_j)``).
    - The memory holds n trajectories from each of its C policies q_k and ``Φ = (1/C) Σ_k q_k``, so with
      ``ρ = q_ν / Φ``, ``E[Σ_j ρ_j ∇ log q_ν(x_j)] = n Σ_k ∫ q_k ρ ∇ log q_ν = N ∫ ∇ q_ν = 0`` (ν and the q_k fixed): for a
      fixed b, ``Σ_j (g_j - b ρ_j) ∇ log q_ν(x_j)`` has the same expectation as the plain part.
    - ``b = Σ_j g_j ρ_j / Σ_j ρ_j²`` (least squares of g on ρ), fitted on the same trajectories: that biases the
      direction by O(1/N), mostly a shrink along itself. With one batch and ν the target (C = 1, the first step),
      ``ρ = 1`` and ``κ_j = mean g``: REINFORCE's mean baseline on the weights ``s_j``.

    ``κ_j`` does not change when ρ is scaled, so it is computed with ``ρ / max ρ``, free of overflow.

    :param terms: the bound at ν (:func:`renyi_bound_from_products`)
    :param log_h: shape ``(N,)``, ``log h`` (``-inf`` where h = 0)
    :param log_q_nu: shape ``(N,)``, ``log q_ν(x_j)``
    :param log_phi: shape ``(N,)``, ``log Φ(x_j)``
    :param alpha: moment order α
    :return: shape ``(N,)``, ``κ_j`` (to subtract as ``Σ_j κ_j ∇ log q_ν(x_j)``, κ held constant)
    """
    log_s = th.log_softmax(_finite_log(alpha * log_h + terms.log_weights), dim=-1)
    g = -(alpha - 1.0) * th.exp(terms.log_moment - terms.log_bound + log_s)
    rho = th.exp((log_q_nu - log_phi) - (log_q_nu - log_phi).max())
    return rho * (g * rho).sum() / (rho * rho).sum()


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


# ---------------------------------------------------------------------------------------------------
# Per-decision importance sampling (thesis §3.5.2) and the PDIS-PO²PE bound "pdis-max" (thesis §5.4)
# ---------------------------------------------------------------------------------------------------
# The thesis gives the per-decision estimator of a return but not of a second moment, nor a bound on it; the
# equations (P.1)-(P.9) below are derived in docs/pdis.md. Per-step quantities live on an (..., N, H) grid:
# step t of trajectory j at [..., j, t], H the longest trajectory. Padding steps after a trajectory's end carry a
# log-density (and log-integral) of 0, so prefix products stay constant there, and a reward of 0 (log -inf).

#: stands for ``log 0`` inside sums whose gradient must stay finite (the gradients of ``logcumsumexp``,
#: ``logaddexp`` and ``logsumexp`` are NaN at ``-inf``): ``exp(_LOG_ZERO) == 0`` exactly, and adding any log
#: of a realistic size to it leaves it unchanged
_LOG_ZERO = -1e100


def _finite_log(log_values: th.Tensor) -> th.Tensor:
    """``-inf`` replaced by :data:`_LOG_ZERO` (no gradient flows to those entries)."""
    return th.where(th.isneginf(log_values), th.full_like(log_values, _LOG_ZERO), log_values)


def _exact_log(log_values: th.Tensor) -> th.Tensor:
    """Values that stand for ``log 0`` (see :data:`_LOG_ZERO`) back to ``-inf``."""
    return th.where(log_values <= 0.5 * _LOG_ZERO, th.full_like(log_values, -math.inf), log_values)


def step_positions(episode_index: th.Tensor, n_trajectories: int) -> th.Tensor:
    """
    The time step ``t`` (0-based) of every stored step within its trajectory; a trajectory's steps are stored in
    time order, not necessarily next to each other.

    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) of every stored step
    :param n_trajectories: N
    :return: shape ``(T,)``
    """
    counts = th.bincount(episode_index, minlength=n_trajectories)
    starts = th.cumsum(counts, dim=0) - counts
    order = th.argsort(episode_index, stable=True)
    positions = th.empty_like(episode_index)
    positions[order] = th.arange(episode_index.shape[0]) - starts[episode_index[order]]
    return positions


def pad_steps(
    per_step: th.Tensor, episode_index: th.Tensor, positions: th.Tensor, n_trajectories: int, horizon: int, fill: float
) -> th.Tensor:
    """
    Per-step values ``(..., T)`` laid out as ``(..., N, H)``: trajectory ``j``'s step ``t`` at ``[..., j, t]``,
    ``fill`` after its end (differentiable).

    :param per_step: shape ``(..., T)``
    :param episode_index: shape ``(T,)``
    :param positions: shape ``(T,)``, from :func:`step_positions`
    :param n_trajectories: N
    :param horizon: H, at least the longest trajectory
    :param fill: value of the padding steps
    """
    flat = per_step.new_full((*per_step.shape[:-1], n_trajectories * horizon), fill)
    flat = flat.index_copy(-1, episode_index * horizon + positions, per_step)
    return flat.reshape(*per_step.shape[:-1], n_trajectories, horizon)


class TrajectoryBlocks:
    """
    The stored steps of a memory laid out by trajectory for the per-trajectory running sums of the per-decision
    objective, in blocks of trajectories of similar lengths (within a factor 2: lengths in ``(2^(b-1), 2^b]``), each
    block padded to its own longest trajectory: the padded size stays below twice the stored steps, whatever the
    spread of the lengths (one block of ``N × H`` would hold ``N ×`` the longest episode).

    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) of every stored step, each trajectory's steps in
        time order
    :param n_trajectories: N
    """

    def __init__(self, episode_index: th.Tensor, n_trajectories: int):
        self.n_trajectories = n_trajectories
        self.positions = step_positions(episode_index, n_trajectories)
        lengths = th.bincount(episode_index, minlength=n_trajectories)
        #: the longest trajectory
        self.horizon = int(lengths.max())
        group = th.ceil(th.log2(lengths.clamp(min=1).double())).long()  # 0 for length 1, b for (2^(b-1), 2^b]
        row = th.empty(n_trajectories, dtype=th.long)
        #: per block: its trajectories (N_b,), its steps (T_b,) in stored order, their rows in the block, its horizon
        self.blocks: list[tuple[th.Tensor, th.Tensor, th.Tensor, int]] = []
        for b in th.unique(group).tolist():
            trajectories = th.nonzero(group == b).flatten()
            row[trajectories] = th.arange(len(trajectories))
            steps = th.nonzero(group[episode_index] == b).flatten()
            self.blocks.append((trajectories, steps, row[episode_index[steps]], int(lengths[trajectories].max())))
        #: trajectory order of the blocks' rows put end to end, and its inverse
        order = th.cat([trajectories for trajectories, _, _, _ in self.blocks])
        self._back = th.empty_like(order)
        self._back[order] = th.arange(len(order))

    @property
    def padded_size(self) -> int:
        """Steps of the padded blocks together (at most twice the stored steps)."""
        return sum(len(trajectories) * horizon for trajectories, _, _, horizon in self.blocks)

    def pad(self, per_step: th.Tensor, fill: float = 0.0) -> list[th.Tensor]:
        """
        Per-step values ``(..., T)`` as one ``(..., N_b, H_b)`` tensor per block (:func:`pad_steps`, differentiable).

        :param per_step: shape ``(..., T)``
        :param fill: value of the padding steps after each trajectory's end
        """
        return [
            pad_steps(per_step[..., steps], rows, self.positions[steps], len(trajectories), horizon, fill)
            for trajectories, steps, rows, horizon in self.blocks
        ]

    def unpad(self, per_block: list[th.Tensor]) -> th.Tensor:
        """The inverse of :meth:`pad`: the blocks' ``(N_b, H_b)`` values back to one per stored step, shape ``(T,)``."""
        flat = per_block[0].new_empty(len(self.positions))
        for (_, steps, rows, _), values in zip(self.blocks, per_block, strict=True):
            flat[steps] = values[rows, self.positions[steps]]
        return flat

    def per_trajectory(self, per_block: list[th.Tensor]) -> th.Tensor:
        """One value per trajectory from the blocks' ``(..., N_b)`` values, as ``(..., N)`` in trajectory order."""
        return th.cat(per_block, dim=-1)[..., self._back]

    def per_time_step_max(self, per_step: th.Tensor) -> th.Tensor:
        """
        For every stored step, the largest value at its time step over every trajectory of the memory
        (``max_j x_j(t)`` over the trajectories ``j`` that have a step ``t``), shape ``(T,)``.

        :param per_step: shape ``(T,)``
        """
        at_t = per_step.new_full((self.horizon,), -math.inf).scatter_reduce(0, self.positions, per_step, "amax")
        return at_t[self.positions]


def log_prefix_densities(log_steps: th.Tensor) -> th.Tensor:
    """
    ``log q(τ_{0:t}) = Σ_{j<=t} log π(a_j | s_j)`` for every prefix (eq. 3.11 for prefixes: the transition model
    cancels in every ratio of prefix densities too).

    :param log_steps: shape ``(..., N, H)``, padded per-step log-densities (0 after a trajectory's end)
    """
    return th.cumsum(log_steps, dim=-1)


def log_per_decision_estimate(log_rewards: th.Tensor, log_weights: th.Tensor) -> th.Tensor:
    """
    The per-decision IS estimate of a trajectory's return (§3.5.2; (P.1)), ``log Σ_t ρ_t w_{0:t}``: each reward
    weighted by the ratio of the prefix it depends on, not of the whole trajectory. With ``log_weights`` the prefix
    log-ratios ``log p(τ_{0:t}) / q(τ_{0:t})`` of a target ``p`` and a sampling density ``q``, the mean over
    trajectories drawn from ``q`` is unbiased for the target's expected return.

    :param log_rewards: shape ``(..., N, H)``, ``log ρ_t`` (``-inf`` where ρ_t = 0 and after the end)
    :param log_weights: shape ``(..., N, H)``, prefix log-weights
    :return: shape ``(..., N)``
    """
    return _exact_log(th.logsumexp(_finite_log(log_rewards + log_weights), dim=-1))


def log_ordered_pair_sum(log_x: th.Tensor, log_y: th.Tensor) -> th.Tensor:
    """
    ``log Σ_{t,s} x_{min(t,s)} y_{max(t,s)}`` along the last dimension, for non-negative ``x``, ``y`` given by their
    logs: the double sum of (P.4) in O(H) as ``Σ_s y_s (x_s + 2 Σ_{t<s} x_t)`` (P.5), with a running log-sum.

    :param log_x: shape ``(..., H)``, the factor of the earlier step of a pair
    :param log_y: shape ``(..., H)``, the factor of the later step
    :return: shape ``(...)``
    """
    log_x, log_y = _finite_log(log_x), _finite_log(log_y)
    inclusive = th.logcumsumexp(log_x, dim=-1)  # log Σ_{t<=s} x_t
    exclusive = th.cat([th.full_like(inclusive[..., :1], _LOG_ZERO), inclusive[..., :-1]], dim=-1)  # log Σ_{t<s} x_t
    inner = th.logaddexp(log_x, math.log(2.0) + exclusive)
    return _exact_log(th.logsumexp(log_y + inner, dim=-1))


def log_per_decision_second_moment(log_rewards: th.Tensor, log_weights_nu: th.Tensor, log_weights_phi: th.Tensor) -> th.Tensor:
    """
    Per trajectory of the memory, the summand of the estimate of ``E_ν[Ĵ²]`` (P.4, P.5), Ĵ the per-decision
    estimate of the target's return from a trajectory of ν:

    ``Y(τ) = Σ_{t,s} ρ_t ρ_s · w_{0:min(t,s)} · u_{0:max(t,s)}``, with ``w = p / q_ν`` and ``u = p / Φ`` over prefixes;

    ``(1/N) Σ_τ Y(τ)`` over the memory (drawn from the mixture Φ) is unbiased for ``E_ν[Ĵ²]``. Each pair (t, s)
    depends only on the prefix up to ``max(t, s)``, whose ν-expectation the prefix MIS weight
    ``q_ν(τ_{0:max}) / Φ(τ_{0:max})`` moves onto the memory; ``q_ν`` then cancels from the later factor.

    :param log_rewards: shape ``(..., N, H)``, ``log ρ_t`` (non-negative objective rewards)
    :param log_weights_nu: shape ``(..., N, H)``, ``log p(τ_{0:t}) - log q_ν(τ_{0:t})`` (differentiable)
    :param log_weights_phi: shape ``(..., N, H)``, ``log p(τ_{0:t}) - log Φ(τ_{0:t})``
    :return: shape ``(..., N)``, ``log Y(τ)``
    """
    return log_ordered_pair_sum(log_rewards + log_weights_nu, log_rewards + log_weights_phi)


class PrefixIntegrals(NamedTuple):
    """Running sums of the per-state log-integrals along every trajectory (P.7), shapes ``(K, N, H)``."""

    log_c4: th.Tensor  #: ``A_t = Σ_{j<=t} log c4(s_j)``, divergent integrals set to 0
    log_c2: th.Tensor  #: ``B_t = Σ_{j<=t} log c2(s_j)``, likewise
    diverges: th.Tensor  #: shape ``(K, N)``: the trajectory has a divergent integral (the callers give it ``+inf``)


def log_prefix_integrals(log_c4_steps: th.Tensor, log_c2_steps: th.Tensor) -> PrefixIntegrals:
    """
    The prefix products of the per-state integrals of Appendix A.4 that the per-decision bound needs (P.7):
    ``c4 = ∫ p⁴ / (q_k q_ν²)`` (α = 2, as in the IS bound) and ``c2 = ∫ p² / q_k`` (the same closed form with α = 1).

    :param log_c4_steps: shape ``(K, N, H)``, ``log c4`` of component k at every padded step (0 after the end)
    :param log_c2_steps: shape ``(K, N, H)``, ``log c2``
    """
    finite = th.isfinite(log_c4_steps) & th.isfinite(log_c2_steps)
    zero = th.zeros_like(log_c4_steps)
    a = th.cumsum(th.where(finite, log_c4_steps, zero), dim=-1)
    b = th.cumsum(th.where(finite, log_c2_steps, zero), dim=-1)
    return PrefixIntegrals(a, b, ~finite.all(dim=-1))


def log_per_decision_divergence_sum(integrals: PrefixIntegrals, log_reward_bounds: th.Tensor) -> th.Tensor:
    """
    ``log S(τ)`` (P.7): the Minkowski bound on the root second moment of ``Y(τ)``, given the visited states,

    ``S(τ) = Σ_{t,s} ρ̄_t ρ̄_s · G_{min(t,s), max(t,s)}(τ)^½``,  ``G_{t,s} = Π_{j<=t} c4(s_j) · Π_{t<j<=s} c2(s_j)`` (t <= s):

    the actions weighted up to t twice enter through ``c4``, those weighted once more between t and s through ``c2``.

    :param integrals: from :func:`log_prefix_integrals`
    :param log_reward_bounds: shape ``(N, H)``, ``log ρ̄_t`` (-inf after a trajectory's end)
    :return: shape ``(K, N)``, ``+inf`` where an integral diverges
    """
    a, b, diverges = integrals
    log_s = log_ordered_pair_sum(log_reward_bounds + 0.5 * (a - b), log_reward_bounds + 0.5 * b)
    return th.where(diverges, th.full_like(log_s, math.inf), log_s)


def log_max_prefix_divergence(integrals: PrefixIntegrals) -> th.Tensor:
    """
    ``log max_{t<=s} G_{t,s}(τ)`` (P.9), the largest of the prefix divergences of :func:`log_per_decision_divergence_sum`
    along a trajectory: PDIS-PO²PE's trust-region quantity. When Φ = p (the thesis's C = J = 1), ``c2 = 1`` and
    ``c4 = E_p[(p/q_ν)²] >= 1``, so it is ``Π_t c4(s_t)``, the IS bound's: the same threshold allows the same step.

    :param integrals: from :func:`log_prefix_integrals`
    :return: shape ``(K, N)``, ``+inf`` where an integral diverges
    """
    a, b, diverges = integrals
    log_g = (b + th.cummax(a - b, dim=-1).values).max(dim=-1).values  # max_s [B_s + max_{t<=s} (A_t - B_t)]
    return th.where(diverges, th.full_like(log_g, math.inf), log_g)


class PerDecisionTerms(NamedTuple):
    """The per-trajectory pieces of the per-decision bound (:func:`per_decision_trajectory_terms`)."""

    log_y: th.Tensor  #: shape ``(N,)``, ``log Y(τ)`` (P.5), the summand of the second-moment estimate
    log_g: th.Tensor  #: shape ``(K, N)``, ``log max_{t<=s} G_{t,s}(τ)`` (P.9), the trust-region quantity
    log_s: th.Tensor | None  #: shape ``(K, N)``, ``log S(τ)`` (P.7), the penalty's (None without penalisation)


def per_decision_trajectory_terms(
    log_rewards: th.Tensor,
    log_reward_bounds: th.Tensor,
    log_weights_nu: th.Tensor,
    log_weights_phi: th.Tensor,
    log_c4_steps: th.Tensor,
    log_c2_steps: th.Tensor,
    penalization: bool = True,
) -> PerDecisionTerms:
    """
    The per-trajectory pieces of :func:`per_decision_bound` for trajectories laid out as ``(N, H)`` (a whole memory, or
    one of its :class:`TrajectoryBlocks`): every one is a running sum along its own trajectory.

    :param log_rewards: shape ``(N, H)``, ``log ρ_t``
    :param log_reward_bounds: shape ``(N, H)``, ``log ρ̄_t`` (-inf after the end)
    :param log_weights_nu: shape ``(N, H)``, prefix ``log p / q_ν`` (differentiable)
    :param log_weights_phi: shape ``(N, H)``, prefix ``log p / Φ``
    :param log_c4_steps: shape ``(K, N, H)``, per-state ``log ∫ p⁴ / (q_k q_ν²)`` (differentiable)
    :param log_c2_steps: shape ``(K, N, H)``, per-state ``log ∫ p² / q_k``
    :param penalization: compute ``log S`` (the penalty's)
    """
    log_y = log_per_decision_second_moment(log_rewards, log_weights_nu, log_weights_phi)
    integrals = log_prefix_integrals(log_c4_steps, log_c2_steps)
    log_s = log_per_decision_divergence_sum(integrals, log_reward_bounds) if penalization else None
    return PerDecisionTerms(log_y, log_max_prefix_divergence(integrals), log_s)


def per_decision_bound_from_terms(
    terms: PerDecisionTerms,
    log_trajectory_weights: th.Tensor,
    delta: float,
    penalization: bool = True,
    confidence: str = "cantelli",
) -> BoundTerms:
    """
    The PDIS-PO²PE bound ("pdis-max", P.8) from its per-trajectory pieces (:func:`per_decision_trajectory_terms`):
    ``L = d̂ + sqrt(c_δ · D_S / N)``, ``d̂ = (1/N) Σ_τ Y(τ)`` the estimate of ``E_ν[Ĵ²]`` (P.5) and ``D_S`` the mean over
    trajectories of ``S(τ)²`` (P.7), harmonic mean over components as in :func:`log_divergence_from_products`; its
    trust-region quantity ``log D`` is the same combination of the largest prefix divergences (P.9).

    :param terms: per trajectory (all N of the memory)
    :param log_trajectory_weights: shape ``(N,)``, ``log p² / (q_ν Φ)`` of the whole trajectories (reported only)
    :param delta: confidence δ
    :param penalization: add the confidence term
    :param confidence: ``"cantelli"`` or ``"bernstein"``
    """
    n_trajectories = terms.log_y.shape[-1]
    log_moment = _exact_log(log_mean_exp(_finite_log(terms.log_y)))
    log_d = log_divergence_from_products(terms.log_g)
    if penalization:
        assert terms.log_s is not None
        log_d_s = log_divergence_from_products(_finite_log(2.0 * terms.log_s))
        log_pen = 0.5 * (math.log(confidence_constant(delta, confidence)) + log_d_s - math.log(n_trajectories))
        log_bound = th.logaddexp(log_moment, log_pen)
    else:
        log_pen = th.full_like(log_moment, -math.inf)
        log_bound = log_moment
    return BoundTerms(log_bound, log_moment, log_pen, log_d, log_trajectory_weights)


def per_decision_bound(
    log_rewards: th.Tensor,
    log_reward_bounds: th.Tensor,
    log_weights_nu: th.Tensor,
    log_weights_phi: th.Tensor,
    log_c4_steps: th.Tensor,
    log_c2_steps: th.Tensor,
    log_trajectory_weights: th.Tensor,
    delta: float,
    penalization: bool = True,
    confidence: str = "cantelli",
) -> BoundTerms:
    """
    The PDIS-PO²PE bound ("pdis-max", P.8) of trajectories laid out as ``(N, H)``:
    :func:`per_decision_trajectory_terms`, then :func:`per_decision_bound_from_terms`. With the only non-zero reward
    on every trajectory's last step and equal lengths, every term is the IS bound's with α = 2 and h = R
    (:func:`renyi_bound`).

    :param log_rewards: shape ``(N, H)``, ``log ρ_t``
    :param log_reward_bounds: shape ``(N, H)``, ``log ρ̄_t``, the bound on ``ρ_t`` (-inf after the end)
    :param log_weights_nu: shape ``(N, H)``, prefix ``log p / q_ν`` (differentiable)
    :param log_weights_phi: shape ``(N, H)``, prefix ``log p / Φ``
    :param log_c4_steps: shape ``(K, N, H)``, per-state ``log ∫ p⁴ / (q_k q_ν²)`` (differentiable)
    :param log_c2_steps: shape ``(K, N, H)``, per-state ``log ∫ p² / q_k``
    :param log_trajectory_weights: shape ``(N,)``, ``log p² / (q_ν Φ)`` of the whole trajectories (reported only)
    :param delta: confidence δ
    :param penalization: add the confidence term
    :param confidence: ``"cantelli"`` or ``"bernstein"``
    """
    terms = per_decision_trajectory_terms(
        log_rewards, log_reward_bounds, log_weights_nu, log_weights_phi, log_c4_steps, log_c2_steps, penalization
    )
    return per_decision_bound_from_terms(terms, log_trajectory_weights, delta, penalization, confidence)


def _relative_prefix_ratios(log_rho: th.Tensor, positions: th.Tensor, horizon: int) -> tuple[th.Tensor, th.Tensor]:
    """
    The prefix ratios ρ of every stored step relative to the largest at its time step (in (0, 1], exactly 1 there),
    and which step is that largest (one per position, the first in stored order on ties).
    """
    largest = log_rho.new_full((horizon,), -math.inf).scatter_reduce(0, positions, log_rho, "amax")
    rho = th.exp(log_rho - largest[positions])
    index = th.arange(len(rho))
    top = th.full((horizon,), len(rho)).scatter_reduce(0, positions, th.where(rho == 1.0, index, len(rho)), "amin")
    return rho, index == top[positions]


def per_decision_control_variate(
    log_q_step_gradient: th.Tensor, log_rho: th.Tensor, positions: th.Tensor, horizon: int
) -> th.Tensor:
    """
    Beyond the thesis: the per-step coefficients ``κ_{τ,j} = b_j^{(-τ)} ρ_{τ,j}`` of a control variate for the moment
    estimate's part of PDIS-PO²PE's search gradient ``∇_ν log L`` (P.10 of ``docs/pdis.md``): a baseline per time step.

    - The estimate d̂ (P.4) depends on ν through the per-step ``log q_ν(a_j|s_j)`` of every prefix weight, so that part
      of the gradient is ``Σ_τ Σ_j g_{τ,j} ∇ log q_ν(a_j|s_j)``, ``g_{τ,j} = ∂ log L / ∂ log q_ν(a_j|s_j)`` (the
      confidence term depends on ν through its per-state integrals only).
    - With ``ρ_{τ,j} = q_ν(τ_{0:j}) / Φ(τ_{0:j})`` (the prefix's), ``E[Σ_τ ρ_{τ,j} ∇ log q_ν(a_j|s_j)] = N E_ν[∇ log
      q_ν(a_j|s_j)] = 0`` for every j (n trajectories from each component; whether a trajectory reaches step j is
      decided before ``a_j``): for coefficients that do not depend on τ's own steps, the subtracted score has zero mean.
    - ``b_j^{(-τ)} = Σ_{τ'≠τ} g_{τ',j} ρ_{τ',j} / Σ_{τ'≠τ} ρ_{τ',j}²``: the least-squares fit of g on ρ at step j over
      the *other* trajectories that reach it (leave one out: for a fixed ν, ``L g_{τ',j}`` is a function of τ' alone, so
      no trajectory's own steps enter its coefficient; the factor 1/L of ``∂ log L`` is common to the whole direction,
      which the search normalises). 0 where no other trajectory reaches j.
    - With one batch at the target (C = 1, the first step: ρ = 1), by (P.6) ``g_{τ,j} ∝ -G_{τ,j}²``, the squared reward-to-go,
      and the direction becomes ``Σ_τ Σ_j ∇ log q_ν(a_j|s_j) (G_{τ,j}² - mean_{τ'≠τ} G_{τ',j}²)``: G(PO)MDP with a baseline
      per time step.

    κ does not change when the ρ at one step are scaled together, so they are computed relative to the largest (1); the
    others' sums of that largest one are summed without it, not subtracted, so a ρ far above the rest loses no digits
    (the rest underflowing to 0 counts as no other trajectory). The others' ``Σ g ρ`` of any other step is the step's
    sum minus its own ``g ρ``: where that term dominates, digits go, an error small against the step's own g.

    :param log_q_step_gradient: shape ``(T,)``, ``g`` at every stored step
    :param log_rho: shape ``(T,)``, ``log q_ν(τ_{0:j}) - log Φ(τ_{0:j})`` at every stored step
    :param positions: shape ``(T,)``, the time step j of every stored step (:func:`step_positions`)
    :param horizon: the longest trajectory
    :return: shape ``(T,)``, ``κ`` (to subtract as ``Σ κ log q_ν(a_j|s_j)``, κ held constant)
    """
    # a trajectory has one step at each position: its own step out of position j's sums leaves the trajectory out
    rho, is_top = _relative_prefix_ratios(log_rho, positions, horizon)  # ρ = 1 at one step per position

    def per_position(values: th.Tensor) -> th.Tensor:
        return rho.new_zeros(horizon).scatter_add(0, positions, values)[positions]

    g_rho, rho_squared = log_q_step_gradient * rho, rho * rho
    rest_numerator = per_position(th.where(is_top, 0.0, g_rho))  # the sums without the step's largest ρ
    rest_denominator = per_position(th.where(is_top, 0.0, rho_squared))
    top_g = per_position(th.where(is_top, log_q_step_gradient, 0.0))  # g of the largest (its ρ is 1)
    # the largest: the rest; any other: the rest without itself (the rest holds it, the result is >= 1), with the largest
    others_numerator = th.where(is_top, rest_numerator, rest_numerator - g_rho + top_g)
    others_denominator = th.where(is_top, rest_denominator, rest_denominator - rho_squared + 1.0)
    fitted = others_denominator > 0.0
    b = th.where(fitted, others_numerator / th.where(fitted, others_denominator, 1.0), 0.0)
    return b * rho


#: How PDIS-PO²PE's search gradient credits each step's action: "moment", the gradient of the bound (the thesis);
#: "return", every step's credit divided by its scale of the reward-to-go (:func:`per_decision_credit_scale`);
#: "policy_gradient", the per-decision policy gradient of the return with a discounted reward-to-go
#: (:func:`per_decision_reward_to_go`), the bound setting only the step's length; "advantage", the same with each
#: action's reward-to-go replaced by a generalised advantage estimate on a learned state value (:func:`temporal_differences`).
PER_STEP_CREDITS = ("moment", "return", "policy_gradient", "advantage")


def temporal_differences(
    rewards: th.Tensor,
    values: th.Tensor,
    episode_index: th.Tensor,
    positions: th.Tensor,
    horizon: int,
    discount: float = 1.0,
) -> th.Tensor:
    """
    Beyond the thesis: the temporal differences ``δ_t = r_t + discount V(s_{t+1}) - V(s_t)`` of every stored step, with
    ``V(s_{t+1}) = 0`` after a trajectory's last step (``per_step_credit="advantage"``; P.13 of ``docs/pdis.md``). PO²PE's
    objective is the return of the whole episode, whether it ended or reached its time limit: nothing follows the last
    step, so the value after it is 0 (the value function sees the time step, :mod:`sb3_po2pe.common.value_function`).

    :param rewards: shape ``(T,)``, the stored rewards
    :param values: shape ``(T,)``, ``V(s_t)`` at every stored step
    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) of every stored step
    :param positions: shape ``(T,)``, the time step of every stored step (:func:`step_positions`)
    :param horizon: the longest trajectory
    :param discount: in (0, 1]
    :return: shape ``(T,)``, δ
    """
    n_trajectories = int(episode_index.max()) + 1 if len(episode_index) else 0
    dense = pad_steps(values, episode_index, positions, n_trajectories, horizon + 1, 0.0)  # 0 from each end on
    following = dense[episode_index, positions + 1]
    return rewards + discount * following - values


def generalised_advantages(
    log_rho: th.Tensor,
    deltas: th.Tensor,
    episode_index: th.Tensor,
    positions: th.Tensor,
    horizon: int,
    discount: float,
    credit_lambda: float,
) -> th.Tensor:
    """
    Beyond the thesis: the per-decision generalised advantage estimate of every stored step, times its prefix ratio
    (``per_step_credit="advantage"``; P.13 of ``docs/pdis.md``),

        ``A_{τ,j} = Σ_{t>=j} (discount λ)^(t-j) ρ_{τ,t} δ_t``,   ``ρ_{τ,t} = q_ν(τ_{0:t}) / Φ(τ_{0:t})``,

    :func:`per_decision_reward_to_go` on the temporal differences with the discount ``discount λ``. With ρ = 1 (one
    batch, at its behavioural policy) it is GAE(γ, λ) (Schulman et al., 2016). With λ = 1 it is the reward-to-go of
    (P.12) plus terms of zero mean over the memory's sampling for a V that does not depend on the memory's trajectories
    (``-ρ_{τ,j} V(s_j)``, a state baseline, and ``discount^(t-j) (ρ_{τ,t-1} - ρ_{τ,t}) V(s_t)`` for t > j, each of zero
    mean given the trajectory up to ``s_t``; a V fitted on the memory makes that approximate); with λ < 1 it trades that
    unbiasedness for the lower variance of the bootstrapped V, as GAE does.

    :param log_rho: shape ``(T,)``, ``log q_ν(τ_{0:t}) - log Φ(τ_{0:t})``; zeros: on-policy GAE
    :param deltas: shape ``(T,)``, :func:`temporal_differences`
    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) of every stored step
    :param positions: shape ``(T,)``, the time step of every stored step
    :param horizon: the longest trajectory
    :param discount: the δ's discount, in (0, 1]
    :param credit_lambda: λ, in [0, 1]
    :return: shape ``(T,)``, ``A`` divided by ``exp(max log ρ)``
    """
    return per_decision_reward_to_go(log_rho, deltas, episode_index, positions, horizon, discount * credit_lambda)


def per_decision_reward_to_go(
    log_rho: th.Tensor,
    rewards: th.Tensor,
    episode_index: th.Tensor,
    positions: th.Tensor,
    horizon: int,
    discount: float = 1.0,
) -> th.Tensor:
    """
    Beyond the thesis: the per-decision importance-sampling estimate of every step's discounted reward-to-go relative
    to its prefix, times the prefix ratio (``per_step_credit="policy_gradient"``; P.12 of ``docs/pdis.md``),

        ``Q_{τ,j} = Σ_{t>=j} discount^(t-j) ρ_{τ,t} r_t``,   ``ρ_{τ,t} = q_ν(τ_{0:t}) / Φ(τ_{0:t})``,

    so that ``E[Σ_τ Σ_j Q_{τ,j} ∇ log q_ν(a_j|s_j)] = N E_ν[Σ_j ∇ log q_ν(a_j|s_j) Σ_{t>=j} discount^(t-j) r_t]``: the
    policy gradient at ν, each action credited with the discounted rewards that follow it (with ``discount`` < 1 the
    credit of the discounted-advantage estimators of TRPO and PPO, each step weighted alike, not by ``discount^j``).

    Computed with the ρ relative to the largest over the memory (a factor common to every Q, which the search's
    normalised step does not see; ρ far below it underflow to 0), by a backward recursion over the time steps.

    :param log_rho: shape ``(T,)``, ``log q_ν(τ_{0:t}) - log Φ(τ_{0:t})`` at every stored step
    :param rewards: shape ``(T,)``, the rewards ``r_t`` (the stored ones: a translation would add ``-min r`` per step,
        which rewards or punishes the episode's length where that depends on the policy)
    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) of every stored step
    :param positions: shape ``(T,)``, the time step of every stored step (:func:`step_positions`)
    :param horizon: the longest trajectory
    :param discount: in [0, 1]
    :return: shape ``(T,)``, ``Q`` divided by ``exp(max log ρ)``
    """
    n_trajectories = int(episode_index.max()) + 1 if len(episode_index) else 0
    weighted = th.exp(log_rho - log_rho.max()) * rewards
    values = pad_steps(weighted, episode_index, positions, n_trajectories, horizon, 0.0)  # 0 after each end
    to_go = th.zeros_like(values)
    running = values.new_zeros(n_trajectories)
    for t in range(horizon - 1, -1, -1):
        running = values[:, t] + discount * running
        to_go[:, t] = running
    return to_go[episode_index, positions]


def per_decision_credit_scale(
    log_q_step_gradient: th.Tensor, log_rho: th.Tensor, episode_index: th.Tensor, positions: th.Tensor, horizon: int
) -> th.Tensor:
    """
    Beyond the thesis: per-step factors ``c_{τ,j}`` that weight PDIS-PO²PE's time steps alike in its search gradient
    (``per_step_credit="return"``; P.11 of ``docs/pdis.md``).

    - The moment part of the direction credits the action of step j with ``g_{τ,j}``; at the target with C = 1,
      ``g ∝ -G_{τ,j}²`` (P.6), and after the baseline (P.10) ``G² - mean G² ≈ 2 Ḡ_j (G - Ḡ_j)``: a policy gradient of the
      return at step j, weighted by the step's mean reward-to-go ``Ḡ_j``. The early steps, where most of the episode is
      still to come, dominate; the last ones count for nearly nothing, while TRPO and PPO weight every step alike.
    - ``c_{τ,j} = r^{(-τ)} / sqrt(m_j^{(-τ)})`` with ``m_j^{(-τ)} = Σ_{τ'≠τ} ρ_{τ',j} |g_{τ',j}| / Σ_{τ'≠τ} ρ_{τ',j}``,
      the ρ-weighted mean of ``|g|`` at step j over the *other* trajectories that reach it (leave one out, as the
      baseline), and ``r^{(-τ)}`` the mean of ``sqrt(m_j^{(-τ)})`` over the steps, weighted by how many other
      trajectories reach each (it keeps the moment part's overall size near the confidence term's: the credit's total
      changes by ``(mean sqrt m)² / mean m <= 1``, 0.75 when ``Ḡ_j`` falls linearly). No trajectory's own steps enter
      its factors, so the baseline's subtracted term keeps its zero mean; the direction's mean is no longer the bound's
      gradient (by design: the step still obeys the divergence rule).
    - At the target with C = 1: ``c_j ∝ 1 / RMS_{τ'≠τ}(G_{τ',j})``, and the credit ``c_j (G² - mean G²)`` is about
      ``2 (G - Ḡ_j)`` times a constant: G(PO)MDP on the return with a per-time-step baseline. With C > 1 the steps are
      weighted alike only roughly: ``m_j`` then also carries the spread of the prefix ratios, which grows with j.
    - 0 where no other trajectory reaches step j, or where their ``|g|`` is 0 there (no credit to give).

    The sums run in log space over the trajectories laid out ``(N, H)``, the others' as exclusive prefix plus suffix
    sums (nothing subtracted): no digits are lost when a trajectory's own ``ρ |g|`` dominates a step, and no ρ
    underflows however far below the largest it lies.

    :param log_q_step_gradient: shape ``(T,)``, ``g`` at every stored step
    :param log_rho: shape ``(T,)``, ``log q_ν(τ_{0:j}) - log Φ(τ_{0:j})`` at every stored step
    :param episode_index: shape ``(T,)``, the trajectory (0 .. N-1) of every stored step
    :param positions: shape ``(T,)``, the time step j of every stored step (:func:`step_positions`)
    :param horizon: the longest trajectory
    :return: shape ``(T,)``, ``c`` (>= 0)
    """
    n_trajectories = int(episode_index.max()) + 1 if len(episode_index) else 0
    log_magnitude = th.log(log_q_step_gradient.abs())  # -inf where g = 0

    def others(per_step: th.Tensor) -> th.Tensor:
        """``log Σ_{τ'≠τ} exp(x_{τ',j})`` for every (τ, j): exclusive prefix and suffix log-sums over the trajectories."""
        dense = pad_steps(per_step, episode_index, positions, n_trajectories, horizon, -math.inf)  # (N, H)
        empty = dense.new_full((1, horizon), -math.inf)
        before = th.cat([empty, th.logcumsumexp(dense, dim=0)[:-1]])
        after = th.cat([th.logcumsumexp(dense.flip(0), dim=0).flip(0)[1:], empty])
        return th.logaddexp(before, after)

    log_numerator, log_denominator = others(log_rho + log_magnitude), others(log_rho)
    reached = pad_steps(th.ones_like(log_rho), episode_index, positions, n_trajectories, horizon, 0.0)
    count = reached.sum(dim=0, keepdim=True) - reached  # how many other trajectories reach each step
    fitted = (count > 0) & th.isfinite(log_numerator) & th.isfinite(log_denominator)
    root = th.where(fitted, th.exp(0.5 * (log_numerator - log_denominator)), 0.0)
    weight = th.where(fitted, count, 0.0)
    total = weight.sum(dim=1, keepdim=True)
    reference = th.where(total > 0, (weight * root).sum(dim=1, keepdim=True) / th.where(total > 0, total, 1.0), 0.0)
    scale = th.where(fitted, reference / th.where(fitted, root, 1.0), 0.0)
    return scale[episode_index, positions]


# POIS: Policy Optimization via Importance Sampling (thesis §3.7.4; Metelli et al., NeurIPS 2018)
# ---------------------------------------------------------------------------------------------------
# The thesis's §3.7.4 numbers none of its equations: the comments cite the section and the POIS paper
# ("Policy Optimization via Importance Sampling", Metelli, Papini, Faccio and Restelli, NeurIPS 2018).
# The roles are those of the paper, reversed with respect to PO²PE: the batch was collected with the
# *behavioural* policy π_θ, and the *target* π_θ' is the candidate being optimised. The "max-d2" surrogate,
# the one the thesis's runs used, as the authors' code computes it:
#
#     L(θ'/θ) = Ĵ(θ'/θ) - R · sqrt((1 - δ)/δ · d̂_2(p_θ' ‖ p_θ) / N),   Ĵ = (1/N) Σ_i w_i R_i,   R = max_i |R_i|,
#
# with whole-trajectory weights w_i = p_θ'(τ_i) / p_θ(τ_i) (eq. 3.11: only the policy terms remain) and d̂_2
# the per-state closed forms multiplied along every trajectory and averaged (the thesis writes per-decision
# weights and the Σ_t c_t form of the journal version; docs/pois.md, "Where we follow the original code").

#: Surrogates of :func:`pois_bound`: the penalty scaled by ``max |R|`` (the thesis's), by the std of R, or none.
POIS_BOUNDS = ("max-d2", "std-d2", "J")


def log_gaussian_renyi(
    mean_p: th.Tensor, log_std_p: th.Tensor, mean_q: th.Tensor, log_std_q: th.Tensor, alpha: float = 2.0
) -> th.Tensor:
    """
    ``log d_α(P‖Q) = D_α(P‖Q)`` (Definition 3.6.1, ``D_α = 1/(α-1) · log ∫ p^α q^(1-α)``) between diagonal
    Gaussians, per state: the :func:`log_gaussian_power_integral` with powers ``(α, 1 - α)``, over ``α - 1``.

    In one dimension, ``D_α = α (μ_p - μ_q)² / (2 σ_α²) - 1/(2(α-1)) · log(σ_α² / (σ_p^(2(1-α)) σ_q^(2α)))`` with
    ``σ_α² = α σ_q² + (1 - α) σ_p²`` (the closed form the POIS paper uses); it is finite only where ``σ_α² > 0``
    (α = 2: ``σ_p² < 2 σ_q²``), ``+inf`` elsewhere. With equal stds, ``D_2 = Σ_a (μ_p - μ_q)² / σ²``.

    :param mean_p: means of P (the target), shape ``(..., A)``
    :param log_std_p: its log-stds, broadcastable
    :param mean_q: means of Q (the behavioural policy)
    :param log_std_q: its log-stds
    :param alpha: the order α > 1
    :return: ``D_α`` per state, shape ``(...)``
    """
    if not alpha > 1.0:
        raise ValueError(f"alpha must be > 1 (the order of the Rényi divergence), got {alpha!r}")
    log_integral = log_gaussian_power_integral((mean_p, mean_q), (log_std_p, log_std_q), (alpha, 1.0 - alpha))
    return log_integral / (alpha - 1.0)


def log_empirical_renyi(log_d_steps: th.Tensor, episode_index: th.Tensor, n_trajectories: int) -> th.Tensor:
    """
    ``log d̂_2(p_θ' ‖ p_θ) = log (1/N) Σ_i Π_t d_2(π_θ'(·|s_t^i) ‖ π_θ(·|s_t^i))``: the sample estimate of the
    divergence between trajectory distributions that POIS penalises (POIS paper §5.1, control-based POIS; the
    authors' code logs it as ``EmpiricalD2``): the per-state closed forms of :func:`log_gaussian_renyi` multiplied
    along each trajectory, then averaged over the trajectories. It is the mean of ``E[w_i² | s_0, s_1, ...]``, hence
    unbiased for ``d_2`` when the states do not depend on the actions (the thesis's §3.7.4 writes the plain sample
    mean of ``w_i²`` instead).

    :param log_d_steps: shape ``(T,)``, ``log d_2`` at every stored state (``+inf`` where it diverges)
    :param episode_index: shape ``(T,)``
    :param n_trajectories: N
    :return: scalar ``log d̂_2``
    """
    return log_mean_exp(trajectory_sums(log_d_steps, episode_index, n_trajectories))


def importance_weighted_mean(log_weights: th.Tensor, values: th.Tensor) -> th.Tensor:
    """
    ``(1/N) Σ_i w_i x_i`` for weights given by their logs and values of any sign: with ``x_i = R_i`` the importance
    sampling estimate ``Ĵ(θ'/θ)`` of the target's expected return (thesis §3.7.4, with whole-trajectory weights),
    unbiased when the weights are ``p_θ'(τ) / p_θ(τ)``. Computed as ``exp(m) · (1/N) Σ_i exp(log w_i - m) x_i``,
    ``m = max_i log w_i``: exact, with an exact gradient, and no overflow of the terms ``w_i x_i`` (only where
    ``exp(m)`` itself overflows float64, ``m > 709``, is the result infinite or NaN: a point the line search rejects).

    :param log_weights: shape ``(N,)``
    :param values: shape ``(N,)``
    :return: scalar
    """
    shift = log_weights.max().detach()
    return th.exp(shift) * (th.exp(log_weights - shift) * values).mean()


def pois_return_scale(returns: th.Tensor, bound: str) -> float:
    """
    The return factor of the POIS penalty: ``max_i |R_i|`` for ``"max-d2"`` (the bound on ``‖R‖_∞`` that POIS
    paper Theorem 4.1 needs, estimated on the batch as the authors' code does), the standard deviation of the
    returns (population form) for ``"std-d2"``, 0 for ``"J"`` (no penalty).
    """
    if bound == "max-d2":
        return float(returns.abs().max())
    if bound == "std-d2":
        return float(returns.std(unbiased=False))
    if bound == "J":
        return 0.0
    raise ValueError(f"bound must be one of {POIS_BOUNDS}, got {bound!r}")


class POISTerms(NamedTuple):
    """The pieces of the POIS surrogate for one candidate target θ' (float64)."""

    bound: th.Tensor  #: L(θ'/θ), maximised
    is_return: th.Tensor  #: Ĵ(θ'/θ), the importance-weighted return
    penalty: th.Tensor  #: R · sqrt(c_δ d̂_2 / N)
    log_d2: th.Tensor  #: log d̂_2(p_θ' ‖ p_θ)
    log_weights: th.Tensor  #: per-trajectory log w_i


def pois_bound(
    log_target: th.Tensor,
    log_behavioural: th.Tensor,
    returns: th.Tensor,
    log_d_steps: th.Tensor,
    episode_index: th.Tensor,
    delta: float,
    bound: str = "max-d2",
) -> POISTerms:
    """
    The POIS surrogate ``L(θ'/θ) = Ĵ(θ'/θ) - λ sqrt(d̂_2(p_θ' ‖ p_θ) / N)``, ``λ = R sqrt((1 - δ)/δ)`` (thesis §3.7.4;
    POIS paper, Theorem 4.1 and the surrogate built on it): with probability at least 1 - δ, the target's expected
    return is at least the importance-weighted estimate minus this penalty (Cantelli's inequality with
    ``Var[w R] <= ‖R‖²_∞ d_2``).

    :param log_target: shape ``(N,)``, ``log p_θ'(τ_i)`` (policy terms only; differentiable)
    :param log_behavioural: shape ``(N,)``, ``log p_θ(τ_i)`` of the policy that collected the batch
    :param returns: shape ``(N,)``, the returns ``R_i`` (any sign)
    :param log_d_steps: shape ``(T,)``, ``log d_2(π_θ'(·|s_t) ‖ π_θ(·|s_t))`` at every stored state (differentiable)
    :param episode_index: shape ``(T,)``
    :param delta: confidence δ in (0, 1); larger δ gives a smaller penalty
    :param bound: ``"max-d2"`` (the thesis's), ``"std-d2"`` or ``"J"``, see :func:`pois_return_scale`
    """
    n_trajectories = returns.shape[0]
    log_weights = log_target - log_behavioural
    is_return = importance_weighted_mean(log_weights, returns)
    log_d2 = log_empirical_renyi(log_d_steps, episode_index, n_trajectories)
    scale = pois_return_scale(returns, bound)
    if scale > 0.0:
        log_const = math.log(confidence_constant(delta, "cantelli"))
        penalty = scale * th.exp(0.5 * (log_const + log_d2 - math.log(n_trajectories)))
    else:
        penalty = th.zeros_like(is_return)
    return POISTerms(is_return - penalty, is_return, penalty, log_d2, log_weights)
