"""
The per-time-step control variate of PDIS-PO²PE's search gradient (``estimator="pdis", control_variate=True``, beyond
the thesis; P.10 of docs/pdis.md): its coefficients against a brute-force leave-one-out fit; at the target with one
batch, the direction is G(PO)MDP on the squared reward-to-go with a per-time-step baseline, computed here independently
per step; over many batches its mean is the plain gradient's (a Monte Carlo average, no slack for bias: the fit leaves
each trajectory out), with less spread; with a mixture of batches (ν away from Φ) the prefix ratios it fits on against
scipy's densities, and the ρ-weighted score it subtracts, for a fixed b, averages to zero; and PO2PE uses it at every
update and learns with it (the learning check fails with the direction's sign flipped).
"""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy import stats

from sb3_po2pe import PO2PE
from sb3_po2pe.common.importance_sampling import per_decision_control_variate
from sb3_po2pe.common.memory import Batch, BatchMemory
from sb3_po2pe.common.policies import LinearPolicy
from sb3_po2pe.po2pe import per_decision_objective
from sb3_po2pe.po2pe.per_decision_objective import PerDecisionBoundObjective

OBS_DIM, LOG_STD = 2, -0.5
SIGMA = math.exp(LOG_STD)
BEST = np.array([0.5, -0.4])  # the actions that earn the most


def make_policy() -> LinearPolicy:
    return LinearPolicy(
        spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32), spaces.Box(-1.0, 1.0, (1,), np.float32), log_std_init=LOG_STD
    )


def sample_batch(rng: np.random.Generator, weight: np.ndarray, n: int, max_length: int = 6) -> Batch:
    """n episodes of 1..max_length steps; reward r_t = exp(-(a_t - BEST·s_t)²), which depends on the action."""
    lengths = rng.integers(1, max_length + 1, size=n)
    obs = rng.normal(size=(int(lengths.sum()), OBS_DIM)).astype(np.float32)
    actions = obs.astype(np.float64) @ weight[:, None] + SIGMA * rng.normal(size=(len(obs), 1))
    rewards = np.exp(-((actions[:, 0] - obs.astype(np.float64) @ BEST) ** 2))
    index = np.repeat(np.arange(n), lengths)
    returns = np.bincount(index, weights=rewards, minlength=n)
    return Batch(obs, actions, index, returns, returns, lengths, weight.copy(), np.full(1, LOG_STD), rewards=rewards)


def log_prefix(weight: np.ndarray, obs: np.ndarray, actions: np.ndarray, index: np.ndarray) -> np.ndarray:
    """log of the linear-Gaussian policy's prefix densities at every step, up to a constant that cancels in ρ."""
    per_step = -0.5 * ((actions - obs @ weight) / SIGMA) ** 2
    out = np.empty(len(actions))
    for trajectory in np.unique(index):
        steps = np.flatnonzero(index == trajectory)
        out[steps] = np.cumsum(per_step[steps])
    return out


