"""PO²PE's bound on a memory against an independent computation; its gradient against finite differences;
the step rules; the unconstrained improvement operator on the thesis's Ackley example (Figure 4.1)."""

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy import integrate, stats

from sb3_po2pe.common.importance_sampling import LOG_FLOAT32_MAX, improvement_operator
from sb3_po2pe.common.memory import Batch, BatchMemory
from sb3_po2pe.common.policies import LinearPolicy
from sb3_po2pe.po2pe.offline_optimisation import RenyiBoundObjective, optimise_offline

OBS_DIM, ACT_DIM = 2, 1


def make_policy(learn_std: bool) -> LinearPolicy:
    return LinearPolicy(
        spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
        spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32),
        learn_std=learn_std,
        log_std_init=-0.5,
    )


def make_batch(rng: np.random.Generator, weight: np.ndarray, log_std: float, n: int, learn_std: bool) -> Batch:
    lengths = rng.integers(2, 5, size=n)
    obs = rng.normal(size=(int(lengths.sum()), OBS_DIM)).astype(np.float32)
    mean = obs.astype(np.float64) @ weight.reshape(ACT_DIM, OBS_DIM).T
    actions = mean + math.exp(log_std) * rng.normal(size=mean.shape)
    params = np.concatenate([weight.ravel(), [log_std]]) if learn_std else weight.ravel()
    return Batch(
        observations=obs,
        actions=actions,
        episode_index=np.repeat(np.arange(n), lengths),
        returns=rng.uniform(0.5, 3.0, size=n),
        episode_rewards=np.zeros(n),
        lengths=lengths,
        parameters=params,
        log_std=np.full(ACT_DIM, log_std),
    )


def integrand(a, mp, sp, mk, sk, mn, sn, alpha):
    """p^(2α) / (q_k q_ν^(2(α-1))) at action a, from scipy's densities."""
    return math.exp(
        2 * alpha * stats.norm.logpdf(a, mp, sp)
        - stats.norm.logpdf(a, mk, sk)
        - 2 * (alpha - 1) * stats.norm.logpdf(a, mn, sn)
    )


def independent_bound(memory, target_w, target_ls, nu_w, nu_ls, delta, alpha=2.0):
    """The bound of Theorem 4.4.1 from densities and quadrature, with no code of the package."""
    obs = np.concatenate([b.observations for b in memory.batches]).astype(np.float64)
    act = np.concatenate([b.actions for b in memory.batches])[:, 0]
    offsets = np.cumsum([0] + [b.n_episodes for b in memory.batches])
    idx = np.concatenate([b.episode_index + o for b, o in zip(memory.batches, offsets, strict=False)])
    returns = np.concatenate([b.returns for b in memory.batches])
    n_traj = len(returns)

    def traj_density(w, ls):
        mean = obs @ w
        step = stats.norm.pdf(act, mean, math.exp(ls))
        return np.array([step[idx == j].prod() for j in range(n_traj)])

    p = traj_density(target_w, target_ls)
    q_nu = traj_density(nu_w, nu_ls)
    comps = [(b.parameters[:OBS_DIM], float(b.log_std[0])) for b in memory.batches]
    phi = np.mean([traj_density(w, ls) for w, ls in comps], axis=0)
    moment = np.mean(returns**alpha * p**alpha / (q_nu ** (alpha - 1) * phi))

    d_k = []
    for w, ls in comps:
        c = []
        for s in obs:
            mp, mk, mn = s @ target_w, s @ w, s @ nu_w
            sp, sk, sn = math.exp(target_ls), math.exp(ls), math.exp(nu_ls)
            c.append(integrate.quad(integrand, mp - 40, mp + 40, args=(mp, sp, mk, sk, mn, sn, alpha), points=[mp, mk, mn])[0])
        c = np.array(c)
        d_k.append(np.mean([c[idx == j].prod() for j in range(n_traj)]))
    d = len(d_k) / np.sum(1.0 / np.array(d_k))
    penalty = returns.max() ** alpha * math.sqrt((1 - delta) / delta * d / n_traj)
    return moment + penalty, d


