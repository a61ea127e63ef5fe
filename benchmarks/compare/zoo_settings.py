"""
The package's zoo hyper-parameter files (``zoo_hyperparams/*.yml``), read the way the RL Zoo reads them.

The zoo files are the single source of truth of every benchmark: an entry is looked up, pre-processed
(``policy_kwargs`` strings evaluated, ``env_kwargs`` and ``normalize`` taken out, callbacks such as
``StopTrainingOnMaxIterations`` built) and turned into a model by ``rl_zoo3``'s own
:class:`~rl_zoo3.exp_manager.ExperimentManager`, so a benchmark run is the run that
``python -m sb3_po2pe.zoo train --algo <algo> --env <id> -conf <file>`` makes. This module holds the few helpers
around it: reading an entry as data, changing its budget, and the PO²PE settings of ``benchmarks/thesis_curves.py``.
"""

import argparse
import contextlib
import copy
import io
import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

#: the callback of the package's zoo files that ends a run after the thesis's number of iterations
STOP_CALLBACK = "sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations"
#: sub-environments of a task's native vector env in a run of an episodic algorithm (at most one per episode of a
#: batch): 20 where episodes end early (the double pendulum, the Hopper: fewer environments than episodes discard
#: fewer steps), 100 where every episode lasts the horizon (the Swimmer, the Half-Cheetah: nothing is discarded) or a
#: step costs next to nothing (the Cartpole, whose cost is the collection's per vector step); benchmarks/RESULTS.md
NATIVE_ENVS = 20
NATIVE_ENVS_BY_TASK = {"RllabCartPole-v0": 100, "RllabSwimmer-v5": 100, "RllabHalfCheetah-v5": 100}
#: at most this many sub-environments for a fixed-rollout algorithm (TRPO, PPO: an entry with ``n_steps``) ...
FIXED_ROLLOUT_MAX_ENVS = 10
#: ... each of which steps at least this many steps a rollout (``n_steps`` is per environment: the rollout of
#: ``n_steps`` steps of one env becomes ``n_envs`` fragments of ``n_steps / n_envs``, the same number of samples an
#: update; fragments shorter than this would cut GAE's credit assignment more than the one env's rollout does)
FIXED_ROLLOUT_MIN_STEPS = 128


def zoo_file(name: str) -> Path:
    """
    Path of one of the package's zoo files.

    :param name: file name with or without ``.yml`` (``"po2pe"``, ``"trpo_modern.yml"``)
    :return: its path
    :raises ValueError: when the package has no such file
    """
    from sb3_po2pe.zoo import conf_file, hyperparams_dir

    path = conf_file(name)
    if path is None:
        available = sorted(p.name for p in hyperparams_dir().glob("*.yml"))
        raise ValueError(f"zoo file: {name!r} is not in zoo_hyperparams/; accepted: {available}")
    return path


def experiment_manager(
    algo: str,
    env_id: str,
    conf_file: str | os.PathLike,
    *,
    log_folder: str | os.PathLike | None = None,
    seed: int = 0,
    n_timesteps: int = 0,
) -> Any:
    """
    The zoo's :class:`~rl_zoo3.exp_manager.ExperimentManager` for one entry, as ``train`` builds it, without
    evaluation callbacks, checkpoints or tensorboard.

    :param algo: the zoo's algorithm name (``po2pe``, ``trpo``, ``ars``, ...)
    :param env_id: the task, the key of the entry
    :param conf_file: the zoo file
    :param log_folder: where ``setup_experiment`` writes the run (default: a folder that is never created)
    :param seed: the run's seed
    :param n_timesteps: the zoo's ``-n`` (0: the entry's ``n_timesteps``)
    :return: the experiment manager
    """
    from rl_zoo3.exp_manager import ExperimentManager

    import sb3_po2pe  # noqa: F401  (registers the package's tasks)

    folder = log_folder if log_folder is not None else os.path.join(tempfile.gettempdir(), "sb3_po2pe_unused")
    return ExperimentManager(
        argparse.Namespace(),
        algo,
        env_id,
        str(folder),
        n_timesteps=int(n_timesteps),
        eval_freq=-1,
        save_freq=-1,
        seed=int(seed),
        log_interval=-1,
        verbose=0,
        device="cpu",
        config=str(conf_file),
    )


