"""
Time steps weighted alike in PDIS-PO²PE's search gradient (``per_step_credit="return"``, beyond the thesis; P.11 of
docs/pdis.md): its factors against a brute-force leave-one-out computation; at the target with one batch, the direction
is the baseline-corrected credit of every step divided by the RMS of the others' reward-to-go at that step, computed here
independently; they never hold the trajectory's own steps (checked by changing one trajectory), so with a mixture of
batches the subtracted score, weighted by them, still averages to zero (a Monte Carlo check, which fails for factors
``1/ρ`` of the step itself; a subtler dependence it would not see); and PO2PE uses it, keeps
it when saved, refuses it where it has no meaning, and learns with it (the check fails with the direction's sign
flipped). Then ``per_step_credit="policy_gradient"`` (P.12): the weighted, discounted reward-to-go against a brute-force
sum; the direction at the target against G(PO)MDP with a per-time-step baseline; by Monte Carlo with a mixture, the
on-policy policy gradient at ν (and not without the ρ); learning, refusals, save/load. And ``direction="natural"``
with PDIS against F^-1 g computed with numpy.
"""

import numpy as np
import pytest
import torch as th

from sb3_po2pe import PO2PE
from sb3_po2pe.common.importance_sampling import per_decision_credit_scale, per_decision_reward_to_go, step_positions
from sb3_po2pe.po2pe import per_decision_objective
from sb3_po2pe.po2pe.per_decision_objective import PerDecisionBoundObjective
from tests.test_pdis_control_variate import (
    BEST,
    LOG_STD,
    OBS_DIM,
    SIGMA,
    learn_pendulum,
    log_prefix,
    make_policy,
    memory_of,
    sample_batch,
    standard_errors_apart,
)


def brute_force_scale(g: np.ndarray, log_rho: np.ndarray, index: np.ndarray, position: np.ndarray) -> np.ndarray:
    """c_{τ,j} = r^(-τ) / sqrt(m_j^(-τ)), every sum taken over the other trajectories, one by one."""
    rho, magnitude, horizon = np.exp(log_rho - log_rho.max()), np.abs(g), position.max() + 1
    out = np.zeros(len(g))
    for trajectory in np.unique(index):
        roots, counts = {}, {}
        for j in range(horizon):
            others = (position == j) & (index != trajectory)
            if others.any() and (rho[others] * magnitude[others]).sum() > 0:
                roots[j] = np.sqrt((rho[others] * magnitude[others]).sum() / rho[others].sum())
                counts[j] = others.sum()
        reference = sum(roots[j] * counts[j] for j in roots) / sum(counts.values())
        for step in np.flatnonzero(index == trajectory):
            out[step] = reference / roots[position[step]] if position[step] in roots else 0.0
    return out


def test_factors_are_the_leave_one_out_scales_of_the_other_trajectories():
    rng = np.random.default_rng(0)
    lengths = [5, 3, 5, 1, 4, 5, 2]
    index = np.repeat(np.arange(len(lengths)), lengths)
    index = index[np.argsort(rng.random(len(index)), kind="stable")]  # trajectories interleaved, each in time order
    positions = step_positions(th.as_tensor(index), len(lengths))
    g = rng.normal(size=len(index))
    log_rho = rng.normal(scale=3.0, size=len(index))
    got = per_decision_credit_scale(th.as_tensor(g), th.as_tensor(log_rho), th.as_tensor(index), positions, 5).numpy()
    assert got == pytest.approx(brute_force_scale(g, log_rho, index, positions.numpy()), rel=1e-10, abs=1e-300)
    # a ρ 1e26 above the others at its step keeps every factor finite: the others' sums are taken without it
    log_rho[np.flatnonzero(positions.numpy() == 0)[0]] = 60.0
    got = per_decision_credit_scale(th.as_tensor(g), th.as_tensor(log_rho), th.as_tensor(index), positions, 5).numpy()
    assert np.all(np.isfinite(got)) and got == pytest.approx(
        brute_force_scale(g, log_rho, index, positions.numpy()), rel=1e-8, abs=1e-300
    )
    # by hand, ρ = 1: |g| = 1, 4, 16 at steps 0, 1, 2 (roots 1, 2, 4). Trajectory 0's others reach step 0 twice and
    # steps 1 and 2 once: reference (2·1 + 2 + 4) / 4 = 2, factors 2, 1, 1/2; trajectory 2's others reach every step
    # twice: reference (1 + 2 + 4) / 3
    g = -th.tensor([1.0, 4.0, 16.0, 1.0, 4.0, 16.0, 1.0], dtype=th.float64)
    index, positions = th.tensor([0, 0, 0, 1, 1, 1, 2]), th.tensor([0, 1, 2, 0, 1, 2, 0])
    got = per_decision_credit_scale(g, th.zeros(7, dtype=th.float64), index, positions, 3).numpy()
    assert got == pytest.approx([2.0, 1.0, 0.5, 2.0, 1.0, 0.5, 7.0 / 3.0], rel=1e-12)


