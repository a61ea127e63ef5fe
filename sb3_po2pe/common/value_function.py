"""
Beyond the thesis: a learned state value V(s, t) for the advantage credit of PDIS-PO²PE (``per_step_credit="advantage"``,
P.13 of ``docs/pdis.md``), the critic TRPO and PPO learn beside their policy: an MLP regressed on λ-returns of the
newest batch. PO²PE's objective is the return of a whole (finite) episode, so V also sees the time step: two states
alike, one near the time limit, have different values.
"""

import ast
import itertools
import math
from typing import Any

import numpy as np
import torch as th
from torch import nn

from sb3_po2pe.common.importance_sampling import generalised_advantages, step_positions, temporal_differences
from sb3_po2pe.common.memory import Batch

#: The settings of the value function (``critic_kwargs``) and their defaults: sb3-contrib TRPO's critic (``net_arch=[64,
#: 64]``, Adam at ``1e-3``, 10 passes a batch) with minibatches of 64 steps. PO²PE's batches are small (a few episodes),
#: and with the 500 of ``zoo_hyperparams/trpo_modern.yml`` V was under-fitted: on a 100-step InvertedPendulum with
#: batches of 1000 steps the explained variance, averaged over eighths of 15k steps, stayed at 0.5 or below, against
#: 0.95-0.99 over the second half with 64 (``python -m benchmarks.critic_fit``; docs/pdis.md, P.13);
#: ``time_scale`` divides the time step in V's input (a feature scale, not a horizon).
CRITIC_DEFAULTS: dict[str, Any] = dict(net_arch=[64, 64], learning_rate=1e-3, n_epochs=10, batch_size=64, time_scale=1000.0)


def parse_critic_kwargs(critic_kwargs: dict[str, Any] | str | None) -> dict[str, Any] | None:
    """
    ``critic_kwargs`` as a dict: a string (as the RL Zoo's YAML files write ``policy_kwargs``, which the zoo evaluates
    but passes ``critic_kwargs`` on as it is) is read as ``dict(key=literal, ...)`` or a ``{...}`` literal, without
    running any code.

    :raises ValueError: naming ``critic_kwargs`` for a string of another form
    """
    if not isinstance(critic_kwargs, str):
        return critic_kwargs
    try:
        tree = ast.parse(critic_kwargs, mode="eval").body
        if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict" and not tree.args:
            parsed = {str(keyword.arg): ast.literal_eval(keyword.value) for keyword in tree.keywords if keyword.arg}
            if len(parsed) != len(tree.keywords):
                raise ValueError("**kwargs")
            return parsed
        parsed = ast.literal_eval(tree)
    except (SyntaxError, ValueError) as error:
        raise ValueError(
            f"critic_kwargs: the string {critic_kwargs!r} is not dict(key=literal, ...) nor a {{...}} literal ({error})"
        ) from None
    if not isinstance(parsed, dict):
        raise ValueError(f"critic_kwargs: the string {critic_kwargs!r} is not a dict")
    return parsed


def check_critic_kwargs(critic_kwargs: dict[str, Any] | str | None) -> dict[str, Any]:
    """
    The value function's settings completed with :data:`CRITIC_DEFAULTS` (a string: :func:`parse_critic_kwargs`).

    :raises ValueError: naming ``critic_kwargs`` and the key that is unknown or out of range
    """
    critic_kwargs = parse_critic_kwargs(critic_kwargs)
    if critic_kwargs is None:
        critic_kwargs = {}
    if not isinstance(critic_kwargs, dict):
        accepted = sorted(CRITIC_DEFAULTS)
        raise ValueError(f"critic_kwargs must be None or a dict with keys among {accepted}, got {critic_kwargs!r}")
    unknown = sorted(set(critic_kwargs) - set(CRITIC_DEFAULTS))
    if unknown:
        raise ValueError(f"critic_kwargs: unknown key(s) {unknown}; accepted: {sorted(CRITIC_DEFAULTS)}")
    settings = {**CRITIC_DEFAULTS, **critic_kwargs}
    arch = settings["net_arch"]
    if not (isinstance(arch, (list, tuple)) and all(_is_integer(w) and w >= 1 for w in arch)):
        raise ValueError(f"critic_kwargs: net_arch must be a list of layer widths >= 1 (e.g. [64, 64]), got {arch!r}")
    for key in ("n_epochs", "batch_size"):
        value = settings[key]
        if not (_is_integer(value) and value >= 1):
            raise ValueError(f"critic_kwargs: {key} must be an integer >= 1, got {value!r}")
    for key in ("learning_rate", "time_scale"):
        value = settings[key]
        if not (_is_real(value) and np.isfinite(value) and value > 0):
            raise ValueError(f"critic_kwargs: {key} must be a finite number > 0, got {value!r}")
    return {
        **settings,
        "net_arch": [int(w) for w in arch],
        **{key: int(settings[key]) for key in ("n_epochs", "batch_size")},
        **{key: float(settings[key]) for key in ("learning_rate", "time_scale")},
    }


