"""
The algorithms of the comparisons and how each is built from its zoo file.

Every algorithm is a zoo algorithm (``--algo``) with one of the package's zoo files (``-conf``): the run is the
zoo's ``train`` with that file (:mod:`benchmarks.compare.training`). An algorithm whose class or file does not exist
yet (POIS before it lands, ``po2pe_fast`` before its file exists) is listed as unavailable with the reason, and
becomes available the moment both exist.
"""

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.compare import zoo_settings
from sb3_po2pe.common.validation import check_choice


@dataclass(frozen=True)
class Algorithm:
    """
    One column of the comparisons.

    :param name: the name in studies, tables and figures (``--algos``)
    :param zoo_algo: the zoo's ``--algo``
    :param conf_name: its zoo file in ``zoo_hyperparams/``
    :param model_class: ``module:Class`` of the model, for the availability check
    :param label: the legend of the figures
    :param description: one line for ``list`` and the docs
    :param smoke_overrides: entry values of the ``smoke`` budget (small batches, so that a run takes seconds)
    """

    name: str
    zoo_algo: str
    conf_name: str
    model_class: str
    label: str
    description: str
    smoke_overrides: dict[str, Any] = field(default_factory=dict)


ALGORITHMS: dict[str, Algorithm] = {
    algorithm.name: algorithm
    for algorithm in (
        Algorithm(
            "po2pe",
            "po2pe",
            "po2pe.yml",
            "sb3_po2pe:PO2PE",
            "PO²PE",
            "PO²PE, the thesis's tables (Appendix B)",
            {"n_episodes": 5},
        ),
        Algorithm(
            "pois",
            "pois",
            "pois.yml",
            "sb3_po2pe:POIS",
            "POIS",
            "POIS (fixed std), the thesis's tables",
            {"n_episodes": 5},
        ),
        Algorithm(
            "trpo",
            "trpo",
            "trpo.yml",
            "sb3_contrib:TRPO",
            "TRPO (n x 500 steps)",
            "sb3-contrib TRPO with the thesis's tables but fixed rollouts of n x 500 steps, gamma = lambda = 1, fixed-std "
            "linear actor (the thesis's batches only when every episode lasts the horizon; see trpo_episodes)",
            {"n_steps": 500, "batch_size": 100},
        ),
        Algorithm(
            "trpo_modern",
            "trpo",
            "trpo_modern.yml",
            "sb3_contrib:TRPO",
            "TRPO (modern)",
            "sb3-contrib TRPO, modern settings: n_steps 5000, gamma 0.99, GAE 0.95, fixed-std linear actor",
            {"n_steps": 500, "batch_size": 100},
        ),
        Algorithm(
            "ars",
            "ars_vector",
            "ars.yml",
            "sb3_po2pe.vector_ars:VectorARS",
            "ARS",
            "sb3-contrib ARS, linear policy, n_delta 2 (Swimmer 1), delta_std 0.02, lr 0.02; its candidates evaluated "
            "side by side on the task's vector env (VectorARS)",
        ),
        Algorithm(
            "po2pe_fast",
            "po2pe",
            "po2pe_fast.yml",
            "sb3_po2pe:PO2PE",
            "PO²PE (fast)",
            "PO²PE with the settings of zoo_hyperparams/po2pe_fast.yml (beyond the thesis)",
            {"n_episodes": 5},
        ),
        Algorithm(
            "trpo_episodes",
            "trpo_episodes",
            "trpo_episodes.yml",
            "sb3_po2pe.episodic_trpo:EpisodicTRPO",
            "TRPO (thesis)",
            "sb3-contrib TRPO on batches of n complete episodes (EpisodicTRPO), the thesis's TRPO column: gamma = lambda "
            "= 1, fixed-std linear actor, the tables' Max KL",
            {"n_episodes": 5},
        ),
        Algorithm(
            "ppo",
            "ppo",
            "ppo.yml",
            "stable_baselines3:PPO",
            "PPO",
            "SB3 PPO, the RL Zoo's tuned entry of the nearest task, fixed-std linear actor, MLP critic [64, 64], no "
            "normalisation",
            {"n_steps": 256, "batch_size": 64},
        ),
    )
}


def get(name: str) -> Algorithm:
    """
    :param name: an algorithm's name
    :return: the algorithm
    :raises ValueError: for an unknown name
    """
    check_choice("algorithm", name, sorted(ALGORITHMS))
    return ALGORITHMS[name]


def _import(target: str) -> Any:
    module_name, attribute = target.split(":")
    return getattr(importlib.import_module(module_name), attribute)


def unavailable_reason(name: str, task: str | None = None, conf_name: str | None = None) -> str | None:
    """
    Why an algorithm cannot run (yet), if it cannot.

    :param name: the algorithm
    :param task: a task its zoo file must have an entry for (None: no check)
    :param conf_name: another zoo file than the algorithm's own (a study's setting)
    :return: None when it can run, else a sentence naming what is missing
    """
    algorithm = get(name)
    try:
        _import(algorithm.model_class)
    except (ImportError, AttributeError):
        return f"{name}: {algorithm.model_class.replace(':', '.')} does not exist (yet) in this installation"
    conf = conf_name or algorithm.conf_name
    try:
        path = zoo_settings.zoo_file(conf)
    except ValueError:
        return f"{name}: zoo_hyperparams/{conf} does not exist (yet)"
    if task is not None:
        import yaml

        with open(path) as file_handler:
            entries = yaml.safe_load(file_handler) or {}
        if task not in entries:
            return f"{name}: zoo_hyperparams/{conf} has no entry for {task}"
    return None


def conf_path(name: str, conf_name: str | None = None) -> Path:
    """
    :param name: the algorithm
    :param conf_name: another zoo file than the algorithm's own
    :return: the path of the zoo file the algorithm's runs use
    """
    return zoo_settings.zoo_file(conf_name or get(name).conf_name)


def register_with_zoo(zoo_algo: str) -> None:
    """
    Make the zoo know ``zoo_algo``: the package's algorithms (PO²PE, POIS, EpisodicTRPO as ``trpo_episodes``,
    VectorARS as ``ars_vector``) through :func:`sb3_po2pe.zoo.register`, the others are the zoo's own.

    :param zoo_algo: the zoo's algorithm name
    :raises ValueError: when the zoo does not know the name even then
    """
    from rl_zoo3.utils import ALGOS

    from sb3_po2pe.zoo import register

    register()
    check_choice("zoo algorithm", zoo_algo, sorted(ALGOS))