def read_entry(algo: str, env_id: str, conf_file: str | os.PathLike) -> dict[str, Any]:
    """
    The raw entry (as written in the file) that the zoo uses for ``env_id``: the entry of that key, else
    ``default``.

    :param algo: the zoo's algorithm name
    :param env_id: the task
    :param conf_file: the zoo file
    :return: a copy of the entry
    :raises ValueError: when the file has neither
    """
    manager = experiment_manager(algo, env_id, conf_file)
    with contextlib.redirect_stdout(io.StringIO()):  # the zoo prints the hyper-parameters it read
        entry, _ = manager.read_hyperparameters()
    return copy.deepcopy(dict(entry))


def thesis_settings(
    env_id: str, conf_file: str | os.PathLike | None = None, algo: str = "po2pe"
) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """
    The policy, the model's keyword arguments and the env keyword arguments of a PO²PE (or POIS) zoo entry, pre-processed
    by the zoo (``policy_kwargs`` evaluated; ``n_timesteps``, ``n_envs``, ``callback``, ``env_kwargs``,
    ``normalize`` and wrappers taken out).

    :param env_id: the task
    :param conf_file: the zoo file (default: ``zoo_hyperparams/<algo>.yml``)
    :param algo: the zoo's name of the algorithm, ``po2pe`` or ``pois``
    :return: ``(policy, kwargs, env_kwargs)``
    """
    path = conf_file if conf_file is not None else zoo_file(f"{algo}.yml")
    with open(path) as file_handler:
        entries = yaml.safe_load(file_handler) or {}
    if env_id not in entries:
        raise ValueError(f"env: {env_id!r} has no entry in {path}; entries: {sorted(entries)}")
    manager = experiment_manager(algo, env_id, path)
    with contextlib.redirect_stdout(io.StringIO()):
        entry, _ = manager.read_hyperparameters()
        kwargs, _, _, _ = manager._preprocess_hyperparams(entry)  # the zoo's own pre-processing
    policy = kwargs.pop("policy", "LinearPolicy")
    return policy, kwargs, dict(manager.env_kwargs or {})


def stop_iterations(entry: dict[str, Any]) -> int | None:
    """
    :param entry: a raw zoo entry
    :return: ``max_iterations`` of its ``StopTrainingOnMaxIterations`` callback, None without one
    """
    for item in _callbacks(entry):
        if isinstance(item, dict) and STOP_CALLBACK in item:
            return int((item[STOP_CALLBACK] or {})["max_iterations"])
    return None


def _callbacks(entry: dict[str, Any]) -> list[Any]:
    callbacks = entry.get("callback")
    if callbacks is None:
        return []
    return list(callbacks) if isinstance(callbacks, list) else [callbacks]


def with_budget(entry: dict[str, Any], *, n_timesteps: int, max_iterations: int | None) -> dict[str, Any]:
    """
    A copy of a raw entry with another budget: ``n_timesteps`` and the ``StopTrainingOnMaxIterations``
    callback (replaced, added, or, with ``max_iterations=None``, removed). The entry's other callbacks stay.

    :param entry: a raw zoo entry
    :param n_timesteps: the new ``n_timesteps``
    :param max_iterations: the new iteration limit (None: no limit)
    :return: the new entry
    """
    new = copy.deepcopy(entry)
    others = [item for item in _callbacks(new) if not (isinstance(item, dict) and STOP_CALLBACK in item)]
    if max_iterations is not None:
        others.append({STOP_CALLBACK: {"max_iterations": int(max_iterations)}})
    if others:
        new["callback"] = others
    else:
        new.pop("callback", None)
    new["n_timesteps"] = int(n_timesteps)
    return new


