"""
The advantage credit of PDIS-PO²PE (``per_step_credit="advantage"``, beyond the thesis; P.13 of docs/pdis.md): the
temporal differences against a loop; on one batch (ρ = 1) the advantages against SB3's own GAE (its RolloutBuffer);
with ρ, against a brute-force double sum; by Monte Carlo with a mixture of batches and an arbitrary V, λ = 1 gives the
on-policy policy gradient at ν (and subtracting V without the prefix ratio does not); the objective's direction against
numpy; the value function learns a finite-horizon value that depends on the time step; and PO2PE fits it before every
update, learns with it (the check fails with the direction's sign flipped), keeps it when saved and refuses bad settings.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

from sb3_po2pe import PO2PE
from sb3_po2pe.common import value_function
from sb3_po2pe.common.importance_sampling import (
    generalised_advantages,
    per_decision_reward_to_go,
    step_positions,
    temporal_differences,
)
from sb3_po2pe.common.memory import Batch
from sb3_po2pe.common.value_function import StateValueFunction, check_critic_kwargs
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


def interleaved(rng: np.random.Generator, lengths: list[int]) -> tuple[np.ndarray, th.Tensor]:
    """Trajectories' steps interleaved, each in time order (as several environments store them)."""
    index = np.repeat(np.arange(len(lengths)), lengths)
    index = index[np.argsort(rng.random(len(index)), kind="stable")]
    return index, step_positions(th.as_tensor(index), len(lengths))


def test_temporal_differences_bootstrap_within_each_trajectory_and_stop_at_its_end():
    rng = np.random.default_rng(0)
    index, positions = interleaved(rng, [4, 1, 6, 3])
    rewards, values = rng.normal(size=len(index)), rng.normal(size=len(index))
    got = temporal_differences(th.as_tensor(rewards), th.as_tensor(values), th.as_tensor(index), positions, 6, 0.9).numpy()
    expected = np.empty(len(index))
    for k in range(len(index)):
        following = np.flatnonzero((index == index[k]) & (positions.numpy() == positions[k].item() + 1))
        expected[k] = rewards[k] + 0.9 * (values[following[0]] if len(following) else 0.0) - values[k]
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_on_one_batch_the_advantages_are_sb3s_gae():
    """ρ = 1: SB3's RolloutBuffer (episodes one after another in one environment, the last one ending the buffer)."""
    rng = np.random.default_rng(1)
    lengths, discount, credit_lambda = [5, 2, 7, 1, 4], 0.97, 0.9
    n_steps = sum(lengths)
    rewards, values = rng.normal(size=n_steps), rng.normal(size=n_steps)
    box = spaces.Box(-1.0, 1.0, (1,), np.float32)
    buffer = RolloutBuffer(n_steps, box, box, device="cpu", gae_lambda=credit_lambda, gamma=discount, n_envs=1)
    starts = np.zeros(n_steps, dtype=bool)
    starts[np.cumsum([0, *lengths[:-1]])] = True
    for t in range(n_steps):
        buffer.add(np.zeros((1, 1)), np.zeros((1, 1)), rewards[t : t + 1], starts[t : t + 1],
                   th.tensor([values[t]]), th.zeros(1))  # fmt: skip
    buffer.compute_returns_and_advantage(last_values=th.zeros(1), dones=np.ones(1))
    index = np.repeat(np.arange(len(lengths)), lengths)
    positions = step_positions(th.as_tensor(index), len(lengths))
    deltas = temporal_differences(th.as_tensor(rewards), th.as_tensor(values), th.as_tensor(index), positions, 7, discount)
    got = generalised_advantages(th.zeros(n_steps, dtype=th.float64), deltas, th.as_tensor(index), positions, 7,
                                 discount, credit_lambda).numpy()  # fmt: skip
    assert got == pytest.approx(buffer.advantages[:, 0], rel=1e-5, abs=1e-5)  # SB3's buffer is float32


def test_with_prefix_ratios_the_advantages_are_the_discounted_sums_of_the_weighted_differences():
    rng = np.random.default_rng(2)
    index, positions = interleaved(rng, [3, 5, 1, 5])
    deltas, log_rho = rng.normal(size=len(index)), rng.normal(scale=2.0, size=len(index))
    rho, position = np.exp(log_rho - log_rho.max()), positions.numpy()
    for credit_lambda in (0.0, 0.8, 1.0):
        got = generalised_advantages(th.as_tensor(log_rho), th.as_tensor(deltas), th.as_tensor(index), positions, 5,
                                     0.9, credit_lambda).numpy()  # fmt: skip
        expected = [
            ((0.9 * credit_lambda) ** (position[later] - position[k]) * (rho * deltas)[later]).sum()
            for k in range(len(index))
            for later in [(index == index[k]) & (position >= position[k])]
        ]
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-12), credit_lambda


