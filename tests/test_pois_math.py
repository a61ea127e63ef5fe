"""
POIS's math against independent truths: the importance-weighted return is unbiased (Monte Carlo), the Gaussian
Rényi closed form agrees with quadrature, the trajectory estimate d̂_2 with the mean of the squared weights, the
surrogate with a direct computation and its gradient with finite differences; the line searches never accept a
point worse than the start.
"""

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy import integrate, stats

from sb3_po2pe.common.importance_sampling import (
    gaussian_log_prob,
    importance_weighted_mean,
    log_empirical_renyi,
    log_gaussian_power_integral,
    log_gaussian_renyi,
    pois_bound,
    pois_return_scale,
    trajectory_sums,
)
from sb3_po2pe.common.memory import Batch
from sb3_po2pe.common.policies import LinearPolicy, MlpPolicy
from sb3_po2pe.pois.line_search import binary_line_search, parabolic_epsilon, parabolic_line_search
from sb3_po2pe.pois.offline_optimisation import optimise_offline
from sb3_po2pe.pois.surrogate import POISSurrogate


def t(x) -> th.Tensor:
    return th.as_tensor(np.asarray(x, dtype=np.float64))


# -------------------------------------------------------------------------------------------------
# The importance-weighted return
# -------------------------------------------------------------------------------------------------
def test_importance_weighted_return_is_unbiased():
    # Three steps at fixed states s_t, a linear Gaussian policy μ(s) = θ s, return R = Σ_t a_t² + 3 a_0 - 5:
    # under the target, E[R] = Σ_t ((θ' s_t)² + σ'²) + 3 θ' s_0 - 5 in closed form.
    rng = np.random.default_rng(0)
    states = np.array([1.0, -0.5, 2.0])
    theta_b, sigma_b = 0.2, 0.7  # behavioural policy: collects the trajectories
    theta_t, sigma_t = 0.45, 0.55  # target policy: the one evaluated
    truth = float(np.sum((theta_t * states) ** 2 + sigma_t**2) + 3 * theta_t * states[0] - 5)
    n = 200_000
    actions = theta_b * states + sigma_b * rng.standard_normal((n, 3))
    returns = (actions**2).sum(axis=1) + 3 * actions[:, 0] - 5
    a = t(actions.reshape(-1, 1))
    index = th.repeat_interleave(th.arange(n), 3)
    mean_b = t(np.tile(theta_b * states, n).reshape(-1, 1))
    mean_t = t(np.tile(theta_t * states, n).reshape(-1, 1))
    log_b = trajectory_sums(gaussian_log_prob(a, mean_b, t([math.log(sigma_b)])), index, n)
    log_t = trajectory_sums(gaussian_log_prob(a, mean_t, t([math.log(sigma_t)])), index, n)
    log_w = log_t - log_b
    estimate = float(importance_weighted_mean(log_w, t(returns)))
    terms = th.exp(log_w) * t(returns)
    standard_error = float(terms.std()) / math.sqrt(n)
    assert abs(estimate - truth) < 4 * standard_error, (estimate, truth, standard_error)
    # the test has power: the behavioural average, or inverted weights, miss by many standard errors
    assert abs(returns.mean() - truth) > 20 * standard_error
    assert abs(float(importance_weighted_mean(-log_w, t(returns))) - truth) > 20 * standard_error


def test_importance_weighted_mean_survives_huge_log_weights():
    # e^705 · 1e3 overflows float64, so a term-by-term sum of w_i R_i gives inf - inf; the result itself is finite
    log_w, values = t([705.0, 705.0]), t([1e3, -999.0])
    with np.errstate(over="ignore", invalid="ignore"):
        assert math.isnan(float(np.mean(np.exp(log_w.numpy()) * values.numpy())))
    assert float(importance_weighted_mean(log_w, values)) == pytest.approx(0.5 * math.exp(705.0), rel=1e-12)
    assert float(importance_weighted_mean(t([2.0, 1.0]), t([1.0, -1.0]))) == pytest.approx((math.e**2 - math.e) / 2)


# -------------------------------------------------------------------------------------------------
# The exponentiated Rényi divergence between Gaussians
# -------------------------------------------------------------------------------------------------
def quad_renyi(mu_p, s_p, mu_q, s_q, alpha):
    """D_α(P‖Q) = log ∫ p^α q^(1-α) / (α - 1) by adaptive quadrature."""

    def integrand(x):
        return math.exp(alpha * stats.norm.logpdf(x, mu_p, s_p) + (1 - alpha) * stats.norm.logpdf(x, mu_q, s_q))

    value, _ = integrate.quad(integrand, mu_p - 60, mu_p + 60, points=[mu_p, mu_q], limit=400)
    return math.log(value) / (alpha - 1)