def test_factors_keep_their_digits_when_one_step_dominates_and_when_the_others_are_far_below():
    # a trajectory whose own ρ|g| is 1e20 times the others' at a step: the others' mean is exact (1, not 1.11), and the
    # largest ρ's factor stays fitted when its own |g| is 0
    index, positions = th.tensor([0, 1, 2]), th.tensor([0, 0, 0])
    log_rho = th.log(th.tensor([1.0, 0.5, 0.5], dtype=th.float64))
    got = per_decision_credit_scale(-th.tensor([1.0, 1e20, 1.0], dtype=th.float64), log_rho, index, positions, 1).numpy()
    assert got[1] == pytest.approx(1.0, rel=1e-12)  # one position: the reference is its own root
    got = per_decision_credit_scale(-th.tensor([0.0, 1e20, 1.0], dtype=th.float64), log_rho, index, positions, 1).numpy()
    assert got[0] == pytest.approx(1.0, rel=1e-12)
    # the others' ρ e^-800 below the largest (they underflow relative to it): the largest's factor is still 1
    got = per_decision_credit_scale(
        -th.ones(3, dtype=th.float64), th.tensor([0.0, -800.0, -800.0], dtype=th.float64), index, positions, 1
    ).numpy()
    assert got == pytest.approx([1.0, 1.0, 1.0], rel=1e-12)


def test_a_trajectorys_own_steps_never_enter_its_factors():
    """Changing every g and ρ of one trajectory leaves its own factors as they were, and changes the others'."""
    rng = np.random.default_rng(3)
    lengths = [5, 3, 5, 4, 5]
    index = th.as_tensor(np.repeat(np.arange(len(lengths)), lengths))
    positions = step_positions(index, len(lengths))
    g, log_rho = th.as_tensor(rng.normal(size=len(index))), th.as_tensor(rng.normal(size=len(index)))
    before = per_decision_credit_scale(g, log_rho, index, positions, 5)
    mine = index == 2
    g2, log_rho2 = g.clone(), log_rho.clone()
    g2[mine], log_rho2[mine] = 10.0 * g[mine] + 3.0, log_rho[mine] + 4.0
    after = per_decision_credit_scale(g2, log_rho2, index, positions, 5)
    assert th.equal(after[mine], before[mine])
    assert not th.allclose(after[~mine], before[~mine])


def test_a_step_that_no_other_trajectory_reaches_gets_no_credit():
    g = -th.tensor([1.0, 4.0, 1.0, 1.0], dtype=th.float64)
    index, positions = th.tensor([0, 0, 1, 2]), th.tensor([0, 1, 0, 0])
    got = per_decision_credit_scale(g, th.zeros(4, dtype=th.float64), index, positions, 2).numpy()
    assert got[1] == 0.0  # only trajectory 0 reaches step 1
    # trajectory 0: its others reach step 0 only (root 1); trajectories 1 and 2: step 0 twice (root 1), step 1 once
    # (root 2), reference (2·1 + 2) / 3
    assert got[0] == pytest.approx(1.0) and got[2] == pytest.approx(4.0 / 3.0) and got[3] == got[2]


def gradient(memory, target, at, credit: str, penalization: bool = False, credit_discount: float = 1.0) -> np.ndarray:
    objective = PerDecisionBoundObjective(
        make_policy(), memory, target, np.array([LOG_STD]), delta=0.9, penalization=penalization, control_variate=True,
        per_step_credit=credit, credit_discount=credit_discount,
    )  # fmt: skip
    _, grad = objective.evaluate(th.as_tensor(at), with_grad=True)
    return grad.numpy()


