"""The shared importance-sampling math against independent truths: quadrature, direct sums, Monte Carlo."""

import math

import numpy as np
import pytest
import torch as th
from scipy import integrate, stats

from sb3_po2pe.common.importance_sampling import (
    confidence_constant,
    effective_sample_size,
    gaussian_kl,
    gaussian_log_prob,
    log_balance_heuristic_weights,
    log_divergence,
    log_gaussian_penalty_integral,
    log_harmonic_mean,
    log_mixture_density,
    log_moment_estimate,
    log_moment_weights,
    renyi_bound,
    trajectory_sums,
)


def t(x) -> th.Tensor:
    return th.as_tensor(np.asarray(x, dtype=np.float64))


def quad_penalty_integral(mu_p, s_p, mu_k, s_k, mu_nu, s_nu, alpha):
    """∫ p^(2α) / (q_k q_ν^(2(α-1))) by adaptive quadrature, in log space inside the integrand."""

    def integrand(x):
        log_f = (
            2 * alpha * stats.norm.logpdf(x, mu_p, s_p)
            - stats.norm.logpdf(x, mu_k, s_k)
            - 2 * (alpha - 1) * stats.norm.logpdf(x, mu_nu, s_nu)
        )
        return math.exp(log_f)

    centre = mu_p
    value, _ = integrate.quad(integrand, centre - 60, centre + 60, points=[mu_k, mu_nu, mu_p], limit=400)
    return value


@pytest.mark.parametrize("alpha", [2.0, 1.5, 3.0])
def test_gaussian_closed_form_matches_quadrature_per_dimension(alpha):
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 12:
        mu = rng.normal(0.0, 1.0, size=3)
        s_p = rng.uniform(0.3, 1.0)
        # keep M = 2α/σp² − 1/σk² − 2(α−1)/σν² > 0: behavioural stds at least as wide as the target
        s_k, s_nu = s_p * rng.uniform(1.0, 1.6, size=2)
        m = 2 * alpha / s_p**2 - 1 / s_k**2 - 2 * (alpha - 1) / s_nu**2
        assert m > 0
        closed = log_gaussian_penalty_integral(
            t([mu[0]]), t([math.log(s_p)]), t([mu[1]]), t([math.log(s_k)]), t([mu[2]]), t([math.log(s_nu)]), alpha
        )
        numeric = quad_penalty_integral(mu[0], s_p, mu[1], s_k, mu[2], s_nu, alpha)
        assert float(closed) == pytest.approx(math.log(numeric), rel=1e-6, abs=1e-6)
        checked += 1


def test_equal_stds_reduce_to_the_notes_formula():
    # q_k = p, one shared σ: c(s) = exp(3 (μ_p − μ_ν)² / σ²) (design notes, α = 2)
    sigma, mu_p, mu_nu = 0.37, 0.4, -0.25
    log_s = t([math.log(sigma)])
    closed = log_gaussian_penalty_integral(t([mu_p]), log_s, t([mu_p]), log_s, t([mu_nu]), log_s, 2.0)
    assert float(closed) == pytest.approx(3 * (mu_p - mu_nu) ** 2 / sigma**2, rel=1e-12)


def test_penalty_integral_is_smallest_behind_the_target():
    # With one shared σ and q_k ≠ p (inner iteration j ≥ 2 with C = 1: q_k is the ν_j that collected the batch), the
    # per-state integral c(μ_ν) = ∫ p^4 / (q_k q_ν²) is exp((Δ_k² + 2 Δ_k Δ_ν + 3 Δ_ν²) / σ²) with Δ = μ − μ_p: its
    # minimiser over μ_ν lies on the far side of the target, Δ_ν = −Δ_k / 3 (docs/chapter5.md, claim 7). Checked by
    # quadrature on a grid of μ_ν, independently of the closed form.
    sigma, mu_p, mu_k = 0.37, 0.2, 0.7
    grid = np.linspace(mu_p - 0.6, mu_p + 0.6, 241)
    numeric = np.array([math.log(quad_penalty_integral(mu_p, sigma, mu_k, sigma, m, sigma, 2.0)) for m in grid])
    best = grid[int(np.argmin(numeric))]
    assert best == pytest.approx(mu_p - (mu_k - mu_p) / 3, abs=grid[1] - grid[0])
    assert numeric.min() == pytest.approx(2 * (mu_k - mu_p) ** 2 / (3 * sigma**2), rel=1e-4)
    log_s = t([math.log(sigma)])
    closed = log_gaussian_penalty_integral(t([mu_p]), log_s, t([mu_k]), log_s, t([best]), log_s, 2.0)
    assert float(closed) == pytest.approx(numeric.min(), rel=1e-6)
    # at the target itself the integral is larger than at the minimiser: a step that minimises the confidence term
    # from ν_j = q_k passes the target
    at_target = math.log(quad_penalty_integral(mu_p, sigma, mu_k, sigma, mu_p, sigma, 2.0))
    assert at_target > numeric.min() + 0.1