def standard_errors_apart(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per coordinate, how many standard errors of the difference separate the means of two Monte Carlo samples."""
    error = np.sqrt(a.var(axis=0, ddof=1) / len(a) + b.var(axis=0, ddof=1) / len(b))
    return np.abs(a.mean(axis=0) - b.mean(axis=0)) / error


def memory_of(*batches: Batch) -> BatchMemory:
    memory = BatchMemory(capacity=len(batches))
    for batch in batches:
        memory.add(batch)
    return memory


def gradients(
    memory: BatchMemory, target: np.ndarray, at: np.ndarray, penalization: bool = False, of_the_bound: bool = False
) -> list[np.ndarray]:
    """
    The search gradient at ν = ``at`` without and with the control variate: of ``log L`` as the search uses it, or,
    with ``of_the_bound``, times L (of L itself: the common factor 1/L depends on every trajectory, so only the
    gradient of L has the plain gradient's mean; the search normalises the direction, so the factor does not matter).
    """
    out = []
    for control_variate in (False, True):
        objective = PerDecisionBoundObjective(
            make_policy(), memory, target, np.array([LOG_STD]), delta=0.9, penalization=penalization,
            control_variate=control_variate,
        )  # fmt: skip
        terms, grad = objective.evaluate(th.as_tensor(at), with_grad=True)
        out.append(grad.numpy() * (float(th.exp(terms.log_bound)) if of_the_bound else 1.0))
    return out


def test_coefficients_are_the_leave_one_out_fit_per_time_step():
    rng = np.random.default_rng(0)
    positions = th.as_tensor(np.concatenate([np.arange(length) for length in (5, 3, 5, 1, 4, 5)]))
    g = th.as_tensor(rng.normal(size=len(positions)))
    log_rho = th.as_tensor(rng.normal(scale=4.0, size=len(positions)))
    log_rho[3] = 60.0  # one ρ far above the others at its step: no overflow, the others still fit
    got = per_decision_control_variate(g, log_rho, positions, 5).numpy()
    rho, g_, pos = np.exp(log_rho.numpy() - 60.0), g.numpy(), positions.numpy()
    for i in range(len(pos)):
        others = (pos == pos[i]) & (np.arange(len(pos)) != i)
        b = (g_[others] * rho[others]).sum() / (rho[others] ** 2).sum() if others.any() else 0.0
        assert got[i] == pytest.approx(b * rho[i], rel=1e-9, abs=1e-300), i
    assert np.all(got != 0.0)  # every step here is reached by two trajectories or more
    # the dominating ρ's coefficient, fitted on ρ 1e-26 of its own, kept its digits (g here is random, not roughly
    # proportional to ρ as in the objective, so it is large)
    assert abs(got[3]) > 1e6 * np.abs(np.delete(got, 3)).max()
    # with ρ = 1, the mean of the others' g; no other trajectory at a step: no baseline
    g, positions = th.tensor([2.0, 3.0, 5.0, 7.0], dtype=th.float64), th.tensor([0, 1, 0, 0])
    lone = per_decision_control_variate(g, th.zeros(4, dtype=th.float64), positions, 2)
    assert lone.tolist() == [6.0, 0.0, 4.5, 3.5]


def test_with_a_mixture_the_objective_fits_on_the_prefix_ratios_and_subtracts_their_scores(monkeypatch):
    """
    Two batches, ν away from both (ρ ≠ 1): the ρ the objective passes are ``q_ν(τ_{0:j}) / Φ(τ_{0:j})`` computed here
    from scipy's densities, and the controlled gradient is the plain one minus ``Σ κ ∇ log q_ν(a_j|s_j)``, the scores
    computed here per step.
    """
    seen = {}

    def spy(g, log_rho, positions, horizon):
        seen.update(g=g.clone(), log_rho=log_rho.clone(), positions=positions.clone())
        seen["kappa"] = per_decision_control_variate(g, log_rho, positions, horizon)
        return seen["kappa"]

    monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", spy)
    rng = np.random.default_rng(4)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu = new + 0.3 * BEST
    batches = (sample_batch(rng, old, n=5), sample_batch(rng, new, n=5))
    memory = memory_of(*batches)
    plain, controlled = gradients(memory, new, nu)
    obs = np.concatenate([b.observations for b in batches]).astype(np.float64)
    actions = np.concatenate([b.actions[:, 0] for b in batches])
    index = np.concatenate([batches[0].episode_index, batches[1].episode_index + batches[0].n_episodes])

    def prefix_log_density(weight: np.ndarray) -> np.ndarray:
        per_step = stats.norm.logpdf(actions, obs @ weight, SIGMA)
        return np.concatenate([np.cumsum(per_step[index == j]) for j in range(index.max() + 1)])

    order = np.concatenate([np.flatnonzero(index == j) for j in range(index.max() + 1)])
    log_phi = np.logaddexp(prefix_log_density(old), prefix_log_density(new)) - math.log(2.0)
    expected_log_rho = np.empty(len(obs))
    expected_log_rho[order] = prefix_log_density(nu) - log_phi
    assert seen["log_rho"].numpy() == pytest.approx(expected_log_rho, rel=1e-10, abs=1e-10)
    assert np.ptp(expected_log_rho) > 1.0  # ρ is not constant
    score = (actions - obs @ nu)[:, None] * obs / SIGMA**2  # ∇_ν log N(a; ν·s, σ²) per stored step
    subtracted = (seen["kappa"].numpy()[:, None] * score).sum(axis=0)
    assert controlled == pytest.approx(plain - subtracted, rel=1e-9, abs=1e-12)
    assert np.linalg.norm(subtracted) > 0.05 * np.linalg.norm(plain)


def test_at_the_target_the_direction_has_a_per_time_step_baseline_on_the_squared_reward_to_go():
    rng = np.random.default_rng(13)
    target = np.array([0.3, -0.2])
    batch = sample_batch(rng, target, n=25)
    plain, controlled = gradients(memory_of(batch), target, target)
    obs = batch.observations.astype(np.float64)
    score = (batch.actions[:, 0] - obs @ target)[:, None] * obs / SIGMA**2  # ∇_θ log N(a; θ·s, σ²) per step
    episodes = [np.flatnonzero(batch.episode_index == j) for j in range(batch.n_episodes)]
    to_go_squared = np.empty(len(obs))
    position = np.empty(len(obs), dtype=int)
    for steps in episodes:
        to_go_squared[steps] = np.cumsum(batch.rewards[steps][::-1])[::-1] ** 2
        position[steps] = np.arange(len(steps))
    baseline = np.empty(len(obs))
    for i in range(len(obs)):
        others = (position == position[i]) & (batch.episode_index != batch.episode_index[i])
        baseline[i] = to_go_squared[others].mean() if others.any() else 0.0
    scale = batch.n_episodes * np.mean(batch.returns**2)  # ∂ log d̂ = ∂ d̂ / (N d̂), d̂ = mean R² at ν = p
    assert plain == pytest.approx(-(score * to_go_squared[:, None]).sum(0) / scale, rel=1e-9)
    assert controlled == pytest.approx(-(score * (to_go_squared - baseline)[:, None]).sum(0) / scale, rel=1e-9)
    assert abs(plain @ controlled) / (np.linalg.norm(plain) * np.linalg.norm(controlled)) < 0.99  # it does change


def test_the_control_variate_keeps_the_mean_gradient_and_narrows_its_spread():
    rng = np.random.default_rng(1)
    target = np.zeros(OBS_DIM)
    plain, controlled = [], []
    for _ in range(1500):
        g, c = gradients(memory_of(sample_batch(rng, target, n=10)), target, target, of_the_bound=True)
        plain.append(g)
        controlled.append(c)
    plain, controlled = np.array(plain), np.array(controlled)
    # unbiased (leave one out): the means of ∇L agree within 4 standard errors of the difference
    difference = controlled - plain
    standard_error = difference.std(axis=0, ddof=1) / np.sqrt(len(difference))
    assert np.all(np.abs(difference.mean(axis=0)) < 4 * standard_error)
    mean = plain.mean(axis=0)
    assert np.linalg.norm(mean) > 4 * np.linalg.norm(plain.std(axis=0, ddof=1) / np.sqrt(len(plain)))  # a real signal
    spread_plain = ((plain - mean) ** 2).sum(axis=1).mean()
    spread_controlled = ((controlled - mean) ** 2).sum(axis=1).mean()
    assert spread_controlled < 0.7 * spread_plain, (spread_controlled, spread_plain)  # measured: 0.57


@pytest.mark.parametrize("weighted", [True, False])
def test_with_a_mixture_the_subtracted_score_averages_to_zero(monkeypatch, weighted):
    """
    Two batches, ν away from both: with b fixed at 1 (κ = ρ), the subtracted ``Σ_τ Σ_j ρ_{τ,j} ∇ log q_ν(a_j|s_j)``
    averages to 0 (Monte Carlo, 4 standard errors; measured within 1.2) for the memory's sampling (n trajectories from
    each policy, Φ their mixture, prefixes of random lengths). Without the prefix weights ρ (κ = 1) it does not: the
    check can fail.
    """

    def fixed_b(g, log_rho, positions, horizon):
        return th.exp(log_rho) if weighted else th.ones_like(log_rho)

    monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", fixed_b)
    rng = np.random.default_rng(2)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu = new + 0.3 * BEST
    sums, norms = [], []
    for _ in range(800):
        memory = memory_of(sample_batch(rng, old, n=4), sample_batch(rng, new, n=4))
        plain, controlled = gradients(memory, new, nu, penalization=True)
        sums.append(plain - controlled)  # = the ∇ of Σ κ log q_ν(a_j|s_j)
        norms.append(np.linalg.norm(plain))
    sums = np.array(sums)
    assert np.linalg.norm(sums, axis=1).mean() > 0.1 * np.mean(norms)  # the control variate is not nothing ...
    standard_error = sums.std(axis=0, ddof=1) / np.sqrt(len(sums))
    if weighted:
        assert np.all(np.abs(sums.mean(axis=0)) < 4 * standard_error)  # ... and its mean is zero
    else:
        assert np.any(np.abs(sums.mean(axis=0)) > 8 * standard_error)  # measured: 38 at 500 batches


def learn_pendulum(steps: int, **kwargs) -> tuple[list[float], PO2PE]:
    """PDIS-PO²PE with the control variate (and ``kwargs``) on a 100-step InvertedPendulum: its episodes' returns."""
    model = PO2PE("LinearPolicy", gym.make("InvertedPendulum-v5", max_episode_steps=100), n_episodes=10, delta=0.9,
                  estimator="pdis", control_variate=True, seed=3, **kwargs)  # fmt: skip
    model.learn(steps)
    return [info["r"] for info in model.ep_info_buffer], model


def test_po2pe_with_pdis_and_the_control_variate_learns_and_keeps_it_when_saved(tmp_path, monkeypatch):
    learn = learn_pendulum

    calls = []
    fit = per_decision_objective.per_decision_control_variate
    monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", lambda *a: calls.append(1) or fit(*a))
    returns, model = learn(15_000)
    assert np.mean(returns[-10:]) > 60, returns[-10:]
    assert len(calls) >= 10  # the model's objective used it at every update
    model.save(tmp_path / "model")
    loaded = PO2PE.load(tmp_path / "model")
    assert loaded.control_variate is True and loaded.estimator == "pdis"
    _search_output = PerDecisionBoundObjective._search_output
    monkeypatch.setattr(PerDecisionBoundObjective, "_search_output", lambda self, *a: -_search_output(self, *a))
    flipped, _ = learn(5_000)
    assert np.mean(flipped[-10:]) < 20, flipped[-10:]
