"""
VecEnvs for fast collection: a DummyVecEnv without per-step deep copies, and a Gymnasium vector-env base for tasks
whose sub-environments advance together as numpy arrays (SB3 gets it through ``NativeVecEnv``).
"""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn


class ShallowInfoDummyVecEnv(DummyVecEnv):
    """
    SB3's :class:`~stable_baselines3.common.vec_env.DummyVecEnv`, except that ``step_wait`` returns a new
    list of the environments' own info dicts instead of a deep copy of them, and a plain array copy of
    the observation buffer (for non-dict observation spaces) instead of a deep copy of its dict.

    SB3 deep-copies the infos on every step in case an environment reuses one dict across steps; with
    Gymnasium's environments, which return a fresh dict per step, that copy is pure overhead (on MuJoCo's
    Swimmer it costs about as much as the physics step). PO²PE uses this class when it wraps a plain
    environment itself; a VecEnv passed by the user is used as it is.
    """

    def step_wait(self) -> VecEnvStepReturn:
        infos: list[dict[str, Any]] = []
        for env_idx in range(self.num_envs):
            obs, reward, terminated, truncated, info = self.envs[env_idx].step(self.actions[env_idx])
            self.buf_rews[env_idx] = reward
            done = terminated or truncated
            self.buf_dones[env_idx] = done
            info["TimeLimit.truncated"] = truncated and not terminated
            if done:
                info["terminal_observation"] = obs
                obs, self.reset_infos[env_idx] = self.envs[env_idx].reset()
            self._save_obs(env_idx, obs)
            infos.append(info)
        self.buf_infos = infos
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(infos)

    def _obs_from_buf(self) -> Any:
        if self.keys == [None]:
            return self.buf_obs[None].copy()  # type: ignore[index]
        return super()._obs_from_buf()


class NumpyVectorEnv(gym.vector.VectorEnv):
    """
    A Gymnasium :class:`~gymnasium.vector.VectorEnv` base for a task whose ``num_envs`` copies advance together as
    numpy arrays (one call per vector step), auto-resetting in the same step (``AutoresetMode.SAME_STEP``: the returned
    observation of an ended episode is the next episode's first, the last one is in ``infos["final_obs"]``), so that
    :class:`~sb3_po2pe.common.env_util.NativeVecEnv` (``sb3_po2pe.make_vec_env``) gives SB3 and PO²PE a VecEnv of it
    with ``terminal_observation``, ``TimeLimit.truncated`` and Monitor's ``episode`` statistics.

    Subclasses implement :meth:`_reset_envs` and :meth:`_step_envs`, drawing any randomness from ``self.np_random``,
    which ``reset(seed=s)`` re-creates from ``s`` (a list of seeds: from the first).

    :param num_envs: number of sub-environments
    :param observation_space: the observation space of one sub-environment
    :param action_space: the action space of one sub-environment
    :param max_episode_steps: episodes are truncated after this many steps (None: only the task ends them)
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self, num_envs: int, observation_space: spaces.Space, action_space: spaces.Space, max_episode_steps: int | None = None
    ):
        self.num_envs = int(num_envs)
        self.single_observation_space = observation_space
        self.single_action_space = action_space
        self.observation_space = batch_space(observation_space, self.num_envs)
        self.action_space = batch_space(action_space, self.num_envs)
        self.max_episode_steps = max_episode_steps
        self._episode_steps = np.zeros(self.num_envs, dtype=np.int64)

    def _reset_envs(self, indices: np.ndarray) -> np.ndarray:
        """Start new episodes in the sub-environments ``indices``; return their first observations."""
        raise NotImplementedError

    def _step_envs(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Advance every sub-environment by ``actions`` (shaped ``(num_envs, *action_space.shape)``); return new arrays
        ``(observations, rewards, terminated)`` (the observations of ended episodes are then replaced in place).
        """
        raise NotImplementedError

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        first = seed[0] if isinstance(seed, list) else seed
        if first is not None:
            self._np_random, self._np_random_seed = seeding.np_random(first)
        self._episode_steps[:] = 0
        return self._reset_envs(np.arange(self.num_envs)), {}

    def step(self, actions: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, rewards, terminated = self._step_envs(actions)
        self._episode_steps += 1
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = ~terminated & (self._episode_steps >= self.max_episode_steps)
        done = terminated | truncated
        infos: dict[str, Any] = {}
        if done.any():
            ended = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_obs[ended] = list(obs[ended].copy())
            infos = {"final_obs": final_obs, "_final_obs": done, "final_info": {}, "_final_info": done.copy()}
            obs[ended] = self._reset_envs(ended)
            self._episode_steps[ended] = 0
        return obs, rewards, terminated, truncated, infos
