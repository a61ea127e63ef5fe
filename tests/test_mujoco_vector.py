"""
The native vector envs of the four MuJoCo tasks (``sb3_po2pe.envs.mujoco_vector``) against the single environments
(``gym.make(id)`` in Gymnasium's ``SyncVectorEnv``): the same trajectories, episode boundaries, seeding and auto-reset
modes; MuJoCo's own post-step quantities against ``mj_forward``; rendering, pickling, threads, SB3's wrappers and
PO²PE on top.
"""

import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

import sb3_po2pe  # noqa: F401  (registers the tasks)
from sb3_po2pe import PO2PE, make_vec_env
from sb3_po2pe.common.env_util import NativeVecEnv, native_vector_entry_point
from sb3_po2pe.envs import mujoco_vector

TASKS = ["RllabInvertedDoublePendulum-v5", "RllabSwimmer-v5", "RllabHopper-v5", "RllabHalfCheetah-v5"]
#: how far the native env may be from the single one (the issue's tolerance; in fact they agree to the last bit)
ATOL = 1e-9


def native(task: str, n: int, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(task, n, vectorization_mode="vector_entry_point", **kwargs)


def sync(task: str, n: int, mode: AutoresetMode, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(task, n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kwargs)


def assert_same_step(got: tuple, expected: tuple) -> None:
    np.testing.assert_allclose(got[0], expected[0], rtol=0, atol=ATOL)
    np.testing.assert_allclose(got[1], expected[1], rtol=0, atol=ATOL)
    np.testing.assert_array_equal(got[2], expected[2])
    # an episode that terminates at the time limit is also truncated for Gymnasium's TimeLimit, not for the one
    # rl_zoo3 patches in when imported (an earlier test may have): compare what both conventions agree on
    np.testing.assert_array_equal(got[3] & ~got[2], expected[3] & ~expected[2])


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_native_env_reproduces_the_single_env(task, mode):
    # several episodes per sub-environment: terminations (the Hopper falls, the pendulum drops) and truncations
    n, steps = 5, 130
    horizon = {"RllabInvertedDoublePendulum-v5": 16, "RllabHopper-v5": 9}.get(task, 40)
    vec = native(task, n, autoreset_mode=mode, max_episode_steps=horizon)
    ref = sync(task, n, mode, max_episode_steps=horizon)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    obs, _ = vec.reset(seed=7)
    np.testing.assert_allclose(obs, ref.reset(seed=7)[0], rtol=0, atol=ATOL)
    rng = np.random.default_rng(3)
    terminations = truncations = 0
    for _ in range(steps):
        actions = rng.uniform(-1.0, 1.0, vec.action_space.shape).astype(np.float32)
        got, expected = vec.step(actions), ref.step(actions)
        assert_same_step(got, expected)
        terminations += int(got[2].sum())
        truncations += int((got[3] & ~got[2]).sum())
        if mode == AutoresetMode.SAME_STEP and "final_obs" in expected[4]:
            np.testing.assert_array_equal(got[4]["_final_obs"], expected[4]["_final_obs"])
            for i in np.flatnonzero(expected[4]["_final_obs"]):
                np.testing.assert_allclose(got[4]["final_obs"][i], expected[4]["final_obs"][i], rtol=0, atol=ATOL)
    assert truncations > 0
    if task in ("RllabInvertedDoublePendulum-v5", "RllabHopper-v5"):
        assert terminations > n  # episodes ended by the task, several per sub-environment


def test_constraint_forces_at_the_limits_are_mujocos():
    # the double pendulum's constraint forces come from jointlimitfrc sensors: both ends of the cart's range (v5's
    # +-1 m without rllab's model), against qfrc_constraint after mj_forward of the single environment's model
    vec = mujoco_vector.RllabInvertedDoublePendulumVectorEnv(num_envs=4, rllab_model=False)
    vec.reset(seed=0)
    single = gym.make("RllabInvertedDoublePendulum-v5", rllab_model=False)
    single.reset(seed=0)
    model, data = single.unwrapped.model, single.unwrapped.data
    positions = np.array([[1.02, 0.1, -0.2], [-1.01, -0.1, 0.3], [0.3, 0.0, 0.0], [0.999, 0.0, 0.0]])
    velocities = np.array([[2.0, 0.0, 0.0], [-3.0, 1.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    vec._states[:, vec._qpos], vec._states[:, vec._qvel] = positions, velocities
    vec._controls[:] = [[1.0], [-1.0], [0.5], [1.0]]
    post = vec._post_step(None)
    for i in range(4):
        data.qpos[:], data.qvel[:], data.ctrl[:] = positions[i], velocities[i], vec._controls[i]
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(post.constraint[i], data.qfrc_constraint, rtol=0, atol=1e-12)
        np.testing.assert_allclose(post.tip[i], data.site_xpos[0], rtol=0, atol=1e-12)
    assert post.constraint[0, 0] < 0 < post.constraint[1, 0] and post.constraint[2, 0] == 0.0


def test_hopper_contact_forces_are_mujocos():
    vec = mujoco_vector.RllabHopperVectorEnv(num_envs=3)
    vec.reset(seed=1)
    for _ in range(15):  # falling onto the floor: contacts
        vec.step(np.zeros((3, 3), dtype=np.float32))
    single = gym.make("RllabHopper-v5")
    single.reset(seed=1)
    model, data = single.unwrapped.model, single.unwrapped.data
    post = vec._post_step(None)
    for i in range(3):
        mujoco.mj_setState(model, data, vec._states[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        data.ctrl[:] = vec._controls[i]
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        assert data.ncon > 0
        np.testing.assert_allclose(post.constraint[i], data.qfrc_constraint, rtol=0, atol=1e-12)
        np.testing.assert_allclose(post.com[i], data.subtree_com[1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(post.com_velocity[i], data.subtree_linvel[1], rtol=0, atol=1e-12)


def test_disabled_autoreset_reset_mask_and_seeds():
    task = "RllabHopper-v5"
    vec = native(task, 3, autoreset_mode=AutoresetMode.DISABLED)
    single = gym.make(task)
    obs, _ = vec.reset(seed=[4, None, 9])
    np.testing.assert_allclose(obs[0], single.reset(seed=4)[0], rtol=0, atol=ATOL)
    np.testing.assert_allclose(obs[2], single.reset(seed=9)[0], rtol=0, atol=ATOL)
    for _ in range(60):
        obs, _, _, _, _ = vec.step(np.zeros((3, 3), dtype=np.float32))
    mask = np.array([True, False, True])
    restarted, _ = vec.reset(seed=[1, None, 2], options={"reset_mask": mask})
    np.testing.assert_array_equal(restarted[1], obs[1])
    np.testing.assert_allclose(restarted[0], single.reset(seed=1)[0], rtol=0, atol=ATOL)
    np.testing.assert_allclose(restarted[2], single.reset(seed=2)[0], rtol=0, atol=ATOL)
    # the same seed gives the same episodes; another seed other ones
    again = native(task, 3)
    np.testing.assert_array_equal(again.reset(seed=[4, 5, 9])[0][[0, 2]], vec.reset(seed=[4, 5, 9])[0][[0, 2]])
    assert not np.array_equal(again.reset(seed=11)[0], vec.reset(seed=4)[0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"threads": 0}, "threads"),
        ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mujoco_vector.RllabSwimmerVectorEnv(**kwargs)


def test_bad_resets_are_refused():
    vec = mujoco_vector.RllabHalfCheetahVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1])
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    with pytest.raises(ValueError, match="options"):
        vec.reset(options={"init_state": [0.0]})


def test_threads_and_pickling_give_the_same_trajectories():
    task = "RllabHopper-v5"
    one, two = native(task, 6, autoreset_mode="SameStep"), native(task, 6, autoreset_mode="SameStep", threads=2)
    np.testing.assert_array_equal(one.reset(seed=3)[0], two.reset(seed=3)[0])
    rng = np.random.default_rng(0)
    for step in range(40):
        actions = rng.uniform(-1, 1, (6, 3)).astype(np.float32)
        if step == 20:  # Ray ships environments pickled: the copy goes on exactly where the original was
            two = pickle.loads(pickle.dumps(two))
            assert two.unwrapped.threads == 2 and two.spec.id == task
        a, b = one.step(actions), two.step(actions)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
    one.close()
    two.close()


def test_rgb_array_frames_are_the_single_envs():
    vec = native("RllabInvertedDoublePendulum-v5", 2, render_mode="rgb_array")
    vec.reset(seed=5)
    vec.step(np.array([[0.5], [-0.5]], dtype=np.float32))
    frames = vec.render()
    single = gym.make("RllabInvertedDoublePendulum-v5", render_mode="rgb_array")
    single.reset(seed=6)  # the second sub-environment was seeded 5 + 1
    single.step(np.array([-0.5], dtype=np.float32))
    assert len(frames) == 2 and frames[1].shape == single.render().shape
    np.testing.assert_array_equal(frames[1], single.render())
    assert native("RllabSwimmer-v5", 1).render() is None  # no render_mode: a warning, no frame
    vec.close()


def test_make_vec_env_and_sb3_wrappers():
    for task in TASKS:
        assert native_vector_entry_point(task) is getattr(mujoco_vector, type(native(task, 1)).__name__)
    env = make_vec_env("RllabSwimmer-v5", n_envs=4, seed=0)
    assert isinstance(env, NativeVecEnv) and isinstance(env.vector_env.unwrapped, mujoco_vector.RllabSwimmerVectorEnv)
    with pytest.warns(UserWarning, match="already wrapped with a `Monitor`"):  # NativeVecEnv keeps Monitor's statistics
        monitored = VecMonitor(env)
    normalized = VecNormalize(monitored, norm_reward=False)
    obs = normalized.reset()
    assert obs.shape == (4, 13) and np.isfinite(obs).all()
    for _ in range(5):
        obs, rewards, dones, _ = normalized.step(np.zeros((4, 2), dtype=np.float32))
    assert obs.shape == (4, 13) and rewards.shape == (4,) and not dones.any()
    assert normalized.obs_rms.count > 5


def test_po2pe_on_one_native_env_learns_exactly_as_on_the_single_env():
    # with one sub-environment the batches are the single env's, step for step: the same curve to the last bit
    task, kwargs = "RllabInvertedDoublePendulum-v5", dict(n_episodes=10, delta=0.99, step_size=2.0, seed=4)
    single = PO2PE("LinearPolicy", gym.make(task), **kwargs)
    vectorised = PO2PE("LinearPolicy", make_vec_env(task, n_envs=1, vec_env_cls=NativeVecEnv), **kwargs)
    curves = []
    for model in (single, vectorised):
        returns = []
        model._on_batch = lambda batch, model=model, returns=returns: (  # type: ignore[method-assign]
            returns.append(batch.episode_rewards.copy()),
            type(model)._on_batch(model, batch),
        )
        model.learn(3000)
        curves.append(np.concatenate(returns))
    np.testing.assert_array_equal(curves[0], curves[1])
    np.testing.assert_array_equal(single._behavioural_parameters(), vectorised._behavioural_parameters())
    assert single.num_timesteps == vectorised.num_timesteps


def test_po2pe_on_several_native_envs_learns_exactly_as_on_a_dummy_vec_env_of_single_envs():
    # several sub-environments: the native env gives PO2PE the batches a DummyVecEnv of gym.make envs gives (same
    # seeds, the policy's noise drawn as one array in both), so any difference between n_envs = 1 and n_envs = N is
    # the collection's (which episodes make a batch), not the native env's
    task, kwargs = "RllabInvertedDoublePendulum-v5", dict(n_episodes=12, delta=0.99, step_size=2.0, seed=7)
    envs = [make_vec_env(task, n_envs=4, vec_env_cls=cls) for cls in (NativeVecEnv, DummyVecEnv)]
    assert isinstance(envs[0], NativeVecEnv) and isinstance(envs[1], DummyVecEnv)
    models = [PO2PE("LinearPolicy", env, **kwargs) for env in envs]
    curves = []
    for model in models:
        returns: list[np.ndarray] = []
        model._on_batch = lambda batch, model=model, returns=returns: (  # type: ignore[method-assign]
            returns.append(batch.episode_rewards.copy()),
            type(model)._on_batch(model, batch),
        )
        model.learn(4000)
        curves.append(np.concatenate(returns))
    assert len(curves[0]) >= 24  # at least two batches
    np.testing.assert_array_equal(curves[0], curves[1])
    np.testing.assert_array_equal(models[0]._behavioural_parameters(), models[1]._behavioural_parameters())
    assert models[0].num_timesteps == models[1].num_timesteps


def test_the_callers_actions_are_left_alone():
    vec = native("RllabInvertedDoublePendulum-v5", 4, autoreset_mode="SameStep")
    vec.reset(seed=0)
    actions = np.ones((4, 1))  # float64: the env could use it without a copy
    for _ in range(40):  # the pendulums fall and restart: a restart zeroes MuJoCo's controls, not these
        vec.step(actions)
    assert (actions == 1.0).all()


def test_sb3_renders_the_native_env_tiled():
    env = make_vec_env("RllabHalfCheetah-v5", n_envs=2, seed=0, env_kwargs={"render_mode": "rgb_array"})
    env.reset()
    frames = env.get_images()
    single = gym.make("RllabHalfCheetah-v5", render_mode="rgb_array")
    single.reset(seed=1)  # the second sub-environment
    np.testing.assert_array_equal(frames[1], single.render())
    from stable_baselines3.common.vec_env.base_vec_env import tile_images

    tiled = env.render(mode="rgb_array")  # SB3 tiles the frames of the sub-environments
    np.testing.assert_array_equal(tiled, tile_images(frames))
    env.close()