def test_at_the_target_every_step_is_credited_relative_to_its_scale_of_the_reward_to_go():
    rng = np.random.default_rng(13)
    target = np.array([0.3, -0.2])
    batch = sample_batch(rng, target, n=25)
    moment = gradient(memory_of(batch), target, target, "moment")
    uniform = gradient(memory_of(batch), target, target, "return")
    obs = batch.observations.astype(np.float64)
    score = (batch.actions[:, 0] - obs @ target)[:, None] * obs / SIGMA**2
    to_go_squared, position = np.empty(len(obs)), np.empty(len(obs), dtype=int)
    for trajectory in range(batch.n_episodes):
        steps = np.flatnonzero(batch.episode_index == trajectory)
        to_go_squared[steps] = np.cumsum(batch.rewards[steps][::-1])[::-1] ** 2
        position[steps] = np.arange(len(steps))
    credit = np.empty(len(obs))
    for trajectory in range(batch.n_episodes):
        # the RMS of the other trajectories' reward-to-go at every step they reach, and its mean weighted by their count
        rms, counts = {}, {}
        for j in range(position.max() + 1):
            others = (position == j) & (batch.episode_index != trajectory)
            if others.any():
                rms[j], counts[j] = np.sqrt(to_go_squared[others].mean()), others.sum()
        reference = sum(rms[j] * counts[j] for j in rms) / sum(counts.values())
        for step in np.flatnonzero(batch.episode_index == trajectory):
            j = position[step]
            others = (position == j) & (batch.episode_index != trajectory)
            if j in rms:
                credit[step] = (to_go_squared[step] - to_go_squared[others].mean()) * reference / rms[j]
            else:
                credit[step] = 0.0
    scale = batch.n_episodes * np.mean(batch.returns**2)  # ∂ log d̂ = ∂ d̂ / (N d̂), d̂ = mean R² at ν = p
    assert uniform == pytest.approx(-(score * credit[:, None]).sum(0) / scale, rel=1e-9)
    assert abs(moment @ uniform) / (np.linalg.norm(moment) * np.linalg.norm(uniform)) < 0.999  # it does change


@pytest.mark.parametrize("own_step_enters", [False, True])
def test_with_a_mixture_the_weighted_subtracted_score_averages_to_zero(monkeypatch, own_step_enters):
    """
    Two batches, ν away from both: with b fixed at 1 (κ = ρ), the subtracted ``Σ c κ ∇ log q_ν(a_j|s_j)`` averages to
    0 (Monte Carlo, 4 standard errors) with the factors c of :func:`per_decision_credit_scale`. With factors that
    hold the trajectory's own step (``c = 1/ρ`` of that step, whose ρ depends on its action: then c κ = 1, the
    unweighted score) it does not.
    """

    def fixed_b(g, log_rho, positions, horizon):
        return th.exp(log_rho)

    def own_scale(g, log_rho, index, positions, horizon):
        return th.exp(-log_rho)  # 1 / ρ of the step itself, which depends on the step's action: c κ = 1

    monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", fixed_b)
    if own_step_enters:
        monkeypatch.setattr(per_decision_objective, "per_decision_credit_scale", own_scale)
    rng = np.random.default_rng(2)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu = new + 0.3 * BEST
    subtracted = []
    for _ in range(600):
        memory = memory_of(sample_batch(rng, old, n=4), sample_batch(rng, new, n=4))
        objective = PerDecisionBoundObjective(
            make_policy(), memory, new, np.array([LOG_STD]), delta=0.9, control_variate=True, per_step_credit="return"
        )
        with_cv = objective.evaluate(th.as_tensor(nu), with_grad=True)[1].numpy()
        monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", lambda g, *a: th.zeros_like(g))
        without_cv = objective.evaluate(th.as_tensor(nu), with_grad=True)[1].numpy()
        monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", fixed_b)
        subtracted.append(without_cv - with_cv)  # = ∇ of Σ c κ log q_ν(a_j|s_j)
    subtracted = np.array(subtracted)
    assert np.linalg.norm(subtracted, axis=1).mean() > 0.0
    standard_error = subtracted.std(axis=0, ddof=1) / np.sqrt(len(subtracted))
    if own_step_enters:
        assert np.any(np.abs(subtracted.mean(axis=0)) > 6 * standard_error)
    else:
        assert np.all(np.abs(subtracted.mean(axis=0)) < 4 * standard_error)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(per_step_credit="uniform", estimator="pdis", control_variate=True),
        dict(per_step_credit="return", estimator="pdis", control_variate=False),
        dict(per_step_credit="return", estimator="is", control_variate=True),
    ],
)
def test_bad_credit_settings_fail_at_construction(kwargs):
    with pytest.raises(ValueError, match="per_step_credit"):
        PO2PE("LinearPolicy", "InvertedPendulum-v5", **kwargs)