def _is_integer(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


class StateValueFunction(nn.Module):
    """
    ``V(s, t)``: an MLP (tanh) on the flattened observation and ``t / time_scale``, trained with Adam on the squared
    error to λ-returns (:meth:`fit_batch`). The network predicts the targets standardised by the mean and standard
    deviation of the last batch's (``V = μ + σ f(s, t)``): at every fit μ and σ move to the new batch's and the output
    layer is rescaled so that V is unchanged (PopArt's preservation, van Hasselt et al., 2016). The network then always
    fits targets of unit scale, whatever the returns' size: a tanh network regressed on raw values of some hundreds
    saturates into a constant V.

    :param observation_dim: size of the flattened observation
    :param net_arch: widths of the hidden layers
    :param learning_rate: Adam's step size
    :param n_epochs: passes over a batch per fit
    :param batch_size: minibatch size
    :param time_scale: divides the time step in the input
    """

    target_mean: th.Tensor
    target_std: th.Tensor
    time_scale: th.Tensor
    n_fits: th.Tensor

    def __init__(
        self,
        observation_dim: int,
        net_arch: list[int],
        learning_rate: float,
        n_epochs: int,
        batch_size: int,
        time_scale: float,
    ):
        super().__init__()
        widths = [observation_dim + 1, *net_arch]
        layers: list[nn.Module] = []
        for width_in, width_out in itertools.pairwise(widths):
            layers += [nn.Linear(width_in, width_out), nn.Tanh()]
        layers.append(nn.Linear(widths[-1], 1))
        self.net = nn.Sequential(*layers)
        self.n_epochs, self.batch_size = int(n_epochs), int(batch_size)
        # saved with the weights: the targets' scale, the time step's, and how many fits V has had
        self.register_buffer("target_mean", th.zeros(()))
        self.register_buffer("target_std", th.ones(()))
        self.register_buffer("time_scale", th.tensor(float(time_scale)))
        self.register_buffer("n_fits", th.zeros((), dtype=th.long))
        self.optimizer = th.optim.Adam(self.parameters(), lr=learning_rate)

    def _inputs(self, observations: np.ndarray, positions: np.ndarray) -> th.Tensor:
        flat = np.asarray(observations, dtype=np.float64).reshape(len(positions), -1)
        inputs = np.concatenate([flat, np.asarray(positions, dtype=np.float64)[:, None] / float(self.time_scale)], axis=1)
        inputs32 = inputs.astype(np.float32)
        if not np.isfinite(inputs32).all():
            raise ValueError(
                "critic: an observation is NaN, infinite or beyond float32's range (3.4e38), where the value function "
                "cannot read it; normalise the observations (e.g. VecNormalize(norm_obs=True, norm_reward=False))"
            )
        return th.as_tensor(inputs32)

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        """The standardised value ``f(s, t)``."""
        return self.net(inputs).squeeze(-1)

    def predict(self, observations: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """``V(s_t, t)`` at every given step, float64, shape ``(T,)``."""
        return self._values(self._inputs(observations, positions)).numpy()

    def _values(self, inputs: th.Tensor) -> th.Tensor:
        """``V`` (float64) at the given inputs: the standardised value scaled back."""
        with th.no_grad():
            return float(self.target_mean) + float(self.target_std) * self(inputs).double()

    def _rescale(self, mean: float, std: float) -> None:
        """Move the targets' statistics to ``mean`` and ``std``, keeping V: the output layer absorbs the change."""
        old_mean, old_std = float(self.target_mean), float(self.target_std)
        output = self.net[-1]
        assert isinstance(output, nn.Linear)
        with th.no_grad():
            output.weight.mul_(old_std / std)
            output.bias.mul_(old_std).add_(old_mean - mean).div_(std)
            self.target_mean.fill_(mean)
            self.target_std.fill_(std)

    def fit_batch(self, batch: Batch, discount: float, credit_lambda: float, rng: np.random.Generator) -> tuple[float, float]:
        """
        Regress V on the batch's λ-returns ``GAE(discount, λ) + V_old`` (on-policy for the batch's behavioural policy:
        ρ = 1), computed once with V before the fit, as SB3's TRPO and PPO do.

        :param batch: the newest batch (with per-step rewards)
        :param discount: γ of the δ
        :param credit_lambda: λ
        :param rng: shuffles the minibatches
        :return: the mean squared error of the last pass (in the targets' units), and the fraction of the targets'
            variance V explained before the fit (SB3's ``explained_variance``, on the new batch: 1 is perfect, 0 no
            better than their mean; NaN when the targets are all equal)
        """
        if batch.rewards is None:
            raise ValueError("memory: a batch has no per-step rewards (made by an older version); collect new batches")
        index = th.as_tensor(batch.episode_index, dtype=th.long)
        pos = step_positions(index, batch.n_episodes)
        positions, horizon = pos.numpy(), int(pos.max()) + 1
        inputs = self._inputs(batch.observations, positions)
        values = self._values(inputs)
        rewards = th.as_tensor(batch.rewards, dtype=th.float64)
        deltas = temporal_differences(rewards, values, index, pos, horizon, discount)
        advantages = generalised_advantages(th.zeros_like(deltas), deltas, index, pos, horizon, discount, credit_lambda)
        targets = advantages + values
        spread = float(targets.var(correction=0))
        explained = float("nan") if spread == 0.0 else 1.0 - float((targets - values).var(correction=0)) / spread
        mean, std = float(targets.mean()), math.sqrt(spread)
        self._rescale(mean, std if std > 1e-8 * max(1.0, abs(mean)) else float(self.target_std))
        scaled = ((targets - mean) / float(self.target_std)).float()
        loss_value = float("nan")
        for _ in range(self.n_epochs):
            order = th.as_tensor(rng.permutation(len(scaled)))
            total = 0.0
            for start in range(0, len(order), self.batch_size):
                chosen = order[start : start + self.batch_size]
                loss = nn.functional.mse_loss(self(inputs[chosen]), scaled[chosen])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += float(loss.detach()) * len(chosen)
            loss_value = total / len(order) * float(self.target_std) ** 2
        self.n_fits.add_(1)
        return loss_value, explained
