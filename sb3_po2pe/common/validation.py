"""Checks of hyper-parameters that name the parameter and what it accepts, shared by the package's algorithms."""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def check_integer(name: str, value: Any, minimum: int) -> None:
    """Raise a ``ValueError`` unless ``value`` is an integer (not a bool) ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def check_real(name: str, value: Any) -> float:
    """Raise a ``ValueError`` unless ``value`` is a real number (not a bool, not NaN); return it as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or math.isnan(value):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return float(value)


def check_bool(name: str, value: Any) -> None:
    """Raise a ``ValueError`` unless ``value`` is True or False (a Python or numpy bool, not 0 or 1)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> None:
    """Raise a ``ValueError`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
