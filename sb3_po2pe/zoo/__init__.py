"""
PO²PE and POIS in the RL Zoo (rl_zoo3).

``python -m sb3_po2pe.zoo train --algo po2pe --env RllabCartPole-v0`` runs the zoo's own ``train``
with PO²PE registered and the package's hyper-parameters (``zoo_hyperparams/po2pe.yml``); ``--algo pois``
does the same for POIS (``zoo_hyperparams/pois.yml``); ``enjoy``,
``record_video`` and the zoo's plotting scripts work the same way (see :mod:`sb3_po2pe.zoo.cli` and
``docs/zoo.md``). To use the zoo from Python, call :func:`register` before its scripts parse their
arguments.

This package needs the ``zoo`` extra (``pip install sb3-po2pe[zoo]``); importing it does not import
``rl_zoo3`` yet, so that models whose policy lives here (:mod:`sb3_po2pe.zoo.policies`) load without it.
"""

from sb3_po2pe.zoo.paths import conf_file, hyperparams_dir
from sb3_po2pe.zoo.registration import ALGO_NAME, ALGO_NAMES, is_registered, register

__all__ = ["ALGO_NAME", "ALGO_NAMES", "conf_file", "hyperparams_dir", "is_registered", "register"]