def arbitrary_values(obs: np.ndarray, position: np.ndarray) -> np.ndarray:
    """A V that is not the value of any policy here, large against the rewards (<= 1): its mean matters."""
    return 4.0 + 3.0 * obs[:, 0] - 2.0 * obs[:, 1] + 0.5 * position


def test_with_a_mixture_and_lambda_one_the_advantage_credit_gives_the_policy_gradient_at_nu():
    """
    Monte Carlo: with memories of two batches (ν away from both) and an arbitrary V, the mean of
    ``Σ_τ Σ_j A_{τ,j} ∇ log q_ν(a_j|s_j)`` with λ = 1 equals N times the on-policy mean of
    ``Σ_j ∇ log q_ν(a_j|s_j) Σ_{t>=j} γ^(t-j) r_t`` under ν (within 4 standard errors of the difference); V subtracted
    from the weighted reward-to-go without its prefix ratio biases it (more than 8).
    """
    rng = np.random.default_rng(7)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu, discount = new + 0.3 * BEST, 0.9

    def direction(batches: tuple[Batch, ...], credit: str) -> np.ndarray:
        obs = np.concatenate([b.observations for b in batches]).astype(np.float64)
        actions = np.concatenate([b.actions[:, 0] for b in batches])
        rewards = np.concatenate([b.rewards for b in batches])
        offsets = np.cumsum([0] + [b.n_episodes for b in batches])[:-1]
        index = np.concatenate([b.episode_index + offset for b, offset in zip(batches, offsets, strict=True)])
        positions = step_positions(th.as_tensor(index), int(index.max()) + 1)
        components = [log_prefix(b.parameters, obs, actions, index) for b in batches]
        log_rho = log_prefix(nu, obs, actions, index) - (np.logaddexp.reduce(components, axis=0) - np.log(len(batches)))
        values = arbitrary_values(obs, positions.numpy())
        args = (th.as_tensor(index), positions, 6)
        if credit == "on_policy":
            a = per_decision_reward_to_go(th.zeros(len(index), dtype=th.float64), th.as_tensor(rewards), *args, discount)
        elif credit == "advantage":
            deltas = temporal_differences(th.as_tensor(rewards), th.as_tensor(values), *args, discount)
            a = generalised_advantages(th.as_tensor(log_rho), deltas, *args, discount, 1.0) * np.exp(log_rho.max())
        else:  # the weighted reward-to-go minus V(s_j) without ρ_{τ,j}
            q = per_decision_reward_to_go(th.as_tensor(log_rho), th.as_tensor(rewards), *args, discount)
            a = q * np.exp(log_rho.max()) - th.as_tensor(values)
        score = (actions - obs @ nu)[:, None] * obs / SIGMA**2
        return (a.numpy()[:, None] * score).sum(0)

    def mixtures(credit: str) -> np.ndarray:
        return np.array([direction((sample_batch(rng, old, n=4), sample_batch(rng, new, n=4)), credit) for _ in range(3000)])

    on_policy = np.array([direction((sample_batch(rng, nu, n=8),), "on_policy") for _ in range(3000)])
    advantage, unweighted_baseline = mixtures("advantage"), mixtures("unweighted_baseline")

    assert np.linalg.norm(on_policy.mean(axis=0)) > 4 * np.linalg.norm(on_policy.std(axis=0) / np.sqrt(len(on_policy)))
    assert np.all(standard_errors_apart(advantage, on_policy) < 4.0)
    assert np.any(standard_errors_apart(unweighted_baseline, on_policy) > 8.0)


