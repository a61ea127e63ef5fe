"""
The control variate of the search gradient (``control_variate=True``, beyond the thesis): its coefficients against
autograd's ∂ log L / ∂ log q_ν and the least-squares b; at the target with one batch, the direction is REINFORCE's with a
mean baseline, computed here independently by autograd of each trajectory's log-density; over many batches its mean is
the plain gradient's (a Monte Carlo average), with less spread around it; and with a mixture of batches (ν away from Φ)
the ρ-weighted score it subtracts, for a fixed b, averages to zero.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_po2pe import PO2PE
from sb3_po2pe.common.importance_sampling import gaussian_log_prob, moment_control_variate, renyi_bound_from_products
from sb3_po2pe.common.memory import Batch, BatchMemory
from sb3_po2pe.common.policies import LinearPolicy
from sb3_po2pe.po2pe import offline_optimisation
from sb3_po2pe.po2pe.offline_optimisation import LinearRenyiBoundObjective, RenyiBoundObjective

OBS_DIM, ACT_DIM, LOG_STD = 3, 2, -0.5
TRUE_WEIGHTS = np.array([[0.4, -0.3, 0.2], [0.1, 0.5, -0.2]])  # the actions that earn the most


def make_policy() -> LinearPolicy:
    obs_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    return LinearPolicy(obs_space, spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32), log_std_init=LOG_STD)


def sample_batch(rng: np.random.Generator, weights: np.ndarray, n: int, length: int = 4) -> Batch:
    """n episodes of ``length`` steps of the linear Gaussian policy ``weights``; return exp(-Σ_t |a_t - W* s_t|² / 4)."""
    obs = rng.normal(size=(n * length, OBS_DIM)).astype(np.float32)
    mean = obs.astype(np.float64) @ weights.T
    actions = mean + np.exp(LOG_STD) * rng.normal(size=mean.shape)
    index = np.repeat(np.arange(n), length)
    cost = np.bincount(index, weights=((actions - obs.astype(np.float64) @ TRUE_WEIGHTS.T) ** 2).sum(axis=1))
    returns = np.exp(-cost / 4.0)
    return Batch(
        observations=obs,
        actions=actions,
        episode_index=index,
        returns=returns,
        episode_rewards=returns,
        lengths=np.full(n, length),
        parameters=weights.reshape(-1).copy(),
        log_std=np.full(ACT_DIM, LOG_STD),
    )


def gradients(memory: BatchMemory, target: np.ndarray, at: np.ndarray, objective_class=LinearRenyiBoundObjective):
    """The search gradient at ν = ``at`` without and with the control variate."""
    out = []
    for control_variate in (False, True):
        objective = objective_class(
            make_policy(),
            memory,
            target.reshape(-1),
            np.full(ACT_DIM, LOG_STD),
            alpha=2.0,
            delta=0.9,
            control_variate=control_variate,
        )
        out.append(objective.evaluate(th.as_tensor(at.reshape(-1), dtype=th.float64), with_grad=True)[1].numpy())
    return out


def trajectory_scores(batch: Batch, weights: np.ndarray) -> np.ndarray:
    """∇_W log q_W(τ_i) for every episode, by autograd of the Gaussian log-density, shape (n, A·S)."""
    w = th.tensor(weights, dtype=th.float64, requires_grad=True)
    obs = th.as_tensor(batch.observations, dtype=th.float64)
    log_prob = gaussian_log_prob(th.as_tensor(batch.actions), obs @ w.T, th.full((ACT_DIM,), LOG_STD, dtype=th.float64))
    scores = []
    for i in range(batch.n_episodes):
        (grad,) = th.autograd.grad(log_prob[th.as_tensor(batch.episode_index == i)].sum(), w, retain_graph=True)
        scores.append(grad.reshape(-1).numpy())
    return np.array(scores)


@pytest.mark.parametrize("penalization", [True, False])
def test_coefficients_are_the_least_squares_fit_of_the_bound_s_derivatives(penalization):
    """κ = ρ Σ g ρ / Σ ρ², with g = ∂ log L / ∂ log q_ν by autograd (three components, some h = 0, ρ far from 1)."""
    gen = th.Generator().manual_seed(3)
    n, k, alpha = 15, 3, 2.0
    log_h = th.randn(n, generator=gen, dtype=th.float64)
    log_h[[2, 7]] = -float("inf")
    log_p, log_phi = th.randn(n, generator=gen, dtype=th.float64), th.randn(n, generator=gen, dtype=th.float64)
    log_q_nu = (3.0 * th.randn(n, generator=gen, dtype=th.float64)).requires_grad_()
    log_c = th.randn(k, n, generator=gen, dtype=th.float64)
    terms = renyi_bound_from_products(log_h, log_p, log_phi, log_q_nu, log_c, alpha, 0.9, penalization)
    (g,) = th.autograd.grad(terms.log_bound, log_q_nu)
    rho = th.exp(log_q_nu.detach() - log_phi)
    expected = rho * (g * rho).sum() / (rho * rho).sum()
    got = moment_control_variate(terms, log_h, log_q_nu.detach(), log_phi, alpha)
    assert th.allclose(got, expected, rtol=1e-12, atol=0.0)
    assert float(rho.max() / rho.min()) > 100.0  # ρ is not constant here: b's fit is exercised


@pytest.mark.parametrize("objective_class", [LinearRenyiBoundObjective, RenyiBoundObjective])
def test_at_the_target_the_control_variate_is_a_mean_baseline(objective_class):
    rng = np.random.default_rng(0)
    weights = rng.normal(scale=0.3, size=(ACT_DIM, OBS_DIM))
    batch = sample_batch(rng, weights, n=12)
    memory = BatchMemory(1)
    memory.add(batch)
    plain, controlled = gradients(memory, weights, weights, objective_class)
    scores = trajectory_scores(batch, weights)
    s = batch.returns**2 / (batch.returns**2).sum()  # h^α w / Σ h^α w with w = 1 at ν = p = Φ
    # the bound's gradient descends towards the return-weighted score: -∇ log L ∝ Σ_i s_i ∇ log q(τ_i) ...
    expected_plain = -(s[:, None] * scores).sum(axis=0)
    # ... and with the control variate, the same weights minus their mean
    expected_controlled = -((s - s.mean())[:, None] * scores).sum(axis=0)
    for got, expected in ((plain, expected_plain), (controlled, expected_controlled)):
        cosine = got @ expected / (np.linalg.norm(got) * np.linalg.norm(expected))
        assert cosine == pytest.approx(1.0, abs=1e-10)
    # both have the same scale factor (α - 1) d̂ / L
    assert np.linalg.norm(plain) / np.linalg.norm(expected_plain) == pytest.approx(
        np.linalg.norm(controlled) / np.linalg.norm(expected_controlled), rel=1e-10
    )
    assert abs(plain @ controlled) / (np.linalg.norm(plain) * np.linalg.norm(controlled)) < 0.999  # it does change


def test_the_control_variate_keeps_the_mean_gradient_and_narrows_its_spread():
    rng = np.random.default_rng(1)
    weights = np.zeros((ACT_DIM, OBS_DIM))
    plain, controlled = [], []
    for _ in range(3000):
        memory = BatchMemory(1)
        memory.add(sample_batch(rng, weights, n=30))
        g, c = gradients(memory, weights, weights)
        plain.append(g)
        controlled.append(c)
    plain, controlled = np.array(plain), np.array(controlled)
    mean_plain, mean_controlled = plain.mean(axis=0), controlled.mean(axis=0)
    # the same expected gradient: within 4 standard errors of the difference (the estimated b adds an O(1/n) bias)
    difference = controlled - plain
    standard_error = difference.std(axis=0, ddof=1) / np.sqrt(len(difference))
    assert np.all(np.abs(mean_controlled - mean_plain) < 4 * standard_error + 0.05 * np.linalg.norm(mean_plain))
    # and closer to it batch by batch
    assert ((controlled - mean_controlled) ** 2).sum(axis=1).mean() < 0.8 * ((plain - mean_plain) ** 2).sum(
        axis=1
    ).mean()  # 0.66x
    truth = mean_plain / np.linalg.norm(mean_plain)
    cos_plain = (plain @ truth / np.linalg.norm(plain, axis=1)).mean()
    cos_controlled = (controlled @ truth / np.linalg.norm(controlled, axis=1)).mean()
    assert cos_controlled > cos_plain + 0.03  # measured: 0.82 against 0.75


def test_with_a_mixture_the_subtracted_score_averages_to_zero(monkeypatch):
    """
    Two batches, ν away from both: with b fixed at 1 (κ = ρ), the subtracted ``Σ_j ρ_j ∇ log q_ν(x_j)`` averages to 0
    (Monte Carlo, 4 standard errors): the identity the control variate rests on, for the memory's sampling (n
    trajectories from each policy, Φ their mixture).
    """
    monkeypatch.setattr(
        offline_optimisation, "moment_control_variate", lambda terms, log_h, log_q, log_phi, alpha: th.exp(log_q - log_phi)
    )
    rng = np.random.default_rng(2)
    old, new = np.zeros((ACT_DIM, OBS_DIM)), np.full((ACT_DIM, OBS_DIM), 0.1)
    nu = new + 0.1 * TRUE_WEIGHTS
    sums, norms = [], []
    for _ in range(2000):
        memory = BatchMemory(2)
        for weights in (old, new):
            memory.add(sample_batch(rng, weights, n=5))
        plain, controlled = gradients(memory, new, nu)
        sums.append(plain - controlled)  # = the ∇ of Σ_j ρ_j log q_ν(x_j)
        norms.append(np.linalg.norm(plain))
    sums = np.array(sums)
    assert np.linalg.norm(sums, axis=1).mean() > 0.01 * np.mean(norms)  # the control variate is not nothing ...
    standard_error = sums.std(axis=0, ddof=1) / np.sqrt(len(sums))
    assert np.all(np.abs(sums.mean(axis=0)) < 4 * standard_error)  # ... and its mean is zero


def test_po2pe_refuses_a_control_variate_it_cannot_use():
    with pytest.raises(ValueError, match="control_variate"):
        PO2PE("LinearPolicy", "RllabCartPole-v0", control_variate="yes")
    with pytest.raises(ValueError, match="control_variate"):
        PO2PE("LinearPolicy", "RllabCartPole-v0", control_variate=1)
    for step_rule in ("bound", "trust_region"):
        with pytest.raises(ValueError, match=r"control_variate.*step_rule='divergence'"):
            PO2PE("LinearPolicy", "RllabCartPole-v0", step_rule=step_rule, control_variate=True)


def test_po2pe_learns_with_the_control_variate_and_keeps_it_when_saved(tmp_path):
    """
    Cartpole, n = 5, 60 batches: above 500 (measured here: 3406 with the control variate, 994 without; with its sign
    flipped it stays near 100).
    """
    model = PO2PE("LinearPolicy", gym.make("RllabCartPole-v0"), n_episodes=5, control_variate=True, seed=0)
    model.learn(5 * 60 * 200)
    returns = [info["r"] for info in model.ep_info_buffer]
    assert np.mean(returns[-20:]) > 500
    model.save(tmp_path / "model")
    assert PO2PE.load(tmp_path / "model").control_variate is True
