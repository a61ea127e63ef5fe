"""The step rules beyond the thesis: bisection to the threshold, the trust-region rule, the natural gradient (against
the Hessian of the KL divergence, computed by autograd), the per-step threshold; and their checks."""

import io
import os

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3.common.logger import configure

from sb3_po2pe import PO2PE
from sb3_po2pe.common.memory import Batch, BatchMemory
from sb3_po2pe.common.policies import GaussianPolicy
from sb3_po2pe.po2pe import po2pe as po2pe_module
from sb3_po2pe.po2pe.offline_optimisation import (
    BISECTION_STEPS,
    LinearRenyiBoundObjective,
    RenyiBoundObjective,
    optimise_offline,
)
from sb3_po2pe.zoo.callbacks import StopTrainingOnMaxIterations

OBS_DIM, ACT_DIM = 3, 2


def make_policy(learn_std: bool = False, bias: bool = False) -> GaussianPolicy:
    obs_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
    return GaussianPolicy(obs_space, act_space, net_arch=[], with_bias=bias, learn_std=learn_std, log_std_init=-0.5)


def make_objective(
    seed=0, learn_std=False, bias=False, n_batches=1, objective_class=LinearRenyiBoundObjective, target_shift=0.0
):
    """
    A memory from policies near the target, observations of unequal scales (where the metric matters); with
    ``target_shift`` the target moves away from the policy that collected the last batch by a random vector of that
    scale (as at an inner iteration j >= 2).
    """
    rng = np.random.default_rng(seed)
    n_weights = ACT_DIM * OBS_DIM + (ACT_DIM if bias else 0)
    target = rng.normal(scale=0.3, size=n_weights)
    memory = BatchMemory(n_batches)
    scales = np.array([0.1, 1.0, 5.0])
    for k in range(n_batches):
        weights = target + (rng.normal(scale=0.03, size=n_weights) if k < n_batches - 1 else 0.0)
        log_std = np.full(ACT_DIM, -0.5)
        lengths = rng.integers(5, 40, size=8)
        obs = (rng.normal(size=(int(lengths.sum()), OBS_DIM)) * scales).astype(np.float32)
        mean = obs.astype(np.float64) @ weights[: ACT_DIM * OBS_DIM].reshape(ACT_DIM, OBS_DIM).T
        if bias:
            mean = mean + weights[ACT_DIM * OBS_DIM :]
        memory.add(
            Batch(
                observations=obs,
                actions=mean + np.exp(log_std) * rng.normal(size=mean.shape),
                episode_index=np.repeat(np.arange(len(lengths)), lengths),
                returns=rng.uniform(1.0, 5.0, size=len(lengths)),
                episode_rewards=np.zeros(len(lengths)),
                lengths=lengths,
                parameters=np.concatenate([weights, log_std]) if learn_std else weights,
                log_std=log_std,
            )
        )
    start = memory.batches[-1].parameters.copy()
    target = start + target_shift * np.random.default_rng(seed + 100).normal(size=start.shape[0])
    objective = objective_class(make_policy(learn_std, bias), memory, target, np.full(ACT_DIM, -0.5), alpha=2.0, delta=0.9)
    objective.test_memory, objective.test_target = memory, target  # for tests that rebuild it in other coordinates
    return objective, th.as_tensor(start)