@pytest.mark.parametrize("n_batches", [1, 2])
def test_bound_matches_independent_computation(n_batches):
    rng = np.random.default_rng(10)
    target_w = np.array([0.3, -0.2])
    memory = BatchMemory(capacity=n_batches)
    memory.add(make_batch(rng, target_w, -0.5, 4, learn_std=True))
    if n_batches == 2:
        memory.add(make_batch(rng, np.array([0.1, 0.1]), -0.4, 4, learn_std=True))
    policy = make_policy(learn_std=True)
    objective = RenyiBoundObjective(policy, memory, np.array([0.3, -0.2, -0.5]), np.array([-0.5]), alpha=2.0, delta=0.8)
    nu = np.array([0.35, -0.1, -0.45])
    terms, _ = objective.evaluate(th.as_tensor(nu))
    bound, d = independent_bound(memory, target_w, -0.5, nu[:2], nu[2], delta=0.8)
    assert float(th.exp(terms.log_bound)) == pytest.approx(bound, rel=1e-7)
    assert float(terms.log_divergence) == pytest.approx(math.log(d), rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("learn_std", [False, True])
@pytest.mark.parametrize("penalization", [False, True])
def test_gradient_matches_finite_differences(learn_std, penalization):
    rng = np.random.default_rng(11)
    memory = BatchMemory(capacity=2)
    memory.add(make_batch(rng, np.array([0.2, -0.3]), -0.5, 5, learn_std))
    memory.add(make_batch(rng, np.array([0.0, 0.1]), -0.5, 5, learn_std))
    target = np.array([0.1, -0.1, -0.5]) if learn_std else np.array([0.1, -0.1])
    objective = RenyiBoundObjective(
        make_policy(learn_std), memory, target, np.array([-0.5]), alpha=2.0, delta=0.9, penalization=penalization
    )
    nu = th.as_tensor(target + rng.normal(scale=0.05, size=target.shape))
    _, grad = objective.evaluate(nu, with_grad=True)
    assert grad is not None
    eps = 1e-6
    numeric = []
    for i in range(len(nu)):
        e = th.zeros_like(nu)
        e[i] = eps
        up, _ = objective.evaluate(nu + e)
        down, _ = objective.evaluate(nu - e)
        numeric.append((float(up.log_bound) - float(down.log_bound)) / (2 * eps))
    assert np.allclose(grad.numpy(), numeric, rtol=1e-5, atol=1e-8)
    assert np.abs(grad.numpy()).max() > 1e-3  # a real gradient, not a vanishing one


def test_step_rules():
    rng = np.random.default_rng(12)
    memory = BatchMemory(capacity=1)
    memory.add(make_batch(rng, np.zeros(2), -0.5, 20, learn_std=False))
    objective = RenyiBoundObjective(make_policy(False), memory, np.zeros(2), np.array([-0.5]), alpha=2.0, delta=0.9)
    start = th.zeros(2, dtype=th.float64)
    # the divergence rule: one step, halved until log D is below the threshold
    for threshold in (LOG_FLOAT32_MAX, 1.0, 0.05):
        result = optimise_offline(objective, start, step_size=4.0, step_rule="divergence", max_log_divergence=threshold)
        terms, _ = objective.evaluate(result.parameters)
        assert result.n_steps == 1
        assert float(terms.log_divergence) <= threshold
        # the step before the last halving would have crossed the threshold
        if result.n_halvings > 0:
            bigger = start + 2 * (result.parameters - start)
            assert float(objective.evaluate(bigger)[0].log_divergence) > threshold
    small = optimise_offline(objective, start, 4.0, "divergence", max_log_divergence=0.05)
    large = optimise_offline(objective, start, 4.0, "divergence", max_log_divergence=1.0)
    assert float((small.parameters - start).norm()) < float((large.parameters - start).norm())
    # the bound rule: every step lowers the bound
    result = optimise_offline(objective, start, step_size=1.0, step_rule="bound", max_offline_iterations=5)
    final, _ = objective.evaluate(result.parameters)
    assert result.n_steps >= 1
    assert float(final.log_bound) < float(result.initial.log_bound)


def ackley(x: np.ndarray) -> np.ndarray:
    # thesis §4.2: the printed "+ e" must read "− e" for the stated optimum f(0) = 15
    return -5 + 20 * np.exp(-0.1414 * np.abs(x)) + np.exp(0.5 * (np.cos(2 * np.pi * x) + 1)) - np.e


def test_improvement_operator_on_ackley():
    x = np.linspace(-5, 5, 20001)
    cell = x[1] - x[0]
    f = ackley(x)
    assert f.max() == pytest.approx(15.0, abs=1e-6) and f.min() > 0
    log_cell = th.full((len(x),), math.log(cell), dtype=th.float64)
    kl_first = {}
    for beta in (0.5, 1.0, 2.0, 4.0):
        log_q = th.full((len(x),), -math.log(10.0), dtype=th.float64)  # Uni([-5, 5])
        log_h = th.as_tensor(beta * np.log(f))
        means, kls = [], []
        for _ in range(60):
            new = improvement_operator(log_q, log_h, log_cell)
            q_new = th.exp(new)
            kls.append(float((q_new * (new - log_q) * cell).sum()))
            log_q = new
            means.append(float((q_new * th.as_tensor(f) * cell).sum()))
        assert float((th.exp(log_q) * cell).sum()) == pytest.approx(1.0, abs=1e-9)
        assert np.all(np.diff(means) >= -1e-9)  # Proposition 4.2.1: a performance improvement every time
        assert means[-1] > 14.5  # Theorem 4.2.2: towards the maximum 15
        assert means[-1] <= 15.0 + 1e-9
        kl_first[beta] = kls[0]
    # Figure 4.1: a larger power takes larger steps (a wider implicit trust region)
    assert kl_first[0.5] < kl_first[1.0] < kl_first[2.0] < kl_first[4.0]
    # Theorem 4.2.3, α = 1: KL(I[P] || P) = E_P[h log h] / E_P[h] − log E_P[h]. The thesis prints
    # Cov_P[h, log h] / E_P[h], which has E_P[log h] in place of log E_P[h]: by Jensen an upper bound.
    p = np.full(len(x), 0.1)
    h = f**2.0
    e_h = np.sum(p * h * cell)
    exact = np.sum(p * h * np.log(h) * cell) / e_h - math.log(e_h)
    printed = (np.sum(p * h * np.log(h) * cell) - e_h * np.sum(p * np.log(h) * cell)) / e_h
    assert kl_first[2.0] == pytest.approx(exact, rel=1e-6)
    assert kl_first[2.0] < printed
    # Theorem 4.2.3, α = 2: D_2(I[P] || P) = log(E_P[h²] / E_P[h]²)
    q1 = p * h / e_h
    d2 = math.log(np.sum(q1**2 / p * cell))
    assert d2 == pytest.approx(math.log(np.sum(p * h**2 * cell) / e_h**2), rel=1e-9)


def make_policy_2d(learn_std: bool) -> LinearPolicy:
    return LinearPolicy(
        spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
        spaces.Box(-1.0, 1.0, (2,), np.float32),
        learn_std=learn_std,
        log_std_init=-0.5,
    )


def make_batch_2d(rng: np.random.Generator, weight: np.ndarray, log_std: np.ndarray, n: int) -> Batch:
    lengths = rng.integers(2, 5, size=n)
    obs = rng.normal(size=(int(lengths.sum()), OBS_DIM)).astype(np.float32)
    actions = obs.astype(np.float64) @ weight.reshape(2, OBS_DIM).T + np.exp(log_std) * rng.normal(size=(len(obs), 2))
    return Batch(
        obs, actions, np.repeat(np.arange(n), lengths), rng.uniform(0.5, 3.0, size=n), np.zeros(n), lengths,
        np.concatenate([weight, log_std]), log_std,
    )  # fmt: skip


def test_a_component_diverging_in_one_dimension_drops_out_of_the_harmonic_mean():
    # learnable std, two components: the older one is narrow in one action dimension, so its integral diverges
    rng = np.random.default_rng(13)
    w = rng.normal(scale=0.1, size=2 * OBS_DIM)
    target_ls = np.array([-0.5, -0.5])
    memory = BatchMemory(capacity=2)
    memory.add(make_batch_2d(rng, w, np.array([-0.5, -2.0]), 5))
    memory.add(make_batch_2d(rng, w, target_ls, 5))
    objective = RenyiBoundObjective(make_policy_2d(True), memory, np.concatenate([w, target_ls]), target_ls, 2.0, 0.9)
    start = th.as_tensor(np.concatenate([w, target_ls]))
    terms, grad = objective.evaluate(start, with_grad=True)
    # D = 2 / (1/inf + 1/D_2) = 2 D_2 and D_2 = 1 at ν = target = q_2
    assert float(terms.log_divergence) == pytest.approx(math.log(2.0))
    assert grad is not None and bool(th.isfinite(grad).all())
    assert optimise_offline(objective, start, 1.0).n_steps == 1


def test_learnable_std_steps_keep_the_next_inner_iteration_finite():
    rng = np.random.default_rng(14)
    w = rng.normal(scale=0.1, size=2 * OBS_DIM)
    ls = np.array([-0.5, -0.5])
    memory = BatchMemory(capacity=1)
    memory.add(make_batch_2d(rng, w, ls, 8))
    objective = RenyiBoundObjective(make_policy_2d(True), memory, np.concatenate([w, ls]), ls, 2.0, 0.9)
    # with q_k = q_ν the closed form needs 2α/σp² − (2α−1)/σν² > 0, i.e. σν² > 3/4 σp² for α = 2
    assert not objective.admissible(th.as_tensor(np.concatenate([w, ls + 0.5 * math.log(0.7)])))
    assert objective.admissible(th.as_tensor(np.concatenate([w, ls + 0.5 * math.log(0.8)])))
    for step_size in (0.5, 2.0, 8.0):
        result = optimise_offline(objective, th.as_tensor(np.concatenate([w, ls])), step_size)
        assert objective.admissible(result.parameters)
        # the accepted ν as the memory's only component, against the same target: still a finite bound
        nxt = BatchMemory(capacity=1)
        nu = result.parameters.numpy()
        nxt.add(make_batch_2d(rng, nu[:-2], nu[-2:], 8))
        follow = RenyiBoundObjective(make_policy_2d(True), nxt, np.concatenate([w, ls]), ls, 2.0, 0.9)
        assert bool(th.isfinite(follow.evaluate(result.parameters)[0].log_bound))