def test_with_a_mixture_the_objective_credits_the_weighted_advantages(monkeypatch):
    """The direction at ν of PerDecisionBoundObjective with step values: ``Σ (A - κ) ∇ log q_ν``, computed with numpy."""
    rng = np.random.default_rng(11)
    old, new = np.zeros(OBS_DIM), np.full(OBS_DIM, 0.2)
    nu = new + 0.3 * BEST
    first, second = sample_batch(rng, old, n=5), sample_batch(rng, new, n=5)
    memory = memory_of(first, second)
    obs = np.concatenate([first.observations, second.observations]).astype(np.float64)
    actions = np.concatenate([first.actions[:, 0], second.actions[:, 0]])
    rewards = np.concatenate([first.rewards, second.rewards]) - 0.5  # negative rewards: no translation needed
    second.rewards, first.rewards = rewards[len(first.rewards) :], rewards[: len(first.rewards)]
    index = np.concatenate([first.episode_index, second.episode_index + 5])
    position = step_positions(th.as_tensor(index), 10).numpy()
    values = arbitrary_values(obs, position)
    log_rho = log_prefix(nu, obs, actions, index) - (
        np.logaddexp(log_prefix(old, obs, actions, index), log_prefix(new, obs, actions, index)) - np.log(2.0)
    )
    rho = np.exp(log_rho - log_rho.max())
    following = np.array([values[(index == index[k]) & (position == position[k] + 1)].sum() for k in range(len(index))])
    deltas = rewards + 0.9 * following - values
    a = np.array(
        [((0.9 * 0.7) ** (position[later] - position[k]) * (rho * deltas)[later]).sum() for k in range(len(index))
         for later in [(index == index[k]) & (position >= position[k])]]
    )  # fmt: skip
    kappa = np.zeros(len(index))
    for k in range(len(index)):  # the leave-one-out least-squares fit of A on ρ at each step, by brute force
        others = (position == position[k]) & (index != index[k])
        kappa[k] = (a[others] * rho[others]).sum() / (rho[others] ** 2).sum() * rho[k] if others.any() else 0.0
    score = (actions - obs @ nu)[:, None] * obs / SIGMA**2
    objective = PerDecisionBoundObjective(
        make_policy(), memory, new, np.array([LOG_STD]), delta=0.9, shift_return=True, control_variate=True,
        per_step_credit="advantage", credit_discount=0.9, step_values=values, credit_lambda=0.7,
    )  # fmt: skip
    got = objective.evaluate(th.as_tensor(nu), with_grad=True)[1].numpy()
    assert -got == pytest.approx((score * (a - kappa)[:, None]).sum(0), rel=1e-8)
    for bad in (dict(step_values=None), dict(step_values=values[:-1]), dict(step_values=np.full(len(values), np.nan))):
        with pytest.raises(ValueError, match="step_values"):
            PerDecisionBoundObjective(make_policy(), memory, new, np.array([LOG_STD]), shift_return=True,
                                      control_variate=True, per_step_credit="advantage", **bad)  # fmt: skip


def constant_reward_batch(rng: np.random.Generator, n: int, horizon: int) -> Batch:
    """n episodes of ``horizon`` steps, reward 1 every step, observations pure noise: V depends on the time step only."""
    index = np.repeat(np.arange(n), horizon)
    obs = rng.normal(size=(len(index), OBS_DIM)).astype(np.float32)
    rewards = np.ones(len(index))
    returns = np.full(n, float(horizon))
    lengths = np.full(n, horizon)
    return Batch(obs, np.zeros((len(index), 1)), index, returns, returns, lengths, np.zeros(OBS_DIM), np.zeros(1), rewards)


def test_large_values_are_learned_through_the_targets_scale_which_never_changes_v():
    """Values in the hundreds from the first fit (a tanh network on raw targets saturates into a constant V there)."""
    th.manual_seed(1)
    rng = np.random.default_rng(1)
    horizon, discount = 200, 0.99
    critic = StateValueFunction(OBS_DIM, **check_critic_kwargs(dict(time_scale=float(horizon))))
    explained = []
    for _ in range(30):
        batch = constant_reward_batch(rng, 5, horizon)
        batch.rewards = 3.0 * batch.rewards
        explained.append(critic.fit_batch(batch, discount, 1.0, rng)[1])
    t = np.arange(horizon)
    truth = 3.0 * (1.0 - discount ** (horizon - t)) / (1.0 - discount)  # 3 to 260
    got = critic.predict(rng.normal(size=(horizon, OBS_DIM)), t)
    assert np.mean(explained[-5:]) > 0.95 and np.mean(np.abs(got - truth)) < 0.05 * np.mean(truth), explained[-5:]
    # moving the targets' statistics keeps V itself
    observations = rng.normal(size=(horizon, OBS_DIM))
    before = critic.predict(observations, t)
    critic._rescale(-40.0, 7.0)
    assert critic.predict(observations, t) == pytest.approx(before, rel=1e-5, abs=1e-4)


