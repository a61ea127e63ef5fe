"""
The line searches of POIS along the ascent direction, as in the authors' code (``baselines/pois/pois.py``).

Both search over ε for the candidate ``θ0 + ε α g`` with ``α = 1 / ‖g‖²``, so that the first-order predicted
improvement of the surrogate is ε itself; they see the search only through ``improvement(ε) = L(θ0 + ε α g) -
L(θ0)`` (NaN or ±inf where the surrogate is not finite) and return the ε they accept. Unlike the original, they
never accept an ε whose improvement is negative: where the original could end on a worse point (a first
candidate worse than the start followed by a NaN, or 30 increasing but negative improvements), they stay at the
start (docs/pois.md, "Where we follow the original code").
"""

import math
from dataclasses import dataclass
from typing import Callable

#: Names of the line searches (``POIS(line_search=...)``).
LINE_SEARCHES = ("parabola", "binary")


@dataclass
class LineSearchResult:
    """Outcome of one line search."""

    epsilon: float  #: accepted ε (0: the search stays at the start)
    improvement: float  #: ``improvement(epsilon)``, >= 0
    n_evaluations: int  #: calls of ``improvement``


def parabolic_epsilon(improvement: float, epsilon: float, max_increase: float = 2.0) -> float:
    """
    The next ε of the parabolic search: the maximiser ``ε² / (2 (ε - Δ))`` of the parabola through ``(0, 0)`` with
    slope 1 there (the predicted improvement of the normalised step) and through ``(ε, Δ)``; ``max_increase · ε``
    when that parabola is too flat to trust (``Δ > (1 - 1/(2 max_increase)) ε``).

    :param improvement: Δ observed at ``epsilon``
    :param epsilon: the ε just evaluated, > 0
    :param max_increase: the largest growth factor of ε
    """
    if improvement > (1.0 - 1.0 / (2.0 * max_increase)) * epsilon:
        return epsilon * max_increase
    return epsilon**2 / (2.0 * (epsilon - improvement))


def parabolic_line_search(
    improvement: Callable[[float], float], max_iterations: int = 30, tolerance: float = 1e-4
) -> LineSearchResult:
    """
    The parabolic line search of POIS (the original's default): start at ε = 1, move ε to the maximiser of the
    parabola fitted to the last evaluation (:func:`parabolic_epsilon`), and stop when the improvement no longer
    grows by more than ``tolerance``, returning the previous ε; a non-finite surrogate also ends the search on the
    previous ε. The previous ε is accepted only if its improvement is >= 0, else the search stays at the start.

    :param improvement: ``ε -> L(θ0 + ε α g) - L(θ0)``
    :param max_iterations: evaluations at most (30 in the original)
    :param tolerance: the smallest growth of the improvement that continues the search (1e-4 in the original)
    """
    epsilon, best_epsilon, best = 1.0, 0.0, -math.inf
    for i in range(max_iterations):
        delta = improvement(epsilon)
        if math.isnan(delta) or delta == math.inf or delta <= best + tolerance:
            return _accept(best_epsilon, best, i + 1)
        best_epsilon, best = epsilon, delta
        epsilon = parabolic_epsilon(delta, epsilon)
    return _accept(best_epsilon, best, max_iterations)


def binary_line_search(
    improvement: Callable[[float], float], max_iterations: int = 30, resolution: float = 1e-12
) -> LineSearchResult:
    """
    The binary line search of POIS: double ε from 1 while the improvement grows, then bisect between the best ε
    and the first worse (or non-finite) one; stop when ε moves by less than ``resolution``. It keeps the best ε
    seen, starting from ε = 0 with improvement 0, so it never returns a worse point.

    :param improvement: ``ε -> L(θ0 + ε α g) - L(θ0)``
    :param max_iterations: evaluations at most (30 in the original)
    :param resolution: the smallest move of ε (1e-12 in the original)
    """
    low, high = 0.0, math.inf
    best_epsilon, best = 0.0, 0.0
    epsilon = 1.0
    for i in range(max_iterations):
        delta = improvement(epsilon)
        if math.isfinite(delta) and delta > best:
            low, best_epsilon, best = epsilon, epsilon, delta
        else:
            high = epsilon
        previous, epsilon = epsilon, (2.0 * epsilon if math.isinf(high) else 0.5 * (low + high))
        if abs(previous - epsilon) < resolution:
            return LineSearchResult(best_epsilon, best, i + 1)
    return LineSearchResult(best_epsilon, best, max_iterations)


def _accept(epsilon: float, improvement: float, n_evaluations: int) -> LineSearchResult:
    if improvement >= 0.0:
        return LineSearchResult(epsilon, improvement, n_evaluations)
    return LineSearchResult(0.0, 0.0, n_evaluations)


def line_search(name: str) -> Callable[..., LineSearchResult]:
    """The line search called ``name`` (one of :data:`LINE_SEARCHES`)."""
    if name == "parabola":
        return parabolic_line_search
    if name == "binary":
        return binary_line_search
    raise ValueError(f"line_search must be one of {LINE_SEARCHES}, got {name!r}")