def test_product_over_dimensions():
    rng = np.random.default_rng(1)
    a = 4
    mu_p, mu_k, mu_nu = rng.normal(size=(3, a))
    log_s_p = np.log(rng.uniform(0.4, 0.8, size=a))
    log_s_k = log_s_p + np.log(rng.uniform(1.0, 1.4, size=a))
    log_s_nu = log_s_p + np.log(rng.uniform(1.0, 1.4, size=a))
    joint = log_gaussian_penalty_integral(t(mu_p), t(log_s_p), t(mu_k), t(log_s_k), t(mu_nu), t(log_s_nu), 2.0)
    per_dim = sum(
        math.log(
            quad_penalty_integral(
                mu_p[d], math.exp(log_s_p[d]), mu_k[d], math.exp(log_s_k[d]), mu_nu[d], math.exp(log_s_nu[d]), 2.0
            )
        )
        for d in range(a)
    )
    assert float(joint) == pytest.approx(per_dim, rel=1e-6)


def test_divergent_integral_is_infinite():
    # σ_k much narrower than σ_p: M = 4/1 − 1/0.3² − 2/1 < 0, the integrand grows in the tails
    closed = log_gaussian_penalty_integral(t([0.0]), t([0.0]), t([0.5]), t([math.log(0.3)]), t([0.2]), t([0.0]), 2.0)
    assert math.isinf(float(closed)) and float(closed) > 0

    def truncated(limit):
        f = lambda x: math.exp(  # noqa: E731
            4 * stats.norm.logpdf(x, 0, 1) - stats.norm.logpdf(x, 0.5, 0.3) - 2 * stats.norm.logpdf(x, 0.2, 1)
        )
        return integrate.quad(f, -limit, limit, limit=400)[0]

    # the numerical integral keeps growing without bound as the range widens
    assert truncated(6.0) > 1e6 * truncated(3.0)
    # the log-integral is +inf for every state of a batch where one dimension diverges
    many = log_gaussian_penalty_integral(
        t(np.zeros((5, 2))), t([0.0, 0.0]), t(np.zeros((5, 2))), t([0.0, math.log(0.3)]), t(np.zeros((5, 2))), t([0.0, 0.0])
    )
    assert th.isinf(many).all()


def test_gaussian_log_prob_and_kl_match_scipy():
    rng = np.random.default_rng(2)
    a, mean, log_std = rng.normal(size=(3, 7, 3))
    expected = stats.norm.logpdf(a, mean, np.exp(log_std)).sum(axis=-1)
    assert np.allclose(gaussian_log_prob(t(a), t(mean), t(log_std)).numpy(), expected)
    mean_q, log_std_q = rng.normal(size=(2, 7, 3))
    # KL by quadrature on one dimension
    kl = gaussian_kl(t(mean[:1, :1]), t(log_std[:1, :1]), t(mean_q[:1, :1]), t(log_std_q[:1, :1]))
    p = stats.norm(mean[0, 0], np.exp(log_std[0, 0]))
    q = stats.norm(mean_q[0, 0], np.exp(log_std_q[0, 0]))
    numeric = integrate.quad(lambda x: p.pdf(x) * (p.logpdf(x) - q.logpdf(x)), -40, 40, limit=200)[0]
    assert float(kl[0]) == pytest.approx(numeric, rel=1e-6)


def test_balance_heuristic_and_moment_estimate_against_direct_sums():
    rng = np.random.default_rng(3)
    n, k = 30, 3
    x = rng.normal(size=n)
    mus = rng.normal(scale=0.5, size=k)
    mu_p, mu_nu, sigma = 0.2, -0.1, 0.9
    h = rng.uniform(0.0, 5.0, size=n)
    alpha = 2.0
    q = np.stack([stats.norm.pdf(x, m, sigma) for m in mus])
    p = stats.norm.pdf(x, mu_p, sigma)
    q_nu = stats.norm.pdf(x, mu_nu, sigma)
    phi = q.mean(axis=0)
    # direct computation with densities, no logs
    w_direct = p / phi
    d_direct = np.mean(h**alpha * p**alpha / (q_nu ** (alpha - 1) * phi))

    log_q = t(np.log(q))
    assert np.allclose(log_mixture_density(log_q).numpy(), np.log(phi))
    assert np.allclose(np.exp(log_balance_heuristic_weights(t(np.log(p)), log_q).numpy()), w_direct)
    log_w = log_moment_weights(t(np.log(p)), t(np.log(q_nu)), log_mixture_density(log_q), alpha)
    assert float(th.exp(log_moment_estimate(t(np.log(h)), log_w, alpha))) == pytest.approx(d_direct, rel=1e-10)
    # a zero h (log h = -inf) contributes nothing
    h0 = h.copy()
    h0[:5] = 0.0
    with np.errstate(divide="ignore"):
        log_h0 = t(np.log(h0))
    expected = np.mean(h0**alpha * p**alpha / (q_nu ** (alpha - 1) * phi))
    assert float(th.exp(log_moment_estimate(log_h0, log_w, alpha))) == pytest.approx(expected, rel=1e-10)
    # ESS of equal weights is the sample size, of one dominant weight about 1
    assert float(effective_sample_size(t(np.zeros(10)))) == pytest.approx(10.0)
    assert float(effective_sample_size(t([0.0, -50.0, -50.0]))) == pytest.approx(1.0, abs=1e-9)