@pytest.mark.parametrize("alpha", [2.0, 1.5, 3.0])
def test_renyi_closed_form_matches_quadrature(alpha):
    rng = np.random.default_rng(1)
    for _ in range(12):
        mu_p, mu_q = rng.normal(0.0, 1.0, size=2)
        s_q = rng.uniform(0.3, 1.0)
        # finite only where σ_α² = α σ_q² + (1 - α) σ_p² > 0
        s_p = s_q * rng.uniform(0.6, 0.98 * math.sqrt(alpha / (alpha - 1)))
        closed = log_gaussian_renyi(t([mu_p]), t([math.log(s_p)]), t([mu_q]), t([math.log(s_q)]), alpha)
        assert float(closed) == pytest.approx(quad_renyi(mu_p, s_p, mu_q, s_q, alpha), rel=1e-6, abs=1e-8)


def test_renyi_special_cases():
    # equal stds: D_2 = Σ (μ_p - μ_q)² / σ²; a product over dimensions is a sum of logs
    mu_p, mu_q, sigma = np.array([0.3, -1.2]), np.array([-0.1, 0.4]), 0.37
    log_s = t([math.log(sigma)] * 2)
    closed = log_gaussian_renyi(t(mu_p), log_s, t(mu_q), log_s, 2.0)
    assert float(closed) == pytest.approx(float(np.sum((mu_p - mu_q) ** 2)) / sigma**2, rel=1e-12)
    per_dim = sum(quad_renyi(mu_p[d], sigma, mu_q[d], sigma, 2.0) for d in range(2))
    assert float(closed) == pytest.approx(per_dim, rel=1e-6)
    assert float(log_gaussian_renyi(t([0.2]), t([-1.0]), t([0.2]), t([-1.0]))) == pytest.approx(0.0, abs=1e-14)
    # σ_p² >= 2 σ_q²: ∫ p² / q diverges
    assert math.isinf(float(log_gaussian_renyi(t([0.0]), t([math.log(1.5)]), t([0.0]), t([0.0]))))
    with pytest.raises(ValueError, match="alpha"):
        log_gaussian_renyi(t([0.0]), t([0.0]), t([0.0]), t([0.0]), 1.0)
    with pytest.raises(ValueError, match="powers"):
        log_gaussian_power_integral((t([0.0]), t([0.0])), (t([0.0]), t([0.0])), (2.0, -0.5))


def test_empirical_d2_is_the_mean_of_squared_weights_when_states_ignore_actions():
    # With states that do not depend on the actions, E[w² | states] = Π_t d_2(π'(·|s_t) ‖ π(·|s_t)): the estimate
    # d̂_2 agrees with the Monte-Carlo mean of w² over the same states.
    rng = np.random.default_rng(2)
    n, horizon = 50_000, 2
    states = rng.normal(size=(n, horizon))
    theta_b, theta_t, log_s_b, log_s_t = 0.1, 0.35, math.log(0.6), math.log(0.5)
    actions = theta_b * states + 0.6 * rng.standard_normal((n, horizon))
    index = th.repeat_interleave(th.arange(n), horizon)
    a, s = t(actions.reshape(-1, 1)), t(states.reshape(-1, 1))
    log_w = trajectory_sums(
        gaussian_log_prob(a, theta_t * s, t([log_s_t])) - gaussian_log_prob(a, theta_b * s, t([log_s_b])), index, n
    )
    log_d_steps = log_gaussian_renyi(theta_t * s, t([log_s_t]), theta_b * s, t([log_s_b]), 2.0)
    d2_hat = math.exp(float(log_empirical_renyi(log_d_steps, index, n)))
    squared = th.exp(2 * log_w)
    mc, se = float(squared.mean()), float(squared.std()) / math.sqrt(n)
    assert abs(d2_hat - mc) < 4 * se, (d2_hat, mc, se)
    assert d2_hat > 1.05  # the two policies differ: the test is not trivially 1 = 1


# -------------------------------------------------------------------------------------------------
# The surrogate on a batch
# -------------------------------------------------------------------------------------------------
OBS_DIM, ACT_DIM = 3, 2


def policy_for(kind: str, learn_std: bool):
    obs_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
    if kind == "linear":
        return LinearPolicy(obs_space, act_space, learn_std=learn_std, log_std_init=-0.4)
    return MlpPolicy(obs_space, act_space, net_arch=[5], learn_std=learn_std, log_std_init=-0.4)


