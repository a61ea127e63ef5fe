"""
The RL Zoo's training environments through :func:`sb3_po2pe.make_vec_env`.

The zoo's ``ExperimentManager.create_envs`` builds every training and evaluation environment with SB3's
``make_vec_env`` and a ``DummyVecEnv`` (or a ``SubprocVecEnv`` with ``--vec-env subproc``). After :func:`install`,
with the default ``--vec-env dummy``:

* ``n_envs > 1`` on a task with a native vectorised implementation (``RllabCartPole-v0``) gives a
  :class:`~sb3_po2pe.common.env_util.NativeVecEnv`, its episodes logged to ``<log folder>/0.monitor.csv``;
* anything else gives the zoo's own environments (its ``Monitor`` files included) in a
  :class:`~sb3_po2pe.common.vec_env.ShallowInfoDummyVecEnv`, the VecEnv ``learn()`` builds for a plain environment,
  which does not deep-copy the infos at every step as SB3's ``DummyVecEnv`` does.

``--vec-env subproc``, environment wrappers and VecEnv keyword arguments keep the zoo's behaviour (wrappers and
``--vec-env-kwargs`` rule out the native vector env). Everything after the environments are made (``VecNormalize``,
frame stacking, ...) is the zoo's.
"""

import contextvars
import functools
from typing import Any, Callable

from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_po2pe.common.env_util import make_vec_env, native_vector_entry_point
from sb3_po2pe.common.vec_env import ShallowInfoDummyVecEnv

#: the Gymnasium id of the environments ``ExperimentManager.create_envs`` is making (None outside of it)
_ENV_ID: contextvars.ContextVar[str | None] = contextvars.ContextVar("sb3_po2pe_zoo_env_id", default=None)


def zoo_make_vec_env(env_id: Any, n_envs: int = 1, **kwargs: Any) -> VecEnv:
    """
    What ``rl_zoo3.exp_manager`` calls ``make_vec_env`` after :func:`install`: SB3's ``make_vec_env`` arguments, used
    as described in the module docstring when called from ``ExperimentManager.create_envs``.

    :param env_id: the zoo's environment constructor
    :param n_envs: number of environments
    :param kwargs: the other arguments of SB3's ``make_vec_env``
    :return: the vectorised environment
    """
    gym_id = _ENV_ID.get()
    if gym_id is None or kwargs.get("vec_env_cls") not in (None, DummyVecEnv):
        return sb3_make_vec_env(env_id, n_envs=n_envs, **kwargs)
    monitor_kwargs = kwargs.get("monitor_kwargs") or {}
    native = (
        n_envs > 1
        and native_vector_entry_point(gym_id) is not None
        and kwargs.get("wrapper_class") is None
        and not kwargs.get("vec_env_kwargs")
        and set(monitor_kwargs) <= {"info_keywords"}
    )
    if native:
        return make_vec_env(gym_id, n_envs=n_envs, **{**kwargs, "vec_env_cls": None})
    return sb3_make_vec_env(env_id, n_envs=n_envs, **{**kwargs, "vec_env_cls": ShallowInfoDummyVecEnv})


def _with_env_id(create_envs: Callable[..., VecEnv]) -> Callable[..., VecEnv]:
    @functools.wraps(create_envs)
    def wrapped(self: Any, *args: Any, **kwargs: Any) -> VecEnv:
        token = _ENV_ID.set(self.env_name.gym_id)
        try:
            return create_envs(self, *args, **kwargs)
        finally:
            _ENV_ID.reset(token)

    wrapped.__wrapped_by_sb3_po2pe__ = True  # type: ignore[attr-defined]
    return wrapped


def install() -> None:
    """Make the zoo's ``ExperimentManager`` create its environments as the module docstring says (idempotent)."""
    import rl_zoo3.exp_manager

    manager = rl_zoo3.exp_manager.ExperimentManager
    if not getattr(manager.create_envs, "__wrapped_by_sb3_po2pe__", False):
        manager.create_envs = _with_env_id(manager.create_envs)  # type: ignore[method-assign]
    rl_zoo3.exp_manager.make_vec_env = zoo_make_vec_env  # type: ignore[assignment]


def is_installed() -> bool:
    """:return: whether :func:`install` is in effect"""
    import rl_zoo3.exp_manager

    manager = rl_zoo3.exp_manager.ExperimentManager
    return rl_zoo3.exp_manager.make_vec_env is zoo_make_vec_env and getattr(
        manager.create_envs, "__wrapped_by_sb3_po2pe__", False
    )
