"""POIS's offline optimisation: gradient ascent on the surrogate with a line search, and its stopping rules."""

from dataclasses import dataclass
from typing import Callable

import torch as th

from sb3_po2pe.common.importance_sampling import POISTerms
from sb3_po2pe.pois.line_search import line_search
from sb3_po2pe.pois.surrogate import POISSurrogate


@dataclass
class OfflineResult:
    """Outcome of one offline optimisation."""

    parameters: th.Tensor  #: the new target parameters θ'
    initial: POISTerms  #: the surrogate at the start (θ' = θ)
    n_steps: int  #: line searches that moved θ'
    n_evaluations: int  #: surrogate evaluations of the line searches
    last_epsilon: float  #: ε of the last line search (0 when it stayed)
    stop: str  #: why the optimisation stopped


def optimise_offline(
    surrogate: POISSurrogate,
    start: th.Tensor,
    line_search_name: str = "parabola",
    max_offline_iterations: int = 10,
    max_line_search_iterations: int = 30,
    gradient_tolerance: float = 1e-4,
    bound_tolerance: float = 1e-4,
) -> OfflineResult:
    """
    Maximise the surrogate from ``start`` (the behavioural parameters), as the authors' code does: up to
    ``max_offline_iterations`` times, take the plain gradient g of the surrogate, line-search ε along
    ``θ' + ε g / ‖g‖²`` (:mod:`~sb3_po2pe.pois.line_search`) and move there. Stop early when ``‖g‖ <
    gradient_tolerance``, when a line search improves the surrogate by less than ``bound_tolerance``, or when the
    surrogate or its gradient is not finite at the current point; in that last case the previous point is
    restored, as the original's roll-back does.

    :param surrogate: the surrogate on the batch
    :param start: flat parameters θ of the behavioural policy
    :param line_search_name: ``"parabola"`` or ``"binary"``
    :param max_offline_iterations: gradient steps at most
    :param max_line_search_iterations: surrogate evaluations per line search at most
    :param gradient_tolerance: the smallest gradient norm that continues the optimisation
    :param bound_tolerance: the smallest improvement of a line search that continues the optimisation
    """
    search = line_search(line_search_name)
    current = previous = start.detach().to(th.float64).clone()
    initial, _ = surrogate.evaluate(current)
    n_steps = n_evaluations = 0
    last_epsilon = 0.0
    stop = "max_offline_iterations"
    for _ in range(max_offline_iterations):
        terms, grad = surrogate.evaluate(current, with_grad=True)
        assert grad is not None
        if not (bool(th.isfinite(terms.bound)) and bool(th.isfinite(grad).all())):
            current, stop = previous, "not finite"
            break
        norm = float(grad.norm())
        if norm < gradient_tolerance:
            stop = "gradient_tolerance"
            break
        step = grad / norm**2  # α g with α = 1 / ‖g‖²: the first-order improvement of ε α g is ε
        result = search(_improvement(surrogate, current, step, float(terms.bound)), max_line_search_iterations)
        n_evaluations += result.n_evaluations
        last_epsilon = result.epsilon
        if result.epsilon > 0.0:
            previous, current = current, current + result.epsilon * step
            n_steps += 1
        if result.improvement < bound_tolerance:
            stop = "bound_tolerance"
            break
    return OfflineResult(current, initial, n_steps, n_evaluations, last_epsilon, stop)


def _improvement(surrogate: POISSurrogate, origin: th.Tensor, step: th.Tensor, value: float) -> Callable[[float], float]:
    """``ε -> L(origin + ε step) - value``, what a line search sees."""

    def improvement(epsilon: float) -> float:
        return float(surrogate.evaluate(origin + epsilon * step)[0].bound) - value

    return improvement