def random_batch(policy, rng: np.random.Generator, n: int = 7) -> Batch:
    """Episodes of random states with actions drawn from ``policy`` (its current parameters), signed returns."""
    from torch.nn.utils import parameters_to_vector

    lengths = rng.integers(1, 6, size=n)
    obs = rng.normal(size=(int(lengths.sum()), OBS_DIM)).astype(np.float32)
    with th.no_grad():
        mean = policy.mean_actions(th.as_tensor(obs)).double().numpy()
    log_std = policy.log_std.detach().double().numpy()
    returns = rng.normal(1.0, 2.0, size=n)
    return Batch(
        observations=obs,
        actions=mean + np.exp(log_std) * rng.standard_normal(mean.shape),
        episode_index=np.repeat(np.arange(n), lengths),
        returns=returns,
        episode_rewards=returns,
        lengths=lengths,
        parameters=parameters_to_vector(policy.optimised_parameters()).detach().double().numpy(),
        log_std=log_std,
    )


def direct_bound(batch: Batch, mean_t: np.ndarray, log_std_t: np.ndarray, mean_b: np.ndarray, delta: float):
    """The max-d2 surrogate from scipy densities and the textbook Gaussian Rényi formula, no package code."""
    log_step_t = stats.norm.logpdf(batch.actions, mean_t, np.exp(log_std_t)).sum(axis=1)
    log_step_b = stats.norm.logpdf(batch.actions, mean_b, np.exp(batch.log_std)).sum(axis=1)
    w = np.exp(np.bincount(batch.episode_index, log_step_t - log_step_b))
    var_t, var_b = np.exp(2 * log_std_t), np.exp(2 * batch.log_std)
    var_2 = 2 * var_b - var_t  # Σ_α for α = 2
    renyi = ((mean_t - mean_b) ** 2 / var_2 - 0.5 * np.log(var_2 / (var_t ** (-1) * var_b**2))).sum(axis=1)
    d2 = np.mean(np.exp(np.bincount(batch.episode_index, renyi)))
    n = batch.n_episodes
    return np.mean(w * batch.returns) - np.abs(batch.returns).max() * math.sqrt((1 - delta) / delta * d2 / n), d2


@pytest.mark.parametrize("learn_std", [False, True])
def test_surrogate_matches_direct_computation(learn_std):
    rng = np.random.default_rng(3)
    policy = policy_for("linear", learn_std)
    batch = random_batch(policy, rng, n=9)
    surrogate = POISSurrogate(policy, batch, delta=0.3)
    candidate = t(batch.parameters) + 0.3 * t(rng.normal(size=batch.parameters.shape))
    terms, _ = surrogate.evaluate(candidate)
    weight = candidate[: OBS_DIM * ACT_DIM].numpy().reshape(ACT_DIM, OBS_DIM)
    log_std_t = candidate[OBS_DIM * ACT_DIM :].numpy() if learn_std else batch.log_std
    obs = batch.observations.astype(np.float64)
    mean_b = obs @ batch.parameters[: OBS_DIM * ACT_DIM].reshape(ACT_DIM, OBS_DIM).T
    expected, d2 = direct_bound(batch, obs @ weight.T, log_std_t, mean_b, delta=0.3)
    assert float(terms.bound) == pytest.approx(expected, rel=1e-10)
    assert math.exp(float(terms.log_d2)) == pytest.approx(d2, rel=1e-10)
    # at θ' = θ: the weights are 1, d̂_2 = 1 and the surrogate is mean R - max|R| sqrt((1-δ)/(δ n))
    at_start, _ = surrogate.evaluate(t(batch.parameters))
    n = batch.n_episodes
    penalty = np.abs(batch.returns).max() * math.sqrt(0.7 / 0.3 / n)
    assert float(at_start.bound) == pytest.approx(batch.returns.mean() - penalty)
    assert float(at_start.log_d2) == pytest.approx(0.0, abs=1e-12)


def test_bound_variants_and_shifted_returns():
    returns = t([1.0, -3.0, 2.0, 0.5])
    assert pois_return_scale(returns, "max-d2") == 3.0
    assert pois_return_scale(returns, "std-d2") == pytest.approx(float(np.std(returns.numpy())))
    assert pois_return_scale(returns, "J") == 0.0
    with pytest.raises(ValueError, match="bound"):
        pois_return_scale(returns, "student")
    index = th.arange(4)
    zero = th.zeros(4, dtype=th.float64)
    plain = pois_bound(zero, zero, returns, zero, index, 0.5, "J")
    assert float(plain.bound) == pytest.approx(0.125) and float(plain.penalty) == 0.0
    policy = policy_for("linear", False)
    batch = random_batch(policy, np.random.default_rng(4))
    shifted = POISSurrogate(policy, batch, delta=0.5, shift_return=True)
    assert float(shifted.returns.min()) == 0.0
    assert np.allclose(shifted.returns.numpy(), batch.returns - batch.returns.min())