def test_mixture_importance_sampling_estimates_a_known_gaussian_expectation():
    # E_p[x²] = μ² + σ² estimated from samples of three other Gaussians with the balance heuristic
    rng = np.random.default_rng(4)
    mu_p, s_p = 0.5, 1.0
    comps = [(-0.5, 1.3), (0.8, 1.1), (0.0, 1.5)]
    n_each = 4000
    x = np.concatenate([rng.normal(m, s, size=n_each) for m, s in comps])
    log_q = t(np.stack([stats.norm.logpdf(x, m, s) for m, s in comps]))
    log_w = log_balance_heuristic_weights(t(stats.norm.logpdf(x, mu_p, s_p)), log_q)
    values = np.exp(log_w.numpy()) * x**2
    estimate = values.mean()
    stderr = values.std() / math.sqrt(len(values))
    truth = mu_p**2 + s_p**2
    assert abs(estimate - truth) < 4 * stderr
    assert stderr < 0.05  # the tolerance is tight enough to catch a wrong weight


def test_moment_estimate_is_unbiased_for_the_exponentiated_renyi_divergence():
    # h = 1, α = 2: E_{q_ν}[(p/q_ν)²] = ∫ p²/q_ν, known in closed form for Gaussians; samples from Φ = q_1
    rng = np.random.default_rng(5)
    mu_p, s_p, mu_nu, s_nu, mu_1, s_1 = 0.0, 1.0, 0.3, 1.2, -0.2, 1.3
    n = 20000
    x = rng.normal(mu_1, s_1, size=n)
    log_w = log_moment_weights(
        t(stats.norm.logpdf(x, mu_p, s_p)),
        t(stats.norm.logpdf(x, mu_nu, s_nu)),
        log_mixture_density(t(stats.norm.logpdf(x, mu_1, s_1))[None]),
        2.0,
    )
    terms = np.exp(log_w.numpy())
    estimate = float(th.exp(log_moment_estimate(th.zeros(n, dtype=th.float64), log_w, 2.0)))
    truth = integrate.quad(lambda v: stats.norm.pdf(v, mu_p, s_p) ** 2 / stats.norm.pdf(v, mu_nu, s_nu), -30, 30)[0]
    stderr = terms.std() / math.sqrt(n)
    assert abs(estimate - truth) < 4 * stderr
    assert abs(truth - 1.0) > 10 * stderr  # the estimate tells the divergence apart from 1


def test_divergence_harmonic_mean_and_penalty():
    rng = np.random.default_rng(6)
    log_c = t(rng.normal(size=(2, 9)))
    index = th.as_tensor([0, 0, 0, 1, 1, 2, 2, 2, 2])
    log_d = log_divergence(log_c, index, 3)
    c = np.exp(log_c.numpy())
    products = np.stack([[c[k, index.numpy() == j].prod() for j in range(3)] for k in range(2)])
    d_k = products.mean(axis=1)
    assert float(th.exp(log_d)) == pytest.approx(2.0 / (1 / d_k[0] + 1 / d_k[1]), rel=1e-10)
    assert float(th.exp(log_harmonic_mean(t(np.log([2.0, 6.0]))))) == pytest.approx(3.0)
    assert np.allclose(trajectory_sums(t([1.0, 2.0, 3.0]), th.as_tensor([1, 1, 0]), 2).numpy(), [3.0, 3.0])

    # L = d̂ + m̄^α sqrt(c_δ D / N), with both confidence forms
    n = 3
    log_h = t(np.log([1.0, 2.0, 4.0]))
    zeros = th.zeros(n, dtype=th.float64)
    for form, const in (("cantelli", (1 - 0.8) / 0.8), ("bernstein", 2 * math.log(1 / 0.8))):
        terms = renyi_bound(log_h, zeros, zeros, zeros, log_c, index, 2.0, 0.8, True, form)
        moment = np.mean(np.array([1.0, 2.0, 4.0]) ** 2)
        penalty = 4.0**2 * math.sqrt(const * float(th.exp(log_d)) / n)
        assert float(th.exp(terms.log_bound)) == pytest.approx(moment + penalty, rel=1e-10)
        assert confidence_constant(0.8, form) == pytest.approx(const)
    unpenalised = renyi_bound(log_h, zeros, zeros, zeros, log_c, index, 2.0, 0.8, False)
    assert float(th.exp(unpenalised.log_bound)) == pytest.approx(moment, rel=1e-12)
    with pytest.raises(ValueError, match="delta"):
        confidence_constant(1.0)
    with pytest.raises(ValueError, match="confidence"):
        confidence_constant(0.5, "hoeffding")
