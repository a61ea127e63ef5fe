"""PO²PE's offline optimisation: the bound L_i on the memory as a function of ν, and the step rules."""

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch as th

from sb3_po2pe.common.importance_sampling import (
    BoundTerms,
    gaussian_log_density_from_squares,
    linear_gaussian_natural_gradient,
    log_gaussian_penalty_integral_from_squares,
    log_mixture_density,
    moment_control_variate,
    observation_scaled_gradient,
    renyi_bound_from_products,
    trajectory_sums,
)
from sb3_po2pe.common.memory import BatchMemory
from sb3_po2pe.common.policies import GaussianPolicy, float64_copy
from sb3_po2pe.common.validation import check_bool, check_choice

#: rows of a float32 observation block cast to float64 at a time by the lean objective
_CAST_ROWS = 8192

STEP_RULES = ("divergence", "bound", "trust_region")
STEP_SEARCHES = ("halving", "bisection")
DIRECTIONS = ("gradient", "natural", "scaled")
#: bisection steps of ``step_search="bisection"`` after the halving has bracketed the largest acceptable step
BISECTION_STEPS = 12


def objective_log_h(returns: np.ndarray, power: float, shift_return: bool) -> np.ndarray:
    """
    ``log h`` per trajectory: ``h = (R - min R)^β`` with ``shift_return`` (minimum over the memory, thesis
    §5.1), else ``h = R^β``; ``-inf`` where h = 0.

    :raises ValueError: on a negative return without ``shift_return``
    """
    if shift_return:
        shifted = returns - returns.min()
    else:
        if (returns < 0).any():
            raise ValueError(
                f"shift_return: a return of {returns.min():.6g} is negative, but PO2PE needs h(R) >= 0; "
                "pass shift_return=True (h = (R - min R)^power over the memory)"
            )
        shifted = returns
    with np.errstate(divide="ignore"):
        return power * np.log(shifted)


def flat_gradient(output: th.Tensor, params: Sequence[th.Tensor]) -> th.Tensor:
    """The gradient of the scalar ``output`` with respect to ``params`` as one flat vector (zeros where unused)."""
    grads = th.autograd.grad(output, params, allow_unused=True)
    return th.cat([(g if g is not None else th.zeros_like(p)).reshape(-1) for g, p in zip(grads, params, strict=True)])


class BoundObjective(Protocol):
    """
    What :func:`optimise_offline` needs of an objective on the memory (:class:`RenyiBoundObjective`, the
    per-decision :class:`~sb3_po2pe.po2pe.per_decision_objective.PerDecisionBoundObjective`, ...). An objective
    may also offer ``line(start, direction)``, returning ``step -> BoundTerms`` at ``start - step · direction``
    (:func:`bound_along` falls back to :meth:`evaluate` without it), and ``natural_gradient`` and ``scaled_gradient``
    for the directions of those names (:class:`LinearRenyiBoundObjective`).
    """

    @property
    def informative(self) -> bool: ...

    def evaluate(self, vector: th.Tensor, with_grad: bool = False) -> tuple[BoundTerms, th.Tensor | None]: ...

    def admissible(self, vector: th.Tensor) -> bool: ...


class SquaredDifferences(NamedTuple):
    """
    Sums over the steps of each trajectory of squared differences of means, per action dimension: with
    state-independent stds, all that the bound needs of the means of ν (eq. 3.11 and Appendix A.4).
    """

    residuals: th.Tensor  #: ``Σ_t (a_t - μ_ν(s_t))²``, shape ``(N, A)``
    target: th.Tensor  #: ``Σ_t (μ_p(s_t) - μ_ν(s_t))²``, shape ``(N, A)``
    components: th.Tensor  #: ``Σ_t (μ_k(s_t) - μ_ν(s_t))²``, shape ``(K, N, A)``