def test_po2pe_uses_it_learns_with_it_and_keeps_it_when_saved(tmp_path, monkeypatch):
    def learn(steps: int):
        return learn_pendulum(steps, per_step_credit="return")

    calls = []
    scale = per_decision_objective.per_decision_credit_scale
    monkeypatch.setattr(per_decision_objective, "per_decision_credit_scale", lambda *a: calls.append(1) or scale(*a))
    returns, model = learn(15_000)
    assert np.mean(returns[-10:]) > 60, returns[-10:]
    assert len(calls) >= 10  # every update
    model.save(tmp_path / "model")
    assert PO2PE.load(tmp_path / "model").per_step_credit == "return"
    _search_output = PerDecisionBoundObjective._search_output
    monkeypatch.setattr(PerDecisionBoundObjective, "_search_output", lambda self, *a: -_search_output(self, *a))
    flipped, _ = learn(5_000)
    assert np.mean(flipped[-10:]) < 20, flipped[-10:]


# per_step_credit="policy_gradient" (P.12): the direction is the per-decision policy gradient with a discounted
# reward-to-go and the per-time-step baseline; the bound sets only the step's length


def test_the_reward_to_go_is_the_discounted_sum_of_the_weighted_rewards_that_follow():
    rng = np.random.default_rng(5)
    lengths = [4, 1, 6, 3]
    index = np.repeat(np.arange(len(lengths)), lengths)
    index = index[np.argsort(rng.random(len(index)), kind="stable")]
    positions = step_positions(th.as_tensor(index), len(lengths))
    log_rho, rewards = rng.normal(scale=2.0, size=len(index)), rng.random(len(index))
    got = per_decision_reward_to_go(
        th.as_tensor(log_rho), th.as_tensor(rewards), th.as_tensor(index), positions, 6, discount=0.8
    ).numpy()
    rho, pos = np.exp(log_rho - log_rho.max()), positions.numpy()
    for step in range(len(index)):
        later = (index == index[step]) & (pos >= pos[step])
        expected = (0.8 ** (pos[later] - pos[step]) * rho[later] * rewards[later]).sum()
        assert got[step] == pytest.approx(expected, rel=1e-12), step


def test_the_policy_gradient_direction_at_the_target_is_gpomdp_with_a_per_time_step_baseline():
    rng = np.random.default_rng(13)
    target = np.array([0.3, -0.2])
    batch = sample_batch(rng, target, n=25)
    got = gradient(memory_of(batch), target, target, "policy_gradient", penalization=True, credit_discount=0.9)
    obs = batch.observations.astype(np.float64)
    score = (batch.actions[:, 0] - obs @ target)[:, None] * obs / SIGMA**2
    to_go, position = np.empty(len(obs)), np.empty(len(obs), dtype=int)
    for trajectory in range(batch.n_episodes):
        steps = np.flatnonzero(batch.episode_index == trajectory)
        rewards = batch.rewards[steps]
        to_go[steps] = [(0.9 ** np.arange(len(rewards) - k) * rewards[k:]).sum() for k in range(len(rewards))]
        position[steps] = np.arange(len(steps))
    baseline = np.array(
        [
            (
                to_go[(position == position[i]) & (batch.episode_index != batch.episode_index[i])].mean()
                if ((position == position[i]) & (batch.episode_index != batch.episode_index[i])).any()
                else 0.0
            )
            for i in range(len(obs))
        ]
    )
    # the search descends along -grad: +Σ (G - b) ∇ log π, whatever the penalty (it is not in this direction)
    assert -got == pytest.approx((score * (to_go - baseline)[:, None]).sum(0), rel=1e-9)