@pytest.mark.parametrize("kind, learn_std", [("linear", False), ("linear", True), ("mlp", True)])
def test_surrogate_gradient_matches_finite_differences(kind, learn_std):
    rng = np.random.default_rng(5)
    policy = policy_for(kind, learn_std)
    batch = random_batch(policy, rng)
    surrogate = POISSurrogate(policy, batch, delta=0.6)
    point = t(batch.parameters) + 0.1 * t(rng.normal(size=batch.parameters.shape))
    _, grad = surrogate.evaluate(point, with_grad=True)
    assert grad is not None and grad.shape == point.shape
    h = 1e-6
    numeric = th.zeros_like(point)
    for i in range(len(point)):
        e = th.zeros_like(point)
        e[i] = h
        numeric[i] = (surrogate.evaluate(point + e)[0].bound - surrogate.evaluate(point - e)[0].bound) / (2 * h)
    assert th.allclose(grad, numeric, rtol=1e-5, atol=1e-7), (grad, numeric)
    assert float(grad.norm()) > 1e-3  # not a trivially flat point


# -------------------------------------------------------------------------------------------------
# The line searches
# -------------------------------------------------------------------------------------------------
def test_parabolic_search_finds_the_maximum_of_a_parabola():
    # improvement(ε) = ε - c ε², slope 1 at 0 as for the normalised step: the fitted parabola is exact
    for c in (0.3, 0.7, 2.0, 10.0):
        result = parabolic_line_search(lambda e, c=c: e - c * e * e)
        assert result.epsilon == pytest.approx(1 / (2 * c), rel=1e-9)
        assert result.improvement == pytest.approx(1 / (4 * c), rel=1e-9)
    # nearly linear: ε doubles
    assert parabolic_epsilon(0.9, 1.0) == 2.0
    assert parabolic_epsilon(0.5, 1.0) == 1.0
    wide = parabolic_line_search(lambda e: e - 0.001 * e * e)
    assert wide.epsilon >= 256 and wide.improvement > 0


def _surprising_functions(rng: np.random.Generator):
    yield lambda e: -e  # worse everywhere
    yield lambda e: math.nan if e > 0.9 else e  # NaN at once
    yield lambda e: -1.0 if e == 1.0 else math.nan  # worse, then NaN: the original ended on the worse point
    yield lambda e: -1.0 / (1.0 + e)  # increasing but negative for ever: the original ended on a negative one
    yield lambda e: math.inf if e > 3 else e - 0.01 * e * e
    yield lambda e: -math.inf
    for _ in range(200):
        a, b, c, noise = rng.normal(size=4)
        yield lambda e, a=a, b=b, c=c, noise=noise: a * e + b * e * e + c * math.sin(7 * e) + noise * math.cos(3 * e) - noise


@pytest.mark.parametrize("search", [parabolic_line_search, binary_line_search])
def test_line_search_never_accepts_a_worse_point(search):
    rng = np.random.default_rng(6)
    for function in _surprising_functions(rng):
        result = search(function)
        assert result.improvement >= 0.0
        if result.epsilon == 0.0:
            assert result.improvement == 0.0
        else:
            assert function(result.epsilon) == result.improvement
        assert 1 <= result.n_evaluations <= 30


@pytest.mark.parametrize("line_search_name", ["parabola", "binary"])
def test_offline_optimisation_never_ends_below_the_start(line_search_name):
    rng = np.random.default_rng(7)
    moved = 0
    for trial in range(8):
        policy = policy_for("linear", trial % 2 == 1)
        batch = random_batch(policy, rng, n=6)
        surrogate = POISSurrogate(policy, batch, delta=float(rng.uniform(0.05, 0.95)))
        start = t(batch.parameters)
        result = optimise_offline(surrogate, start, line_search_name=line_search_name)
        final, _ = surrogate.evaluate(result.parameters)
        assert float(final.bound) >= float(result.initial.bound)
        assert result.n_steps <= 10 and result.stop in ("max_offline_iterations", "bound_tolerance", "gradient_tolerance")
        moved += int(result.n_steps > 0)
    assert moved >= 6  # the surrogate does improve on most batches