def test_the_value_function_learns_a_finite_horizon_value_of_the_time_step():
    th.manual_seed(0)
    rng = np.random.default_rng(0)
    horizon, discount = 30, 0.9
    critic = StateValueFunction(OBS_DIM, **check_critic_kwargs(dict(batch_size=64, time_scale=float(horizon))))
    explained = []
    for _ in range(40):
        _, before = critic.fit_batch(constant_reward_batch(rng, 10, horizon), discount, 1.0, rng)
        explained.append(before)
    t = np.arange(horizon)
    truth = (1.0 - discount ** (horizon - t)) / (1.0 - discount)  # Σ_{k<H-t} γ^k: 1 at the last step, ~10 at the first
    got = critic.predict(rng.normal(size=(horizon, OBS_DIM)), t)
    # a V of the time step: the values span 1 to 9.6 (the best constant is off by 1.9 on average)
    assert np.mean(np.abs(got - truth)) < 0.15 and np.max(np.abs(got - truth)) < 0.5, np.round(got - truth, 2)
    assert explained[0] < 0.5 < 0.99 < explained[-1], (explained[0], explained[-1])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(per_step_credit="advantage", credit_lambda=1.5), "credit_lambda"),
        (dict(per_step_credit="advantage", critic_kwargs="dict(net_arch=__import__('os').getcwd())"), "critic_kwargs"),
        (dict(per_step_credit="advantage", critic_kwargs="[64, 64]"), "critic_kwargs"),
        (dict(per_step_credit="policy_gradient", credit_lambda=0.9), "credit_lambda"),
        (dict(per_step_credit="advantage", critic_kwargs=dict(width=3)), "critic_kwargs"),
        (dict(per_step_credit="advantage", critic_kwargs=dict(net_arch=[64, 0])), "critic_kwargs"),
        (dict(per_step_credit="advantage", critic_kwargs=dict(learning_rate=-1.0)), "critic_kwargs"),
        (dict(per_step_credit="advantage", critic_kwargs=dict(n_epochs=0)), "critic_kwargs"),
        (dict(per_step_credit="policy_gradient", critic_kwargs=dict(n_epochs=3)), "critic_kwargs"),
        (dict(per_step_credit="advantage", credit_discount=0.0), "credit_discount"),
    ],
)
def test_bad_advantage_settings_fail_at_construction(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PO2PE("LinearPolicy", "InvertedPendulum-v5", estimator="pdis", control_variate=True, **kwargs)


def test_po2pe_fits_the_critic_at_every_batch_uses_its_values_and_learns_with_it(monkeypatch):
    fits, used = [], []
    fit = StateValueFunction.fit_batch

    def recorded_fit(self, *args):
        fits.append(fit(self, *args))  # (loss, explained variance)
        return fits[-1]

    monkeypatch.setattr(StateValueFunction, "fit_batch", recorded_fit)
    td = per_decision_objective.temporal_differences
    monkeypatch.setattr(per_decision_objective, "temporal_differences", lambda *a: used.append(a[1]) or td(*a))
    memory_values = PO2PE._memory_values
    objectives = []
    monkeypatch.setattr(PO2PE, "_memory_values", lambda self: objectives.append(1) or memory_values(self))

    def learn(steps: int):
        return learn_pendulum(steps, per_step_credit="advantage", credit_discount=0.99)

    returns, model = learn(15_000)
    assert np.mean(returns[-10:]) > 60, returns[-10:]
    assert len(fits) == len(objectives) == model._n_updates >= 10  # one fit and one objective with values per batch
    # the objective's values are the critic's at the memory's steps, in the order of its concatenated steps
    observations, _, index, _ = model.memory.concatenated()
    positions = step_positions(th.as_tensor(index), int(index.max()) + 1).numpy()
    assert used[-1].numpy() == pytest.approx(model.critic.predict(observations, positions), rel=1e-12)
    assert np.ptp(used[-1].numpy()) > 1.0  # a fitted V, not a constant
    assert np.mean([explained for _, explained in fits[-5:]]) > 0.5, fits[-5:]  # V has learned something
    _search_output = PerDecisionBoundObjective._search_output
    monkeypatch.setattr(PerDecisionBoundObjective, "_search_output", lambda self, *a: -_search_output(self, *a))
    flipped, _ = learn(5_000)
    assert np.mean(flipped[-10:]) < 20, flipped[-10:]


def test_the_critic_is_saved_and_other_credits_load_with_or_without_it(tmp_path):
    def model(**kwargs) -> PO2PE:
        return PO2PE("LinearPolicy", gym.make("InvertedPendulum-v5", max_episode_steps=50), n_episodes=4, seed=0,
                     estimator="pdis", control_variate=True, **kwargs)  # fmt: skip

    trained = model(per_step_credit="advantage", credit_discount=0.99, credit_lambda=0.9)
    trained.learn(1_000)
    trained.save(tmp_path / "advantage")
    loaded = PO2PE.load(tmp_path / "advantage")
    assert (loaded.per_step_credit, loaded.credit_discount, loaded.credit_lambda) == ("advantage", 0.99, 0.9)
    batch = trained.memory.batches[-1]
    positions = step_positions(th.as_tensor(batch.episode_index), batch.n_episodes).numpy()
    assert loaded.critic.predict(batch.observations, positions) == pytest.approx(
        trained.critic.predict(batch.observations, positions), rel=1e-12
    )
    assert loaded.critic.optimizer.state_dict()["state"]  # Adam's moments are restored too
    assert loaded._critic_rng.random() == trained._critic_rng.random()  # and the shuffles' generator
    # another credit on load: the saved critic is ignored; the advantage credit on a zip without one: a new critic
    other = PO2PE.load(tmp_path / "advantage", custom_objects=dict(per_step_credit="policy_gradient", credit_lambda=None))
    assert other.critic is None
    other.save(tmp_path / "policy_gradient")
    fresh = PO2PE.load(tmp_path / "policy_gradient", custom_objects=dict(per_step_credit="advantage"))
    assert fresh.critic is not None
    fresh.set_env(gym.make("InvertedPendulum-v5", max_episode_steps=50))
    fresh.learn(300)  # it trains from there
    with pytest.raises(ValueError, match="critic_kwargs"):
        PO2PE.load(tmp_path / "advantage", custom_objects=dict(critic_kwargs=dict(net_arch=[8])))
    with pytest.raises(ValueError, match="time_scale"):
        PO2PE.load(tmp_path / "advantage", custom_objects=dict(critic_kwargs=dict(time_scale=50.0)))
    slower = PO2PE.load(tmp_path / "advantage", custom_objects=dict(critic_kwargs=dict(learning_rate=1e-5)))
    assert slower.critic.optimizer.param_groups[0]["lr"] == 1e-5  # the model's rate, the saved moments
    assert slower.critic.optimizer.state_dict()["state"]
    # a zip of a version before the advantage credit (no credit_lambda, critic_kwargs, critic generator) loads
    model().save(tmp_path / "before")
    import json
    import zipfile

    with zipfile.ZipFile(tmp_path / "before.zip") as source, zipfile.ZipFile(tmp_path / "old.zip", "w") as copy:
        for item in source.infolist():
            content = source.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                assert data["gae_lambda"] == 1.0  # SB3's own attribute, in every PO2PE zip: not ours to reuse
                new = ("credit_lambda", "critic_kwargs", "_critic_rng", "critic")
                content = json.dumps({key: value for key, value in data.items() if key not in new}).encode()
            copy.writestr(item, content)
    old = PO2PE.load(tmp_path / "old.zip")
    assert old.critic is None and old._credit_lambda() == 0.95


def test_seeding_after_construction_reproduces_a_seeded_model_with_a_critic():
    def run(model: PO2PE) -> np.ndarray:
        model.learn(600)
        return np.concatenate([model._behavioural_parameters(), model.critic.predict(np.ones((3, 4)), np.arange(3))])

    def make(**kwargs) -> PO2PE:
        return PO2PE("LinearPolicy", gym.make("InvertedPendulum-v5", max_episode_steps=50), n_episodes=4,
                     estimator="pdis", control_variate=True, per_step_credit="advantage", **kwargs)  # fmt: skip

    seeded = run(make(seed=4))
    later = make()
    later.set_random_seed(4)
    assert run(later) == pytest.approx(seeded, rel=0, abs=0)
    assert not np.allclose(run(make(seed=5)), seeded)


def test_the_critic_settings_reach_the_value_function():
    model = PO2PE("LinearPolicy", gym.make("InvertedPendulum-v5"), estimator="pdis", control_variate=True,
                  per_step_credit="advantage", critic_kwargs=dict(net_arch=[8], learning_rate=3e-4, n_epochs=2))  # fmt: skip
    widths = [layer.out_features for layer in model.critic.net if isinstance(layer, th.nn.Linear)]
    assert widths == [8, 1] and model.critic.n_epochs == 2
    assert model.critic.optimizer.param_groups[0]["lr"] == 3e-4
    assert value_function.CRITIC_DEFAULTS["net_arch"] == [64, 64]
    assert PO2PE("LinearPolicy", gym.make("InvertedPendulum-v5")).critic is None  # only with the advantage credit
    # as the RL Zoo passes it from a YAML file: a string, read without running it
    zoo = PO2PE("LinearPolicy", gym.make("InvertedPendulum-v5"), estimator="pdis", control_variate=True,
                per_step_credit="advantage", critic_kwargs="dict(net_arch=[16, 16], batch_size=32)")  # fmt: skip
    assert zoo.critic_kwargs == dict(net_arch=[16, 16], batch_size=32) and zoo.critic.batch_size == 32
