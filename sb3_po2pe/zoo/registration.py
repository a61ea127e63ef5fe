"""Make the RL Zoo (rl_zoo3) know PO²PE: algorithm table, Optuna sampler and converter."""

import importlib
from typing import Any

#: The name of PO²PE in the zoo (``--algo po2pe``, ``logs/po2pe/``).
ALGO_NAME = "po2pe"

# zoo modules that bind the shared tables by name at import time
_ALGO_TABLE_MODULES = ("rl_zoo3.utils", "rl_zoo3", "rl_zoo3.exp_manager", "rl_zoo3.train", "rl_zoo3.enjoy")
_HYPERPARAMS_TABLE_MODULES = ("rl_zoo3.hyperparams_opt", "rl_zoo3.exp_manager")


def _add(table: dict[str, Any], value: Any) -> None:
    if table.get(ALGO_NAME) is not value:
        table[ALGO_NAME] = value


def register() -> None:
    """
    Register PO²PE with the RL Zoo, in place, so that its ``train``, ``enjoy`` and ``record_video``
    accept ``--algo po2pe``.

    The zoo has no plug-in hook: ``rl_zoo3.utils.ALGOS`` is a dict that ``rl_zoo3``, ``rl_zoo3.train``,
    ``rl_zoo3.exp_manager`` and ``rl_zoo3.enjoy`` import by name, and ``--algo`` takes its choices from
    it when the arguments are parsed. Adding ``"po2pe"`` to that same dict object before a script
    parses its arguments is enough; every module that holds the table is updated, should one ever hold
    a copy. ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER`` get
    :func:`~sb3_po2pe.zoo.hyperparams_opt.sample_po2pe_params` and
    :func:`~sb3_po2pe.zoo.hyperparams_opt.convert_po2pe_params`.

    Importing :mod:`sb3_po2pe` here also registers the package's Gymnasium tasks (``RllabCartPole-v0``
    and the others) before the zoo looks an environment up, and the zoo's training environments are then made
    by :func:`sb3_po2pe.make_vec_env` (:mod:`sb3_po2pe.zoo.env_creation`). Calling this function twice is harmless.
    """
    import sb3_po2pe  # noqa: F401  (registers the package's Gymnasium tasks)
    from sb3_po2pe.zoo import env_creation

    env_creation.install()
    from sb3_po2pe import PO2PE
    from sb3_po2pe.zoo.hyperparams_opt import convert_po2pe_params, sample_po2pe_params

    for name in _ALGO_TABLE_MODULES:
        module = importlib.import_module(name)
        table = getattr(module, "ALGOS", None)
        if isinstance(table, dict):
            _add(table, PO2PE)
    for name in _HYPERPARAMS_TABLE_MODULES:
        module = importlib.import_module(name)
        for attribute, function in (
            ("HYPERPARAMS_SAMPLER", sample_po2pe_params),
            ("HYPERPARAMS_CONVERTER", convert_po2pe_params),
        ):
            table = getattr(module, attribute, None)
            if isinstance(table, dict):
                _add(table, function)


def is_registered() -> bool:
    """
    :return: whether every zoo table that the scripts read knows PO²PE
    """
    import rl_zoo3.exp_manager
    import rl_zoo3.hyperparams_opt
    import rl_zoo3.train
    import rl_zoo3.utils

    return (
        ALGO_NAME in rl_zoo3.utils.ALGOS
        and ALGO_NAME in rl_zoo3.train.ALGOS
        and ALGO_NAME in rl_zoo3.exp_manager.ALGOS
        and ALGO_NAME in rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER
        and ALGO_NAME in rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER
    )
