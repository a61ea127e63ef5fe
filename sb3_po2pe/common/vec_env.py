"""A DummyVecEnv without the per-step deep copies of the info dicts and of the observation buffer."""

from typing import Any

import numpy as np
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