def on_native_envs(entry: dict[str, Any], task: str, episodic: bool = True) -> dict[str, Any]:
    """
    A copy of an entry that runs on the task's native vector env, where the task has one
    (:func:`sb3_po2pe.common.env_util.native_vector_entry_point`) and the zoo would use it (no ``env_wrapper``); the
    entry itself otherwise.

    - An episodic entry (one with ``n_episodes``: PO²PE's, POIS's, ``trpo_episodes``'s), with ``episodic``:
      ``n_envs = min(n_episodes, NATIVE_ENVS_BY_TASK.get(task, NATIVE_ENVS))``. The batches are the same in
      distribution (each holds the first ``n`` episodes to begin); the steps of the episodes begun after those are
      discarded, and counted. Without ``episodic`` (the equal-steps studies, where those discarded steps would count
      against the algorithm: ``po2pe_fast`` reached 4500 on the Cartpole after 496k steps on 5 environments against
      120k on one, 2 seeds; per iteration no difference was detected over 150 iterations and 20 seeds,
      docs/beyond-the-thesis.md): unchanged, one environment.
    - A fixed-rollout entry of one environment (``n_steps``: TRPO's, PPO's): ``n_envs = k`` of
      :func:`fixed_rollout_envs` and ``n_steps / k`` steps each, the same samples an update.
    - An ARS entry (``n_delta``) of one environment: ``n_envs = 2 n_delta n_eval_episodes``, one sub-environment
      per episode of the candidates' evaluation (:class:`~sb3_po2pe.vector_ars.VectorARS` evaluates them side by
      side; sb3-contrib's one-after-the-other evaluation up to the rounding of the policy's output, so the same in
      distribution).
    - Anything else (an entry that sets ``n_envs`` > 1 itself): unchanged.

    :param entry: a raw zoo entry
    :param task: the task
    :return: the entry
    """
    from sb3_po2pe.common.env_util import native_vector_entry_point

    if entry.get("env_wrapper") or native_vector_entry_point(task) is None:
        return entry
    if "n_episodes" in entry:
        if not episodic:
            return entry
        new = copy.deepcopy(entry)
        new["n_envs"] = max(1, min(int(entry["n_episodes"]), NATIVE_ENVS_BY_TASK.get(task, NATIVE_ENVS)))
        return new
    if "n_delta" in entry and int(entry.get("n_envs", 1)) == 1:
        new = copy.deepcopy(entry)
        new["n_envs"] = 2 * int(entry["n_delta"]) * int(entry.get("n_eval_episodes", 1))
        return new
    if "n_steps" in entry and int(entry.get("n_envs", 1)) == 1:
        n_envs = fixed_rollout_envs(int(entry["n_steps"]))
        if n_envs > 1:
            new = copy.deepcopy(entry)
            new["n_envs"], new["n_steps"] = n_envs, int(entry["n_steps"]) // n_envs
            return new
    return entry


def fixed_rollout_envs(n_steps: int) -> int:
    """
    The number of sub-environments that a fixed-rollout entry of one environment and ``n_steps`` steps a rollout gets
    on a native vector env: the largest ``k <= FIXED_ROLLOUT_MAX_ENVS`` that divides ``n_steps`` with
    ``n_steps / k >= FIXED_ROLLOUT_MIN_STEPS`` (1 when there is none). The rollout keeps its ``n_steps`` samples, so
    the updates, their batches and their number at a step budget stay the entry's; what changes is that the rollout
    is made of ``k`` fragments, each ended by a bootstrap on the critic (as one env's rollout is at its end).

    :param n_steps: the entry's ``n_steps`` with one environment
    :return: the number of sub-environments
    """
    if n_steps < 1:
        raise ValueError(f"n_steps: {n_steps} must be a positive integer")
    ks = range(1, FIXED_ROLLOUT_MAX_ENVS + 1)
    return max((k for k in ks if n_steps % k == 0 and n_steps // k >= FIXED_ROLLOUT_MIN_STEPS), default=1)
