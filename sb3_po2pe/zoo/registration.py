"""Make the RL Zoo (rl_zoo3) know the package's algorithms: algorithm table, Optuna samplers and converters."""

import importlib
from typing import Any

#: The name of PO²PE in the zoo (``--algo po2pe``, ``logs/po2pe/``).
ALGO_NAME = "po2pe"
#: The names of all the package's algorithms in the zoo (``--algo po2pe``, ``--algo pois``, ``--algo trpo_episodes``:
#: sb3-contrib's TRPO on batches of n complete episodes, :class:`~sb3_po2pe.episodic_trpo.EpisodicTRPO`; ``--algo
#: ars_vector``: sb3-contrib's ARS with its candidates evaluated side by side on one vector env,
#: :class:`~sb3_po2pe.vector_ars.VectorARS`, which takes the zoo's ARS samplers).
ALGO_NAMES = ("po2pe", "pois", "trpo_episodes", "ars_vector")

# zoo modules that bind the shared tables by name at import time
_ALGO_TABLE_MODULES = ("rl_zoo3.utils", "rl_zoo3", "rl_zoo3.exp_manager", "rl_zoo3.train", "rl_zoo3.enjoy")
_HYPERPARAMS_TABLE_MODULES = ("rl_zoo3.hyperparams_opt", "rl_zoo3.exp_manager")


def _entries() -> dict[str, dict[str, Any]]:
    """For every algorithm name: its class, Optuna sampler and converter, keyed by the zoo table they go into."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    from sb3_po2pe import PO2PE, POIS
    from sb3_po2pe.episodic_trpo import EpisodicTRPO
    from sb3_po2pe.vector_ars import VectorARS
    from sb3_po2pe.zoo import hyperparams_opt as opt

    return {
        "po2pe": {
            "ALGOS": PO2PE,
            "HYPERPARAMS_SAMPLER": opt.sample_po2pe_params,
            "HYPERPARAMS_CONVERTER": opt.convert_po2pe_params,
        },
        "pois": {
            "ALGOS": POIS,
            "HYPERPARAMS_SAMPLER": opt.sample_pois_params,
            "HYPERPARAMS_CONVERTER": opt.convert_pois_params,
        },
        "trpo_episodes": {
            "ALGOS": EpisodicTRPO,
            "HYPERPARAMS_SAMPLER": opt.sample_trpo_episodes_params,
            "HYPERPARAMS_CONVERTER": opt.convert_trpo_episodes_params,
        },
        "ars_vector": {
            "ALGOS": VectorARS,
            "HYPERPARAMS_SAMPLER": HYPERPARAMS_SAMPLER["ars"],
            "HYPERPARAMS_CONVERTER": HYPERPARAMS_CONVERTER["ars"],
        },
    }


def _add(table: dict[str, Any], name: str, value: Any) -> None:
    if table.get(name) is not value:
        table[name] = value


def _tables(modules: tuple[str, ...], attribute: str) -> list[dict[str, Any]]:
    tables = []
    for module_name in modules:
        table = getattr(importlib.import_module(module_name), attribute, None)
        if isinstance(table, dict):
            tables.append(table)
    return tables


def register() -> None:
    """
    Register the package's algorithms (PO²PE, POIS, EpisodicTRPO, VectorARS) with the RL Zoo, in place, so that its
    ``train``, ``enjoy`` and ``record_video`` accept ``--algo po2pe``, ``--algo pois``, ``--algo trpo_episodes`` and
    ``--algo ars_vector``.

    The zoo has no plug-in hook: ``rl_zoo3.utils.ALGOS`` is a dict that ``rl_zoo3``, ``rl_zoo3.train``,
    ``rl_zoo3.exp_manager`` and ``rl_zoo3.enjoy`` import by name, and ``--algo`` takes its choices from
    it when the arguments are parsed. Adding the names to that same dict object before a script
    parses its arguments is enough; every module that holds the table is updated, should one ever hold
    a copy. ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER`` get the samplers and
    converters of :mod:`sb3_po2pe.zoo.hyperparams_opt`.

    Importing :mod:`sb3_po2pe` here also registers the package's Gymnasium tasks (``RllabCartPole-v0``
    and the others) before the zoo looks an environment up, and the zoo's training environments are then made
    by :func:`sb3_po2pe.make_vec_env` (:mod:`sb3_po2pe.zoo.env_creation`). Calling this function twice is harmless.
    """
    import sb3_po2pe  # noqa: F401  (registers the package's Gymnasium tasks)
    from sb3_po2pe.zoo import env_creation, hyperparams_opt

    env_creation.install()
    hyperparams_opt.install()
    entries = _entries()
    for attribute, modules in (
        ("ALGOS", _ALGO_TABLE_MODULES),
        ("HYPERPARAMS_SAMPLER", _HYPERPARAMS_TABLE_MODULES),
        ("HYPERPARAMS_CONVERTER", _HYPERPARAMS_TABLE_MODULES),
    ):
        for table in _tables(modules, attribute):
            for name, entry in entries.items():
                _add(table, name, entry[attribute])


def is_registered(names: tuple[str, ...] = ALGO_NAMES) -> bool:
    """
    :param names: the algorithm names to look for (default: all of the package's)
    :return: whether every zoo table that the scripts read knows these algorithms
    """
    import rl_zoo3.exp_manager
    import rl_zoo3.hyperparams_opt
    import rl_zoo3.train
    import rl_zoo3.utils

    tables: list[dict[str, Any]] = [
        rl_zoo3.utils.ALGOS,
        rl_zoo3.train.ALGOS,
        rl_zoo3.exp_manager.ALGOS,
        rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER,
        rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER,
    ]
    return all(name in table for name in names for table in tables)
