"""Round trips: model zip, memory pickle, continued learning."""

import zipfile

import gymnasium as gym
import numpy as np
import torch as th

from sb3_po2pe import PO2PE


def pendulum() -> gym.Env:
    return gym.make("InvertedPendulum-v5", max_episode_steps=50)


def test_save_load_round_trip_and_continue(tmp_path):
    model = PO2PE(
        "LinearPolicy", pendulum(), n_episodes=4, capacity=2, delta=0.9, seed=0, policy_kwargs=dict(log_std_init=-0.7)
    )
    model.learn(600)
    path = tmp_path / "po2pe.zip"
    model.save(path)
    with zipfile.ZipFile(path) as archive:
        data = archive.read("data").decode()
    assert '"memory"' not in data and '"_last_batch"' not in data  # the memory stays out of the zip

    loaded = PO2PE.load(path, env=pendulum())
    assert isinstance(loaded.policy.log_std, th.Tensor) and not isinstance(loaded.policy.log_std, th.nn.Parameter)
    assert np.allclose(loaded.policy.log_std.numpy(), -0.7)
    assert loaded.delta == 0.9 and loaded.capacity == 2 and loaded.n_episodes == 4
    assert np.array_equal(loaded._target_parameters, model._target_parameters)
    obs = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    th.manual_seed(5)
    stochastic = model.predict(obs)[0]
    th.manual_seed(5)
    assert np.array_equal(stochastic, loaded.predict(obs)[0])
    assert len(loaded.memory) == 0

    # explicit memory round trip
    model.save_memory(tmp_path / "memory.pkl")
    loaded.load_memory(tmp_path / "memory.pkl")
    assert len(loaded.memory) == len(model.memory) == 2
    for a, b in zip(loaded.memory.batches, model.memory.batches, strict=True):
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.parameters, b.parameters)

    # learning continues from where it stopped, with the restored memory as mixture
    before = loaded.num_timesteps
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps > before
    assert loaded._n_updates > model._n_updates
    assert not np.array_equal(loaded._target_parameters, model._target_parameters)


def test_learnable_std_is_saved(tmp_path):
    model = PO2PE("MlpPolicy", pendulum(), n_episodes=3, seed=1, policy_kwargs=dict(learn_std=True, net_arch=[8]))
    model.learn(300)
    assert not np.allclose(model.policy.log_std.detach().numpy(), -1.0)
    model.save(tmp_path / "m")
    loaded = PO2PE.load(tmp_path / "m.zip")
    assert th.equal(loaded.policy.log_std, model.policy.log_std)
    assert loaded.policy.net_arch == [8]
