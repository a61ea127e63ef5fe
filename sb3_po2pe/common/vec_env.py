"""
VecEnvs for fast collection: a DummyVecEnv without per-step deep copies, and a base class for tasks whose
sub-environments advance together as numpy arrays.
"""

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn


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


class ArrayVecEnv(VecEnv):
    """
    An SB3 VecEnv for a task whose ``num_envs`` copies advance together as numpy arrays: one call per vector
    step, not one per environment. It behaves like SB3's ``DummyVecEnv`` of ``Monitor``-wrapped environments:
    an environment whose episode ends is reset in the same step, the returned observation is the new episode's
    first one, and its info holds ``terminal_observation``, ``TimeLimit.truncated`` and Monitor's ``episode``
    statistics (``r``, ``l``, ``t``); the other infos are empty. Rewards are returned as float32, as SB3's VecEnvs
    store them.

    Subclasses implement :meth:`_reset_envs` and :meth:`_step_envs`, drawing any randomness from
    ``self.np_random``, which ``seed(s)`` re-creates from ``s`` at the next :meth:`reset`.

    :param num_envs: number of environments
    :param observation_space: the observation space of one environment
    :param action_space: the action space of one environment
    :param max_episode_steps: episodes are truncated after this many steps (None: only the task ends them)
    """

    render_mode = None
    spec = None

    def __init__(
        self, num_envs: int, observation_space: spaces.Space, action_space: spaces.Space, max_episode_steps: int | None = None
    ):
        self.max_episode_steps = max_episode_steps
        self.np_random = np.random.default_rng()
        super().__init__(num_envs, observation_space, action_space)
        self._episode_returns = np.zeros(num_envs)
        self._episode_lengths = np.zeros(num_envs, dtype=np.int64)
        self._actions = np.zeros((num_envs, *(action_space.shape or ())))
        self._start_time = time.time()

    def _reset_envs(self, indices: np.ndarray) -> np.ndarray:
        """Start new episodes in the environments ``indices``; return their first observations."""
        raise NotImplementedError

    def _step_envs(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Advance every environment by ``actions`` (shaped ``(num_envs, *action_space.shape)``); return new arrays
        ``(observations, rewards, terminated)`` (the observations of ended episodes are then replaced in place).
        """
        raise NotImplementedError

    def reset(self) -> VecEnvObs:
        if self._seeds[0] is not None:
            self.np_random = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        return self._reset_envs(np.arange(self.num_envs))

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated = self._step_envs(self._actions)
        self._episode_returns += rewards
        self._episode_lengths += 1
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = ~terminated & (self._episode_lengths >= self.max_episode_steps)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if np.count_nonzero(dones):
            ended = np.flatnonzero(dones)
            elapsed = round(time.time() - self._start_time, 6)
            for i in ended.tolist():
                infos[i] = {
                    "terminal_observation": obs[i].copy(),
                    "TimeLimit.truncated": bool(truncated[i]),
                    "episode": {
                        "r": round(float(self._episode_returns[i]), 6),
                        "l": int(self._episode_lengths[i]),
                        "t": elapsed,
                    },
                }
            obs[ended] = self._reset_envs(ended)
            self._episode_returns[ended] = 0.0
            self._episode_lengths[ended] = 0
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Calls the method once (the environments share this object) and returns its result for every index."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