def in_scaled_coordinates(objective: LinearRenyiBoundObjective, r: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """A parameter vector of ``objective``'s layout for the observations ``x / r``: ``W' = W diag(r)``, the rest kept."""
    new = np.array(vector, dtype=np.float64)
    new[objective._weight] = (new[objective._weight].reshape(ACT_DIM, OBS_DIM) * r).reshape(-1)
    return new


def rescaled_objective(objective: LinearRenyiBoundObjective, r: np.ndarray) -> LinearRenyiBoundObjective:
    """The same memory, policies and target with every observation divided by ``r`` (and the weights times ``r``)."""
    memory = BatchMemory(objective.test_memory.capacity)
    for batch in objective.test_memory.batches:
        memory.add(
            Batch(
                observations=batch.observations.astype(np.float64) / r,
                actions=batch.actions,
                episode_index=batch.episode_index,
                returns=batch.returns,
                episode_rewards=batch.episode_rewards,
                lengths=batch.lengths,
                parameters=in_scaled_coordinates(objective, r, batch.parameters),
                log_std=batch.log_std,
            )
        )
    target = in_scaled_coordinates(objective, r, objective.test_target)
    policy = make_policy(objective.policy.learn_std, objective._bias is not None)
    return LinearRenyiBoundObjective(policy, memory, target, np.full(ACT_DIM, -0.5), alpha=2.0, delta=0.9)


@pytest.mark.parametrize("threshold", [0.5, 3.0, 20.0])
def test_bisection_steps_to_the_threshold(threshold):
    objective, start = make_objective()
    halving = optimise_offline(objective, start, step_size=8.0, max_log_divergence=threshold)
    bisection = optimise_offline(objective, start, step_size=8.0, max_log_divergence=threshold, step_search="bisection")
    assert halving.n_steps == bisection.n_steps == 1 and halving.n_halvings == bisection.n_halvings >= 1
    step = bisection.parameters - start
    log_d = float(objective.evaluate(bisection.parameters)[0].log_divergence)
    assert log_d <= threshold
    # at most 2^-BISECTION_STEPS of the bracket [ε, 2ε] short of the threshold: a slightly longer step crosses it
    longer = start + step * (1.0 + 2.0 ** -(BISECTION_STEPS - 1))
    assert float(objective.evaluate(longer)[0].log_divergence) > threshold
    assert halving.last_fraction <= bisection.last_fraction < 2.0 * halving.last_fraction
    # the halving stopped short: log D of its step is clearly below the threshold, the bisection's is at it
    assert float(objective.evaluate(halving.parameters)[0].log_divergence) < log_d
    assert log_d == pytest.approx(threshold, rel=1e-2)


def test_trust_region_rule_takes_several_steps_within_the_threshold():
    objective, start = make_objective(n_batches=2)
    threshold = 2.0
    single = optimise_offline(objective, start, step_size=8.0, max_log_divergence=threshold)
    several = optimise_offline(
        objective, start, step_size=8.0, step_rule="trust_region", max_log_divergence=threshold, max_offline_iterations=8
    )
    assert several.n_steps >= 2
    final = objective.evaluate(several.parameters)[0]
    assert float(final.log_divergence) <= threshold
    assert float(final.log_bound) < float(several.initial.log_bound)
    # more steps inside the same trust region reach a lower bound than the reference's single step
    assert float(final.log_bound) < float(objective.evaluate(single.parameters)[0].log_bound)
    with pytest.raises(ValueError, match="step_search"):
        optimise_offline(objective, start, 1.0, step_rule="bound", step_search="bisection")
    with pytest.raises(ValueError, match="step_rule"):
        optimise_offline(objective, start, 1.0, step_rule="largest")


def fisher_by_autograd(objective: LinearRenyiBoundObjective, vector: th.Tensor) -> th.Tensor:
    """The Fisher information averaged over the stored states, as the Hessian of the mean KL(π_vector || π_θ) at θ."""
    policy = make_policy(objective.policy.learn_std, objective._bias is not None).double()
    observations = th.as_tensor(np.concatenate(objective.observation_batches), dtype=th.float64)
    n_weights = objective._weight.stop
    fixed_log_std = policy.log_std.detach().clone()

    def mean_and_log_std(theta):
        weight = theta[:n_weights].reshape(ACT_DIM, OBS_DIM)
        mean = observations @ weight.T
        if objective._bias is not None:
            mean = mean + theta[objective._bias]
        return mean, theta[objective._log_std] if objective._log_std is not None else fixed_log_std

    mean_0, log_std_0 = (x.detach() for x in mean_and_log_std(vector))

    def mean_kl(theta):
        mean, log_std = mean_and_log_std(theta)
        var_0, var = th.exp(2 * log_std_0), th.exp(2 * log_std)
        return (log_std - log_std_0 + (var_0 + (mean_0 - mean) ** 2) / (2 * var) - 0.5).sum(dim=-1).mean()

    return th.autograd.functional.hessian(mean_kl, vector.clone())


@pytest.mark.parametrize("learn_std,bias", [(False, False), (True, True)])
def test_natural_gradient_solves_the_fisher_system(learn_std, bias):
    objective, start = make_objective(learn_std=learn_std, bias=bias)
    _, grad = objective.evaluate(start, with_grad=True)
    assert grad is not None
    natural = objective.natural_gradient(start, grad)
    fisher = fisher_by_autograd(objective, start)
    assert th.allclose(fisher @ natural, grad, rtol=1e-4, atol=1e-5 * float(grad.abs().max()))
    assert not th.allclose(natural / natural.norm(), grad / grad.norm(), atol=1e-2)  # a different direction
    # a natural step within the same threshold lowers the bound more than the gradient step (unequal scales)
    plain = optimise_offline(objective, start, 8.0, max_log_divergence=2.0, step_search="bisection")
    nat = optimise_offline(objective, start, 8.0, max_log_divergence=2.0, step_search="bisection", direction="natural")
    assert float(objective.evaluate(nat.parameters)[0].log_bound) < float(objective.evaluate(plain.parameters)[0].log_bound)
    generic, _ = make_objective(learn_std=learn_std, bias=bias, objective_class=RenyiBoundObjective)
    with pytest.raises(ValueError, match="direction"):
        optimise_offline(generic, start, 1.0, direction="natural")


SCALED_RULES = [
    dict(),
    dict(step_rule="trust_region", max_offline_iterations=6),
    dict(step_rule="trust_region", max_offline_iterations=6, step_search="bisection"),
]


@pytest.mark.parametrize(
    "learn_std,bias,n_batches,rule,float64",
    [
        (False, False, 1, 0, False),
        (True, True, 1, 0, False),
        (False, True, 2, 0, True),
        (True, False, 2, 1, True),
        (True, True, 3, 2, False),
    ],
)
def test_scaled_step_is_the_gradient_step_on_unit_scale_observations(learn_std, bias, n_batches, rule, float64):
    """
    ``direction="scaled"`` from observations of scales 0.1, 1 and 5 is the plain normalised gradient step of the same
    problem rewritten for the observations ``x / r`` (r² their mean square over the memory, computed here from the
    batches; the weights ``W r``: the same policies), mapped back: the same parameters, the same halvings, step after
    step under the trust-region rule; float64 observations (used without a copy) are left as they were.
    """
    objective, start = make_objective(learn_std=learn_std, bias=bias, n_batches=n_batches, target_shift=0.02 * (n_batches - 1))
    if float64:
        memory, target = objective.test_memory, objective.test_target
        for batch in memory.batches:
            batch.observations = batch.observations.astype(np.float64)
        objective = LinearRenyiBoundObjective(
            make_policy(learn_std, bias), memory, target, np.full(ACT_DIM, -0.5), alpha=2.0, delta=0.9
        )
        objective.test_memory, objective.test_target = memory, target
    stored = [batch.observations.copy() for batch in objective.test_memory.batches]
    observations = np.concatenate([b.observations.astype(np.float64) for b in objective.test_memory.batches])
    mean_square = (observations**2).mean(axis=0)
    r = np.sqrt(mean_square + 1e-6 * mean_square.mean())  # the function's documented damping
    assert r.max() / r.min() > 20  # unequal scales, where the coordinates matter
    unit = rescaled_objective(objective, r)
    unit_start = th.as_tensor(in_scaled_coordinates(objective, r, start.numpy()))
    # the rewritten problem is the same problem: the same bound and divergence at corresponding points
    same, moved = objective.evaluate(start)[0], unit.evaluate(unit_start)[0]
    assert float(same.log_bound) == pytest.approx(float(moved.log_bound), rel=1e-10)
    settings = SCALED_RULES[rule]
    for margin in (0.5, 5.0):
        threshold = float(same.log_divergence) + margin
        scaled = optimise_offline(objective, start, 2.0, max_log_divergence=threshold, direction="scaled", **settings)
        plain = optimise_offline(unit, unit_start, 2.0, max_log_divergence=threshold, **settings)
        assert scaled.n_steps == plain.n_steps and scaled.n_halvings == plain.n_halvings
        assert scaled.n_steps == 1 if rule == 0 else scaled.n_steps >= 2
        expected = th.as_tensor(in_scaled_coordinates(objective, 1.0 / r, plain.parameters.numpy()))
        assert th.allclose(scaled.parameters, expected, rtol=1e-9, atol=1e-12)
        # and it is not the plain gradient step of the original coordinates
        original = optimise_offline(objective, start, 2.0, max_log_divergence=threshold, **settings)
        change, plain_change = scaled.parameters - start, original.parameters - start
        assert float(th.nn.functional.cosine_similarity(change, plain_change, dim=0)) < 0.99
    for kept, batch in zip(stored, objective.test_memory.batches, strict=True):
        assert batch.observations.dtype == kept.dtype and np.array_equal(batch.observations, kept)
    generic, _ = make_objective(learn_std=learn_std, bias=bias, objective_class=RenyiBoundObjective)
    with pytest.raises(ValueError, match="scaled"):
        optimise_offline(generic, start, 1.0, direction="scaled")


def test_per_step_threshold_scales_with_the_longest_episode(monkeypatch):
    thresholds, longest = [], []
    original = po2pe_module.optimise_offline

    def recording(objective, start, **kwargs):
        thresholds.append(kwargs["max_log_divergence"])
        return original(objective, start, **kwargs)

    monkeypatch.setattr(po2pe_module, "optimise_offline", recording)
    model = PO2PE("LinearPolicy", gym.make("RllabCartPole-v0"), n_episodes=3, max_log_divergence_per_step=0.25, seed=0)
    model._on_batch = lambda batch: (model.memory.add(batch), longest.append(int(batch.lengths.max())))  # type: ignore
    model.learn(total_timesteps=300)
    assert len(thresholds) >= 2 and thresholds == [0.25 * n for n in longest]


def test_the_threshold_schedule_is_linear_in_the_progress(monkeypatch):
    """
    With max_log_divergence_final, every update's threshold is final + (start - final) * (1 - steps / total), the
    steps counted when the update starts (as SB3's linear schedules; never below final); it is what the step rule
    gets, and it survives save/load.
    """
    thresholds, progress = [], []
    original = po2pe_module.optimise_offline

    def recording(objective, start, **kwargs):
        thresholds.append(kwargs["max_log_divergence"])
        progress.append(model.num_timesteps)
        return original(objective, start, **kwargs)

    monkeypatch.setattr(po2pe_module, "optimise_offline", recording)
    total = 2_000
    model = PO2PE(
        "LinearPolicy",
        gym.make("RllabCartPole-v0"),
        n_episodes=3,
        max_log_divergence=60.0,
        max_log_divergence_final=20.0,
        seed=0,
    )
    model.learn(total_timesteps=total)
    expected = [20.0 + 40.0 * max(1.0 - steps / total, 0.0) for steps in progress]  # the last batch may end past total
    assert len(thresholds) >= 5 and np.allclose(thresholds, expected, rtol=1e-12, atol=0.0)
    assert thresholds[0] > thresholds[-1] and thresholds[-1] >= 20.0  # decreasing, never below the final value
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    assert PO2PE.load(buffer).max_log_divergence_final == 20.0


def test_without_a_final_value_the_threshold_is_constant(monkeypatch):
    thresholds = []
    original = po2pe_module.optimise_offline

    def recording(objective, start, **kwargs):
        thresholds.append(kwargs["max_log_divergence"])
        return original(objective, start, **kwargs)

    monkeypatch.setattr(po2pe_module, "optimise_offline", recording)
    PO2PE("LinearPolicy", gym.make("RllabCartPole-v0"), n_episodes=3, max_log_divergence=60.0, seed=0).learn(1_000)
    assert len(thresholds) >= 2 and set(thresholds) == {60.0}


def fast_settings(task: str) -> dict:
    """PO2PE keyword arguments of ``task``'s entry in zoo_hyperparams/po2pe_fast.yml."""
    with open(os.path.join(os.path.dirname(__file__), os.pardir, "zoo_hyperparams", "po2pe_fast.yml")) as file:
        entry = dict(yaml.safe_load(file)[task])
    for zoo_key in ("n_timesteps", "policy", "n_envs"):
        entry.pop(zoo_key)
    entry["policy_kwargs"] = eval(entry["policy_kwargs"])  # the zoo's convention: a dict literal
    return entry


def test_the_fast_cartpole_configuration_learns():
    """
    po2pe_fast.yml's Cartpole entry (n = 5, C = 5) is past 1000 after 20k steps (the zero policy gets about 80,
    the thesis's settings about 450 there; with the gradient's sign flipped it stays below 100).
    """
    model = PO2PE("LinearPolicy", gym.make("RllabCartPole-v0"), seed=0, **fast_settings("RllabCartPole-v0"))
    model.learn(total_timesteps=20_000)
    returns = [info["r"] for info in model.ep_info_buffer][-20:]
    assert np.mean(returns) > 1000.0


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(step_search="exact"), "step_search"),
        (dict(direction="newton"), "direction"),
        (dict(max_log_divergence_per_step=0.0), "max_log_divergence_per_step"),
        (dict(max_log_divergence_per_step=float("inf")), "max_log_divergence_per_step"),
        (dict(step_rule="bound", step_search="bisection"), "step_search"),
        (dict(step_rule="steepest"), "step_rule"),
        (dict(step_rule="bound", max_log_divergence_per_step=0.2), "max_log_divergence_per_step"),
        (dict(estimator="pdis", direction="scaled"), "direction"),
        (dict(max_start_log_divergence=0.0), "max_start_log_divergence"),
        (dict(max_log_divergence_final=0.0), "max_log_divergence_final"),
        (dict(max_log_divergence_final=float("nan")), "max_log_divergence_final"),
        (dict(max_log_divergence_final=10.0, max_log_divergence=float("inf")), "max_log_divergence_final"),
        (dict(max_log_divergence_final=10.0, max_log_divergence_per_step=0.2), "max_log_divergence_final"),
        (dict(max_log_divergence_final=10.0, step_rule="bound"), "max_log_divergence_final"),
        (dict(max_start_log_divergence=float("inf")), "max_start_log_divergence"),
        (dict(max_start_log_divergence="44"), "max_start_log_divergence"),
    ],
)
def test_bad_variant_settings_fail_at_construction(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PO2PE("LinearPolicy", "RllabCartPole-v0", **kwargs)


def test_start_limit_takes_no_step_from_a_far_start():
    objective, start = make_objective(target_shift=0.03)
    log_d = float(objective.evaluate(start)[0].log_divergence)
    assert log_d > 1.0  # the start is away from the target
    free = optimise_offline(objective, start, step_size=1.0)
    assert free.n_steps == 1 and not free.start_too_far
    stopped = optimise_offline(objective, start, step_size=1.0, max_start_log_divergence=log_d / 2)
    assert stopped.n_steps == 0 and stopped.start_too_far and th.equal(stopped.parameters, start.to(th.float64))
    above = optimise_offline(objective, start, step_size=1.0, max_start_log_divergence=2 * log_d)
    assert not above.start_too_far and th.equal(above.parameters, free.parameters)


def test_start_limit_stops_the_bound_rule_at_the_first_point_beyond_it():
    # from the target (log D = 0) one bound step reaches log D ≈ 1: with a limit of 0.5 the second step does not start
    objective, start = make_objective()
    assert float(objective.evaluate(start)[0].log_divergence) == pytest.approx(0.0, abs=1e-9)
    one = optimise_offline(objective, start, step_size=0.2, step_rule="bound", max_offline_iterations=1)
    assert one.n_steps == 1 and float(objective.evaluate(one.parameters)[0].log_divergence) > 0.5
    free = optimise_offline(objective, start, step_size=0.2, step_rule="bound")
    assert free.n_steps > 1 and not free.start_too_far
    limited = optimise_offline(objective, start, step_size=0.2, step_rule="bound", max_start_log_divergence=0.5)
    assert limited.n_steps == 1 and limited.start_too_far and th.equal(limited.parameters, one.parameters)


def test_start_limit_changes_nothing_with_one_inner_iteration_and_one_batch():
    # with J = C = 1 every update starts at the target with the target's own batch: log D = 0 at the start
    def parameters(limit):
        model = PO2PE("LinearPolicy", gym.make("RllabCartPole-v0"), n_episodes=3, seed=0, max_start_log_divergence=limit)
        model.learn(total_timesteps=600)
        return model._behavioural_parameters()

    assert np.array_equal(parameters(None), parameters(po2pe_module.LOG_FLOAT32_MAX / 2))


@pytest.mark.parametrize("limit,learns", [(None, False), (po2pe_module.LOG_FLOAT32_MAX / 2, True)])
def test_two_inner_iterations_learn_only_with_the_original_start_limit(limit, learns, tmp_path):
    """
    Table B.8 (n = 11) with J = 2 and C = 1: by the equations the second inner step minimises a bound ruled by its
    confidence term, whose minimiser lies behind the target, and the policy unlearns (batch returns near 35 after 30
    outer iterations, below the zero policy's ~80); with the original's float32 limit most second inner iterations
    take no step and it learns (573 over the last two batches on this seed; benchmarks/inner_iterations.py,
    docs/chapter5.md claim 7).
    """
    model = PO2PE(
        "LinearPolicy",
        gym.make("RllabCartPole-v0"),
        n_episodes=11,
        delta=0.75,
        inner_iterations=2,
        policy_kwargs=dict(log_std_init=-1.0),
        max_start_log_divergence=limit,
        seed=0,
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_timesteps=10**9, callback=StopTrainingOnMaxIterations(60))
    returns = np.mean([info["r"] for info in model.ep_info_buffer][-22:])
    assert (returns > 300.0) if learns else (returns < 150.0)
    # the limit shows in the log: some updates stopped by it, all of them second inner iterations (none without it)
    progress = pd.read_csv(tmp_path / "progress.csv")
    stopped = progress["train/start_too_far"].to_numpy()
    assert len(stopped) == 60 and set(np.unique(stopped)) <= {0, 1}
    assert (stopped[::2] == 0).all() and ((stopped[1::2] == 1).sum() >= 5 if learns else (stopped == 0).all())


@pytest.mark.parametrize("direction", ["natural", "scaled"])
def test_natural_and_scaled_directions_need_a_linear_mean(direction):
    with pytest.raises(ValueError, match=f"direction: '{direction}'"):
        PO2PE("MlpPolicy", gym.make("RllabCartPole-v0"), direction=direction)


def test_reference_step_ignores_delta_when_the_behavioural_policy_is_the_target():
    """
    With C = 1 and ν = p at the start (J = 1), the penalty's gradient vanishes (log D is smallest at ν = p) and the
    divergence rule never looks at the bound's value: the step is the same for every δ, with or without penalty.
    """
    rng = np.random.default_rng(5)
    results = []
    for delta, penalization in ((0.5, True), (0.99, True), (0.9, False)):
        objective, start = make_objective(seed=3)
        objective.delta, objective.penalization = delta, penalization
        results.append(optimise_offline(objective, start, step_size=4.0, max_log_divergence=2.0).parameters)
    assert all(th.allclose(results[0], other, rtol=1e-12, atol=0.0) for other in results[1:])
    # away from the target (a memory of two batches) the penalty matters
    objective, start = make_objective(seed=3, n_batches=2)
    start = start + th.as_tensor(rng.normal(scale=0.05, size=start.shape))
    steps = []
    for delta in (0.5, 0.99):
        objective.delta = delta
        steps.append(optimise_offline(objective, start, step_size=4.0, max_log_divergence=2.0).parameters)
    assert not th.allclose(steps[0], steps[1], rtol=1e-6)