class RenyiBoundObjective:
    """
    The bound ``L_i(ν)`` of Theorem 4.4.1 on the trajectories of a memory, for a fixed target policy:
    everything that does not depend on ν (target and mixture log-densities, their per-state means) is
    computed once here, in float64. Any Gaussian policy: every evaluation is a forward pass
    (:class:`LinearRenyiBoundObjective` is the lean version for linear policies).

    :param policy: the policy; evaluated in float64 on the CPU (a float64 CPU policy is used in place, its
        parameters overwritten; any other is copied first)
    :param memory: the batches (all of them form the mixture Φ)
    :param target_parameters: flat optimised parameters of the target policy θ_i
    :param target_log_std: its log-stds
    :param alpha: moment order α
    :param delta: confidence δ
    :param penalization: add the confidence term
    :param confidence: ``"cantelli"`` or ``"bernstein"``
    :param power: β of ``h = R^β``
    :param shift_return: shift returns by their minimum over the memory
    :param control_variate: beyond the thesis: the gradient of :meth:`evaluate` subtracts the control variate of
        :func:`~sb3_po2pe.common.importance_sampling.moment_control_variate` from the moment estimate's part (the bound
        itself is unchanged)
    """

    def __init__(
        self,
        policy: GaussianPolicy,
        memory: BatchMemory,
        target_parameters: np.ndarray,
        target_log_std: np.ndarray,
        alpha: float,
        delta: float,
        penalization: bool = True,
        confidence: str = "cantelli",
        power: float = 1.0,
        shift_return: bool = False,
        control_variate: bool = False,
    ):
        self.alpha, self.delta, self.penalization, self.confidence = alpha, delta, penalization, confidence
        check_bool("control_variate", control_variate)
        self.control_variate = bool(control_variate)
        is_float64_cpu = policy.log_std.dtype == th.float64 and policy.log_std.device.type == "cpu"
        self.policy = policy if is_float64_cpu else float64_copy(policy)
        self.params = self.policy.optimised_parameters()
        actions, index, returns = memory.trajectories()
        self.observation_batches = [batch.observations for batch in memory.batches]
        self._observations: th.Tensor | None = None
        self.actions = th.as_tensor(actions, dtype=th.float64)
        self.index = th.as_tensor(index, dtype=th.long)
        self.n_trajectories = int(returns.shape[0])
        self.lengths = th.bincount(self.index, minlength=self.n_trajectories).to(th.float64)  # steps per trajectory
        log_h = objective_log_h(returns, power, shift_return)
        self.log_h = th.as_tensor(log_h, dtype=th.float64)
        self.log_m_bar = float(log_h.max())  # log m̄, m̄ = max h over the memory

        with th.no_grad():
            self.setup_vectors = [th.as_tensor(target_parameters, dtype=th.float64)]
            self.setup_vectors += [th.as_tensor(batch.parameters, dtype=th.float64) for batch in memory.batches]
            self.setup_means = self.means_of(self.setup_vectors)  # (1 + K, T, A): the target, then every component
            self.mean_p = self.setup_means[0]
            self.mean_k = self.setup_means[1:]  # (K, T, A)
            self.log_std_p = th.as_tensor(target_log_std, dtype=th.float64)
            self.log_std_k = th.stack([th.as_tensor(b.log_std, dtype=th.float64) for b in memory.batches])[:, None, :]
            self.log_p = self.trajectory_log_density(self.mean_p, self.log_std_p)
            log_q = [
                self.trajectory_log_density(mean, log_std[0])
                for mean, log_std in zip(self.mean_k, self.log_std_k, strict=True)
            ]
            self.log_phi = log_mixture_density(th.stack(log_q))  # balance heuristic, eq. 3.9
            # Σ_t (μ_p - μ_k)², the part of the confidence term's integrals that does not depend on ν
            self.squares_p_k = th.stack([self.trajectory_squares(self.mean_p, mean) for mean in self.mean_k])

    def admissible(self, vector: th.Tensor) -> bool:
        """
        Whether ν = ``vector`` may become a mixture component of the next inner iteration against the same target
        without making the bound infinite there: the closed form of Appendix A.4 with ``q_k = q_ν`` is finite only
        when ``2α/σ_p² - (2α-1)/σ_ν² > 0`` in every action dimension. Always true with a fixed std (σ_ν = σ_p).
        """
        if not self.policy.learn_std:
            return True
        self.policy.set_optimised_parameters(vector.to(th.float64))
        inv_var_nu = th.exp(-2.0 * self.policy.log_std.detach())
        inv_var_p = th.exp(-2.0 * self.log_std_p)
        return bool((2.0 * self.alpha * inv_var_p - (2.0 * self.alpha - 1.0) * inv_var_nu > 0).all())

    @property
    def informative(self) -> bool:
        """False when every h is 0 (e.g. all returns equal under ``shift_return``): no direction to follow."""
        return math.isfinite(self.log_m_bar)

    @property
    def observations(self) -> th.Tensor:
        """Every stored observation, batch after batch (concatenated on first use)."""
        if self._observations is None:
            self._observations = th.as_tensor(np.concatenate(self.observation_batches))
        return self._observations

    def mean_actions(self, vector: th.Tensor) -> th.Tensor:
        """Means of the policy with flat parameters ``vector`` at every stored state, shape ``(T, A)``."""
        return self.policy.mean_actions_at(vector, self.observations)

    def means_of(self, vectors: list[th.Tensor]) -> th.Tensor:
        """:meth:`mean_actions` of several parameter vectors, shape ``(len(vectors), T, A)``."""
        return th.stack([self.mean_actions(vector) for vector in vectors])

    def trajectory_squares(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        """``Σ_t (x_t - y_t)²`` per trajectory and action dimension: shape ``(T, A) -> (N, A)``."""
        difference = x - y
        squares = difference.pow(2) if difference.requires_grad else difference.square_()  # in place when no graph
        return trajectory_sums(squares, self.index, self.n_trajectories, dim=-2)

    def trajectory_log_density(self, mean: th.Tensor, log_std: th.Tensor) -> th.Tensor:
        """``log q(τ) = Σ_t log π(a_t|s_t)`` for every stored trajectory (eq. 3.11)."""
        return gaussian_log_density_from_squares(self.trajectory_squares(self.actions, mean), self.lengths, log_std)

    def squared_differences(self, mean_nu: th.Tensor) -> SquaredDifferences:
        """The :class:`SquaredDifferences` of ν with means ``mean_nu`` (T, A), one component at a time."""
        components = th.stack([self.trajectory_squares(mean, mean_nu) for mean in self.mean_k])
        return SquaredDifferences(
            self.trajectory_squares(self.actions, mean_nu), self.trajectory_squares(self.mean_p, mean_nu), components
        )

    def terms(self, squares: SquaredDifferences, log_std_nu: th.Tensor) -> BoundTerms:
        """The bound at the ν with these :class:`SquaredDifferences` and log-stds ``log_std_nu``."""
        return self._terms_and_log_q(squares, log_std_nu)[0]

    def differentiated(self, squares: SquaredDifferences, log_std_nu: th.Tensor) -> tuple[BoundTerms, th.Tensor]:
        """
        The bound's terms and the scalar whose gradient is the search gradient: ``log L_i``, minus
        ``Σ_i κ_i log q_ν(x_i)`` (κ held constant, :func:`~sb3_po2pe.common.importance_sampling.moment_control_variate`)
        with ``control_variate``.
        """
        terms, log_q_nu = self._terms_and_log_q(squares, log_std_nu)
        if not self.control_variate:
            return terms, terms.log_bound
        with th.no_grad():
            kappa = moment_control_variate(terms, self.log_h, log_q_nu.detach(), self.log_phi, self.alpha)
        return terms, terms.log_bound - (kappa * log_q_nu).sum()

    def _terms_and_log_q(self, squares: SquaredDifferences, log_std_nu: th.Tensor) -> tuple[BoundTerms, th.Tensor]:
        """:meth:`terms` and ``log q_ν(x_i)`` per trajectory."""
        log_q_nu = gaussian_log_density_from_squares(squares.residuals, self.lengths, log_std_nu)
        log_c = log_gaussian_penalty_integral_from_squares(
            self.squares_p_k,
            squares.target[None],
            squares.components,
            self.lengths,
            self.log_std_p,
            self.log_std_k,
            log_std_nu,
            self.alpha,
        )  # (K, N): log Π_t c_k(s_t), the integrals of Theorem 4.4.1 (Appendix A.4) over each trajectory
        return (
            renyi_bound_from_products(
                self.log_h,
                self.log_p,
                self.log_phi,
                log_q_nu,
                log_c,
                self.alpha,
                self.delta,
                self.penalization,
                self.confidence,
                self.log_m_bar,
            ),
            log_q_nu,
        )

    def evaluate(self, vector: th.Tensor, with_grad: bool = False) -> tuple[BoundTerms, th.Tensor | None]:
        """
        The bound at ν = ``vector``, and with ``with_grad`` the gradient of ``log L_i`` (the same direction
        as the gradient of ``L_i``, and free of overflow; with ``control_variate``, of :meth:`differentiated`).
        """
        vector = vector.detach().to(th.float64)
        if not with_grad:
            with th.no_grad():
                return self.terms(self.squared_differences(self.mean_actions(vector)), self.policy.log_std), None
        with th.enable_grad():
            mean_nu = self.mean_actions(vector)
            terms, output = self.differentiated(self.squared_differences(mean_nu), self.policy.log_std)
        return BoundTerms(*(t.detach() for t in terms)), flat_gradient(output, self.params)


class _Point(NamedTuple):
    """A parameter vector of a linear policy with its means at the stored states and its squared differences."""

    vector: th.Tensor
    mean: th.Tensor
    log_std: th.Tensor
    squares: SquaredDifferences


class LinearRenyiBoundObjective(RenyiBoundObjective):
    """
    :class:`RenyiBoundObjective` for a policy whose mean is linear in its parameters, ``μ_θ(s) = W s + b``
    (:attr:`~sb3_po2pe.common.policies.GaussianPolicy.has_linear_mean`: the thesis's linear policy), with the same
    numbers and no forward pass per candidate step:

    - along a search direction ``d`` the mean is affine in the step, ``μ_{θ - t d}(s) = μ_θ(s) - t μ_d(s)`` with
      ``μ_d`` the linear map of ``d``, so the :class:`SquaredDifferences` are quadratic in ``t``: :meth:`line`
      sets the coefficients up with one product with the observations and one pass over the stored means, then
      each candidate step costs ``O(K N A)`` (N trajectories), not ``O(T S A)``;
    - the gradient follows from the derivatives with respect to the squared differences by the chain rule, with
      one product with the observations (no autograd graph over the ``(K, T, A)`` means);
    - observations are read batch by batch as stored (float32 ones cast to float64 a block at a time), never
      concatenated.

    Parameters as :class:`RenyiBoundObjective`.

    :raises ValueError: when the policy's mean is not linear (``has_linear_mean`` is False)
    """

    def __init__(self, policy: GaussianPolicy, memory: BatchMemory, *args: Any, **kwargs: Any):
        layout = linear_parameter_layout(policy)
        if layout is None:
            raise ValueError(
                "policy: LinearRenyiBoundObjective needs a policy whose mean is linear in its optimised parameters "
                "(GaussianPolicy.has_linear_mean, weight optimised), e.g. LinearPolicy; use RenyiBoundObjective"
            )
        self._weight, self._bias, self._log_std = layout
        self._point: _Point | None = None
        self._gram: th.Tensor | None = None
        self._mean_square: th.Tensor | None = None
        super().__init__(policy, memory, *args, **kwargs)

    def _observation_blocks(self) -> Iterator[th.Tensor]:
        """The stored observations as float64 blocks ``(rows, S)``, in order, without copying float64 ones."""
        for observations in self.observation_batches:
            flat = observations.reshape(observations.shape[0], -1)
            if flat.dtype == np.float64:
                yield th.as_tensor(flat)
            else:
                for row in range(0, flat.shape[0], _CAST_ROWS):
                    yield th.as_tensor(flat[row : row + _CAST_ROWS], dtype=th.float64)

    def means_of(self, vectors: list[th.Tensor]) -> th.Tensor:
        """``W s + b`` for every vector and stored state, from one matrix product per observation block."""
        n_actions, n_inputs = self.policy.linear_layer().weight.shape
        weights = th.cat([vector[self._weight].reshape(n_actions, n_inputs) for vector in vectors])  # (V·A, S)
        means = th.empty((len(vectors), self.actions.shape[0], n_actions), dtype=th.float64)
        row = 0
        for block in self._observation_blocks():
            rows = block.shape[0]
            means[:, row : row + rows] = (block @ weights.T).reshape(rows, len(vectors), n_actions).transpose(0, 1)
            row += rows
        if self._bias is not None:
            means += th.stack([vector[self._bias] for vector in vectors])[:, None, :]
        return means

    def mean_actions(self, vector: th.Tensor) -> th.Tensor:
        return self.means_of([vector])[0]

    def _at(self, vector: th.Tensor) -> _Point:
        """The :class:`_Point` of ``vector`` (the last one is kept; set-up means are reused)."""
        if self._point is not None and th.equal(self._point.vector, vector):
            return self._point
        known = [i for i, setup in enumerate(self.setup_vectors) if th.equal(setup, vector)]
        mean = self.setup_means[known[0]] if known else self.mean_actions(vector)
        log_std = vector[self._log_std] if self._log_std is not None else self.policy.log_std.detach()
        self._point = _Point(vector.clone(), mean, log_std, self.squared_differences(mean))
        return self._point

    def _parameter_gradient(self, mean_gradient: th.Tensor, log_std_gradient: th.Tensor | None) -> th.Tensor:
        """The gradient with respect to the flat parameters from the one with respect to the means (T, A)."""
        grad = th.zeros(sum(p.numel() for p in self.params), dtype=th.float64)
        weight_gradient = th.zeros(self.policy.linear_layer().weight.shape, dtype=th.float64)
        row = 0
        for block in self._observation_blocks():
            weight_gradient += mean_gradient[row : row + block.shape[0]].T @ block
            row += block.shape[0]
        grad[self._weight] = weight_gradient.reshape(-1)
        if self._bias is not None:
            grad[self._bias] = mean_gradient.sum(dim=0)
        if self._log_std is not None and log_std_gradient is not None:
            grad[self._log_std] = log_std_gradient
        return grad

    def evaluate(self, vector: th.Tensor, with_grad: bool = False) -> tuple[BoundTerms, th.Tensor | None]:
        point = self._at(vector.detach().to(th.float64))
        if not with_grad:
            with th.no_grad():
                return self.terms(point.squares, point.log_std), None
        squares = SquaredDifferences(*(s.detach().requires_grad_() for s in point.squares))
        log_std = point.log_std.detach().requires_grad_(self._log_std is not None)
        inputs = [*squares, log_std] if self._log_std is not None else [*squares]
        with th.enable_grad():
            terms, output = self.differentiated(squares, log_std)
            grads = th.autograd.grad(output, inputs, allow_unused=True)
        d_res, d_target, d_components = (
            g if g is not None else th.zeros_like(s) for g, s in zip(grads[:3], squares, strict=True)
        )
        # chain rule: ∂ Σ_t (x_t - μ_t)² / ∂μ_t = -2 (x_t - μ_t), summed over the three kinds of squares
        mean_gradient = (self.actions - point.mean).mul_(d_res[self.index])
        for d_x, x in ((d_target, self.mean_p), *zip(d_components, self.mean_k, strict=True)):
            mean_gradient.addcmul_(d_x[self.index], x - point.mean)
        mean_gradient *= -2.0
        log_std_gradient = grads[3] if self._log_std is not None else None
        return BoundTerms(*(t.detach() for t in terms)), self._parameter_gradient(mean_gradient, log_std_gradient)

    def natural_gradient(self, vector: th.Tensor, grad: th.Tensor) -> th.Tensor:
        """
        ``F^-1 grad`` at ``vector``, ``F`` the Fisher information of the policy averaged over the stored states
        (:func:`~sb3_po2pe.common.importance_sampling.linear_gaussian_natural_gradient`).
        """
        if self._gram is None:
            n_inputs = self.policy.linear_layer().weight.shape[1]
            size = n_inputs + (1 if self._bias is not None else 0)
            gram = th.zeros((size, size), dtype=th.float64)
            for block in self._observation_blocks():
                gram[:n_inputs, :n_inputs] += block.T @ block
                if self._bias is not None:
                    gram[:n_inputs, n_inputs] += block.sum(dim=0)
            if self._bias is not None:
                gram[n_inputs, :n_inputs] = gram[:n_inputs, n_inputs]
                gram[n_inputs, n_inputs] = self.actions.shape[0]
            self._gram = gram / self.actions.shape[0]
        n_actions = self.policy.linear_layer().weight.shape[0]
        weight_gradient = grad[self._weight].reshape(n_actions, -1)
        if self._bias is not None:
            weight_gradient = th.cat([weight_gradient, grad[self._bias][:, None]], dim=1)
        log_std = vector[self._log_std] if self._log_std is not None else self.policy.log_std.detach()
        log_std_gradient = grad[self._log_std] if self._log_std is not None else None
        weight_part, log_std_part = linear_gaussian_natural_gradient(weight_gradient, self._gram, log_std, log_std_gradient)
        natural = th.empty_like(grad)
        n_weights = self._weight.stop - self._weight.start
        natural[self._weight] = weight_part[:, : n_weights // n_actions].reshape(-1)
        if self._bias is not None:
            natural[self._bias] = weight_part[:, -1]
        if self._log_std is not None and log_std_part is not None:
            natural[self._log_std] = log_std_part
        return natural

    def scaled_gradient(self, grad: th.Tensor) -> tuple[th.Tensor, float]:
        """
        The direction of the normalised step where every observation input has unit root mean square over the
        stored states, and the length to divide it by
        (:func:`~sb3_po2pe.common.importance_sampling.observation_scaled_gradient`).
        """
        if self._mean_square is None:
            n_inputs = self.policy.linear_layer().weight.shape[1]
            mean_square = th.zeros(n_inputs, dtype=th.float64)
            for block in self._observation_blocks():
                mean_square += th.einsum("ts,ts->s", block, block)  # no copy of a float64 block
            self._mean_square = mean_square / self.actions.shape[0]
        n_actions = self.policy.linear_layer().weight.shape[0]
        weight_gradient = grad[self._weight].reshape(n_actions, -1)
        others = th.ones(grad.shape[0], dtype=th.bool)
        others[self._weight] = False
        weight_part, norm = observation_scaled_gradient(weight_gradient, self._mean_square, grad[others])
        direction = grad.clone()  # bias and log-std parts unchanged
        direction[self._weight] = weight_part.reshape(-1)
        return direction, norm

    def line(self, start: th.Tensor, direction: th.Tensor) -> Callable[[float], BoundTerms]:
        """
        The bound at ``start - step · direction`` as a function of ``step``: with ``μ = μ_start - step · μ_d``,
        ``Σ_t (x_t - μ_t)² = Σ_t (x_t - μ_start,t)² + step · (2 Σ_t (x_t - μ_start,t) μ_d,t + step · Σ_t μ_d,t²)``.
        """
        point = self._at(start.detach().to(th.float64))
        direction = direction.detach().to(th.float64)
        with th.no_grad():
            mean_d = self.mean_actions(direction)  # μ_d, the linear map of the direction (its bias included)

            def cross(x: th.Tensor) -> th.Tensor:
                return trajectory_sums((x - point.mean).mul_(mean_d), self.index, self.n_trajectories, dim=-2)

            linear = SquaredDifferences(
                cross(self.actions), cross(self.mean_p), th.stack([cross(mean_k) for mean_k in self.mean_k])
            )
            quadratic = trajectory_sums(mean_d.pow(2), self.index, self.n_trajectories, dim=-2)
        log_std_d = direction[self._log_std] if self._log_std is not None else th.zeros_like(point.log_std)

        def at(step: float) -> BoundTerms:
            with th.no_grad():
                squares = SquaredDifferences(
                    *(s + step * (2.0 * c + step * quadratic) for s, c in zip(point.squares, linear, strict=True))
                )
                return self.terms(squares, point.log_std - step * log_std_d)

        return at


def linear_parameter_layout(policy: GaussianPolicy) -> tuple[slice, slice | None, slice | None] | None:
    """
    Where the weight, bias and log-std of a policy with a linear mean sit in its flat optimised parameters, or None
    when its mean is not linear in them (no :attr:`~GaussianPolicy.has_linear_mean`, a frozen weight, or another
    parameter).
    """
    if not policy.has_linear_mean:
        return None
    linear = policy.linear_layer()
    slices: dict[str, slice] = {}
    offset = 0
    for param in policy.optimised_parameters():
        names = [
            name for name, p in (("weight", linear.weight), ("bias", linear.bias), ("log_std", policy.log_std)) if p is param
        ]
        if not names:
            return None
        slices[names[0]] = slice(offset, offset + param.numel())
        offset += param.numel()
    if "weight" not in slices:
        return None
    return slices["weight"], slices.get("bias"), slices.get("log_std")


def bound_objective(
    policy: GaussianPolicy, memory: BatchMemory, target_parameters: np.ndarray, target_log_std: np.ndarray, **options: Any
) -> RenyiBoundObjective:
    """
    The bound objective for ``policy``: :class:`LinearRenyiBoundObjective` when its mean is linear in its parameters,
    :class:`RenyiBoundObjective` otherwise (``options``: the keyword arguments of either).
    """
    objective_class = LinearRenyiBoundObjective if linear_parameter_layout(policy) is not None else RenyiBoundObjective
    return objective_class(policy, memory, target_parameters, target_log_std, **options)


def bound_along(objective: BoundObjective, start: th.Tensor, direction: th.Tensor) -> Callable[[float], BoundTerms]:
    """
    The bound at ``start - step · direction`` as a function of ``step``: the objective's own ``line`` when it has
    one (:meth:`LinearRenyiBoundObjective.line`), else one :meth:`~BoundObjective.evaluate` per step.
    """
    line = getattr(objective, "line", None)
    if callable(line):
        return line(start, direction)
    return lambda step: objective.evaluate(start - step * direction)[0]


@dataclass
class OfflineResult:
    """Outcome of one offline optimisation."""

    parameters: th.Tensor  #: the new behavioural parameters
    initial: BoundTerms  #: bound terms at the start
    n_steps: int  #: gradient steps taken
    n_halvings: int  #: rejected candidate steps, over all steps (each halved, but the last when all are rejected)
    last_fraction: float  #: ε of the last accepted step (0 when none)
    start_too_far: bool = False  #: the steps stopped at a point whose log D exceeded ``max_start_log_divergence``


def _acceptance(
    objective: BoundObjective,
    current: th.Tensor,
    search: th.Tensor,
    step_size: float,
    terms: BoundTerms,
    step_rule: str,
    max_log_divergence: float,
) -> Callable[[float], bool]:
    """Whether the step of fraction ε along ``-search`` from ``current`` is acceptable under ``step_rule``."""
    along = bound_along(objective, current, search)

    def acceptable(fraction: float) -> bool:
        candidate = along(fraction * step_size)
        if not bool(th.isfinite(candidate.log_bound)) or not objective.admissible(current - fraction * step_size * search):
            return False
        within = bool(candidate.log_divergence <= max_log_divergence)
        lower = bool(candidate.log_bound < terms.log_bound)
        return within if step_rule == "divergence" else lower if step_rule == "bound" else within and lower

    return acceptable


def optimise_offline(
    objective: BoundObjective,
    start: th.Tensor,
    step_size: float,
    step_rule: str = "divergence",
    max_log_divergence: float = 88.72,
    max_offline_iterations: int = 10,
    max_halvings: int = 30,
    step_search: str = "halving",
    direction: str = "gradient",
    max_start_log_divergence: float | None = None,
) -> OfflineResult:
    """
    Normalised gradient descent on the bound (thesis §4.4): ``θ' = θ - ε · ε0 · ∇L / ‖∇L‖`` with ε = 1
    halved until the step is acceptable.

    - ``"divergence"`` (the reference behaviour): a step is acceptable when the bound is finite and
      ``log D <= max_log_divergence``; exactly one such step is taken.
    - with a learnable std, a step must also keep the next inner iteration's bound finite
      (the objective's ``admissible``).
    - ``"bound"``: a step is acceptable when it lowers the bound; up to ``max_offline_iterations`` steps,
      stopping at the first gradient for which no halving (up to ``max_halvings``) helps.
    - ``"trust_region"`` (beyond the thesis): both, a step must lower the bound and keep
      ``log D <= max_log_divergence``; up to ``max_offline_iterations`` steps, as ``"bound"``.

    Beyond the thesis, ``step_search="bisection"`` refines the step the halving found (acceptable, its double not)
    by :data:`BISECTION_STEPS` bisections on ε, to the largest acceptable one within ``2^-12``: it steps (nearly)
    exactly to the threshold instead of up to a factor 2 short of it. ``direction="natural"`` follows the natural
    gradient (the objective's ``natural_gradient``, e.g. :meth:`LinearRenyiBoundObjective.natural_gradient`)
    instead of the gradient, normalised the same way. ``direction="scaled"`` takes the normalised step in the
    coordinates where every observation input has unit root mean square over the memory's states (the objective's
    ``scaled_gradient``, :meth:`LinearRenyiBoundObjective.scaled_gradient`), mapped back.

    :param objective: the bound as a function of ν
    :param start: the behavioural parameters to start from
    :param step_size: ε0
    :param step_rule: ``"divergence"``, ``"bound"`` or ``"trust_region"``
    :param max_log_divergence: threshold of the divergence and trust-region rules
    :param max_offline_iterations: steps of the bound and trust-region rules
    :param max_halvings: halvings allowed per step
    :param step_search: ``"halving"`` or ``"bisection"`` (not with ``"bound"``)
    :param direction: ``"gradient"``, ``"natural"`` or ``"scaled"``
    :param max_start_log_divergence: when set, no step starts from a point whose ``log D`` exceeds it (the original
        float32 code's NaN gradient above ``LOG_FLOAT32_MAX / 2``; :class:`~sb3_po2pe.po2pe.PO2PE`); None: no limit
    :raises ValueError: on an unknown rule, search or direction, bisection with the bound rule, or a natural
        or scaled gradient the objective cannot compute
    """
    check_choice("step_rule", step_rule, STEP_RULES)
    check_choice("step_search", step_search, STEP_SEARCHES)
    check_choice("direction", direction, DIRECTIONS)
    if step_search == "bisection" and step_rule == "bound":
        raise ValueError("step_search: 'bisection' needs a divergence threshold (step_rule 'divergence' or 'trust_region')")
    natural_gradient = getattr(objective, "natural_gradient", None)
    if direction == "natural" and not callable(natural_gradient):
        raise ValueError(f"direction: 'natural' needs an objective with natural_gradient, not {type(objective).__name__}")
    scaled_gradient = getattr(objective, "scaled_gradient", None)
    if direction == "scaled" and not callable(scaled_gradient):
        raise ValueError(f"direction: 'scaled' needs an objective with scaled_gradient, not {type(objective).__name__}")
    current = start.detach().to(th.float64).clone()
    initial: BoundTerms | None = None
    n_steps = n_halvings = 0
    last_fraction = 0.0
    start_too_far = False
    for _ in range(1 if step_rule == "divergence" else max_offline_iterations):
        terms, grad = objective.evaluate(current, with_grad=True)
        initial = terms if initial is None else initial
        if max_start_log_divergence is not None and not bool(terms.log_divergence <= max_start_log_divergence):
            start_too_far = True
            break
        assert grad is not None
        if direction == "natural":
            assert natural_gradient is not None
            grad = natural_gradient(current, grad)
        if direction == "scaled":
            assert scaled_gradient is not None
            grad, norm = scaled_gradient(grad)
        else:
            norm = float(grad.norm())
        if not math.isfinite(norm) or norm == 0.0:
            break
        search = grad / norm
        acceptable = _acceptance(objective, current, search, step_size, terms, step_rule, max_log_divergence)
        fraction = 1.0
        accepted = False
        for _ in range(max_halvings + 1):
            accepted = acceptable(fraction)
            if accepted:
                break
            fraction /= 2.0
            n_halvings += 1
        if not accepted:
            break
        if step_search == "bisection" and fraction < 1.0:
            low, high = fraction, 2.0 * fraction
            for _ in range(BISECTION_STEPS):
                middle = 0.5 * (low + high)
                low, high = (middle, high) if acceptable(middle) else (low, middle)
            fraction = low
        current = current - fraction * step_size * search
        n_steps += 1
        last_fraction = fraction
    assert initial is not None
    return OfflineResult(current, initial, n_steps, n_halvings, last_fraction, start_too_far)