def test_with_a_mixture_the_objective_credits_the_weighted_reward_to_go_of_the_stored_rewards(monkeypatch):
    """
    Two batches, ν away from both (ρ ≠ 1), negative rewards under ``shift_return``: the policy-gradient direction is
    ``-Σ (Q - κ_Q) ∇ log q_ν`` up to the common factor ``exp(-max log ρ)``, Q computed here from the untranslated
    rewards and ρ from the densities, with and without the baseline.
    """
    rng = np.random.default_rng(4)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu = new + 0.3 * BEST
    batches = [sample_batch(rng, old, n=5), sample_batch(rng, new, n=5)]
    for batch in batches:
        batch.rewards = batch.rewards - 0.5  # some negative: the objective needs shift_return, the credit does not
    memory = memory_of(*batches)
    obs = np.concatenate([b.observations for b in batches]).astype(np.float64)
    actions = np.concatenate([b.actions[:, 0] for b in batches])
    rewards = np.concatenate([b.rewards for b in batches])
    index = np.concatenate([batches[0].episode_index, batches[1].episode_index + batches[0].n_episodes])

    log_rho = log_prefix(nu, obs, actions, index) - (
        np.logaddexp(log_prefix(old, obs, actions, index), log_prefix(new, obs, actions, index)) - np.log(2.0)
    )
    rho, position = np.exp(log_rho - log_rho.max()), step_positions(th.as_tensor(index), int(index.max()) + 1).numpy()
    q = np.array(
        [(0.9 ** (position[later] - position[k]) * (rho * rewards)[later]).sum() for k in range(len(index))
         for later in [(index == index[k]) & (position >= position[k])]]
    )  # fmt: skip
    score = (actions - obs @ nu)[:, None] * obs / SIGMA**2
    for with_baseline in (False, True):
        if not with_baseline:
            monkeypatch.setattr(per_decision_objective, "per_decision_control_variate", lambda g, *a: th.zeros_like(g))
        else:
            monkeypatch.undo()
        kappa = np.zeros(len(index))
        if with_baseline:  # the leave-one-out least-squares fit of Q on ρ at each step, by brute force
            for k in range(len(index)):
                others = (position == position[k]) & (index != index[k])
                kappa[k] = (q[others] * rho[others]).sum() / (rho[others] ** 2).sum() * rho[k] if others.any() else 0.0
        objective = PerDecisionBoundObjective(
            make_policy(), memory, new, np.array([LOG_STD]), delta=0.9, shift_return=True, control_variate=True,
            per_step_credit="policy_gradient", credit_discount=0.9,
        )  # fmt: skip
        got = objective.evaluate(th.as_tensor(nu), with_grad=True)[1].numpy()
        assert -got == pytest.approx((score * (q - kappa)[:, None]).sum(0), rel=1e-8), with_baseline


def test_with_a_mixture_the_weighted_reward_to_go_gives_the_policy_gradient_at_nu():
    """
    Monte Carlo: with memories of two batches (old and new policies, ν away from both), the mean of
    ``Σ_τ Σ_j Q_{τ,j} ∇ log q_ν(a_j|s_j)`` (Q of :func:`per_decision_reward_to_go`, times its common factor, with ρ
    computed here from the densities) over N trajectories equals N times the on-policy mean of
    ``Σ_j ∇ log q_ν(a_j|s_j) Σ_{t>=j} γ^(t-j) r_t`` under ν itself (within 4 standard errors of the difference); with
    the prefix ratios left out (ρ = 1), it does not.
    """
    rng = np.random.default_rng(7)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu, discount = new + 0.3 * BEST, 0.9

    def direction(batches, weighted: bool) -> np.ndarray:
        obs = np.concatenate([b.observations for b in batches]).astype(np.float64)
        actions = np.concatenate([b.actions[:, 0] for b in batches])
        rewards = np.concatenate([b.rewards for b in batches])
        offsets = np.cumsum([0] + [b.n_episodes for b in batches])[:-1]
        index = np.concatenate([b.episode_index + offset for b, offset in zip(batches, offsets, strict=True)])
        log_rho = np.zeros(len(actions))
        if weighted:  # Φ: the mixture of the two batches' policies
            components = [log_prefix(b.parameters, obs, actions, index) for b in batches]
            log_rho = log_prefix(nu, obs, actions, index) - (np.logaddexp(*components) - np.log(len(components)))
        positions = step_positions(th.as_tensor(index), int(index.max()) + 1)
        q = per_decision_reward_to_go(
            th.as_tensor(log_rho), th.as_tensor(rewards), th.as_tensor(index), positions, 6, discount
        ).numpy() * np.exp(log_rho.max())
        score = (actions - obs @ nu)[:, None] * obs / SIGMA**2
        return (q[:, None] * score).sum(0)

    mixture = [direction((sample_batch(rng, old, n=4), sample_batch(rng, new, n=4)), True) for _ in range(3000)]
    unweighted = [direction((sample_batch(rng, old, n=4), sample_batch(rng, new, n=4)), False) for _ in range(3000)]
    on_policy = [direction((sample_batch(rng, nu, n=8),), False) for _ in range(3000)]  # ρ = 1 exactly under ν
    mixture, unweighted, on_policy = np.array(mixture), np.array(unweighted), np.array(on_policy)

    assert np.linalg.norm(on_policy.mean(axis=0)) > 4 * np.linalg.norm(on_policy.std(axis=0) / np.sqrt(len(on_policy)))
    assert np.all(standard_errors_apart(mixture, on_policy) < 4.0)
    assert np.any(standard_errors_apart(unweighted, on_policy) > 8.0)


def test_the_policy_gradient_credit_learns_refuses_bad_discounts_and_is_saved(tmp_path, monkeypatch):
    for kwargs in (
        dict(per_step_credit="policy_gradient", credit_discount=0.0),
        dict(per_step_credit="policy_gradient", credit_discount=1.5),
        dict(per_step_credit="return", credit_discount=0.9),
    ):
        with pytest.raises(ValueError, match="credit_discount"):
            PO2PE("LinearPolicy", "InvertedPendulum-v5", estimator="pdis", control_variate=True, **kwargs)

    def learn(steps: int):
        return learn_pendulum(steps, per_step_credit="policy_gradient", credit_discount=0.95)

    returns, model = learn(15_000)
    assert np.mean(returns[-10:]) > 60, returns[-10:]
    model.save(tmp_path / "model")
    loaded = PO2PE.load(tmp_path / "model")
    assert (loaded.per_step_credit, loaded.credit_discount) == ("policy_gradient", 0.95)
    _search_output = PerDecisionBoundObjective._search_output
    monkeypatch.setattr(PerDecisionBoundObjective, "_search_output", lambda self, *a: -_search_output(self, *a))
    flipped, _ = learn(5_000)
    assert np.mean(flipped[-10:]) < 20, flipped[-10:]


def test_pdis_takes_the_natural_gradient_of_the_linear_policy(monkeypatch):
    """``direction="natural"`` with PDIS: ``F^-1 g``, F = E[x xᵀ] / σ² per action row, computed here with numpy."""
    rng = np.random.default_rng(21)
    target = np.array([0.3, -0.2])
    batch = sample_batch(rng, target, n=12)
    objective = PerDecisionBoundObjective(make_policy(), memory_of(batch), target, np.array([LOG_STD]), delta=0.9)
    grad = th.as_tensor(rng.normal(size=OBS_DIM))
    got = objective.natural_gradient(th.as_tensor(target), grad).numpy()
    obs = batch.observations.astype(np.float64)
    gram = obs.T @ obs / len(obs)
    gram += 1e-6 * np.diag(gram).mean() * np.eye(OBS_DIM)  # the package's damping, relative to the mean diagonal
    assert got == pytest.approx(SIGMA**2 * np.linalg.solve(gram, grad.numpy()), rel=1e-9)
    # negative rewards, translated by shift_return, as PDIS allows (the Swimmer's): it is built (the first version
    # built its helper objective without shift_return and raised here) and gives the same direction
    batch.rewards = batch.rewards - 2.0
    batch.returns = batch.episode_rewards = np.bincount(batch.episode_index, weights=batch.rewards)
    shifted = PerDecisionBoundObjective(
        make_policy(), memory_of(batch), target, np.array([LOG_STD]), delta=0.9, shift_return=True
    )
    assert shifted.natural_gradient(th.as_tensor(target), grad).numpy() == pytest.approx(got, rel=1e-12)
    calls = []
    natural = PerDecisionBoundObjective.natural_gradient
    monkeypatch.setattr(PerDecisionBoundObjective, "natural_gradient", lambda *a: calls.append(1) or natural(*a))
    model = PO2PE("LinearPolicy", "InvertedPendulum-v5", estimator="pdis", direction="natural", n_episodes=3, seed=0)
    model.learn(300)
    assert len(calls) == model._n_updates >= 2  # PO2PE's search takes it at every update
