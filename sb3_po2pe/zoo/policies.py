"""
Policies for the thesis's baselines run through the zoo.

:class:`LinearActorCriticPolicy` is the thesis's TRPO policy for sb3-contrib's ``TRPO``: a linear
Gaussian policy (no bias, zero initialisation, fixed standard deviation) with a separate MLP critic.
Stable-Baselines3's ``ActorCriticPolicy`` always makes ``log_std`` a trainable parameter; freezing
it from outside does not survive ``load()`` and makes ``TRPO`` fail ("One of the differentiated
Tensors does not require grad"). Here the log-std is a registered buffer instead: it is saved and
loaded with the model and is not among the parameters ``TRPO`` differentiates.
"""

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.type_aliases import Schedule
from torch import nn


class LinearActorCriticPolicy(ActorCriticPolicy):
    """
    Actor-critic policy whose actor is the thesis's linear Gaussian policy.

    The mean is ``μ(s) = W s`` (``net_arch["pi"] = []``), with no bias and ``W = 0`` at start unless told
    otherwise; the standard deviation is state-independent and fixed at ``exp(log_std_init)`` unless
    ``learn_std=True``. The critic is an MLP (``net_arch["vf"]``, default ``[64, 64]``). Continuous
    (``Box``) actions only, no gSDE.

    :param observation_space: observation space
    :param action_space: action space (``Box``)
    :param lr_schedule: learning-rate schedule (of the critic's optimiser for TRPO)
    :param net_arch: ``dict(pi=[...], vf=[...])``; ``pi`` defaults to ``[]`` (linear), ``vf`` to ``[64, 64]``
    :param activation_fn: activation of the hidden layers
    :param log_std_init: initial (and, with ``learn_std=False``, permanent) log standard deviation
    :param learn_std: make the log-std a trainable parameter (SB3's default behaviour)
    :param zero_init: initialise the output layer of the mean to zero (else orthogonal, gain 0.01, as SB3)
    :param with_bias: give the output layer of the mean a bias (the thesis's linear policy had none)
    :param kwargs: other keyword arguments of :class:`~stable_baselines3.common.policies.ActorCriticPolicy`
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        log_std_init: float = -1.0,
        learn_std: bool = False,
        zero_init: bool = True,
        with_bias: bool = False,
        **kwargs: Any,
    ):
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"LinearActorCriticPolicy needs a gymnasium.spaces.Box action space, got {action_space}")
        if kwargs.get("use_sde", False):
            raise ValueError("use_sde=True is not supported by LinearActorCriticPolicy (accepted: False)")
        if net_arch is None:
            net_arch = dict(pi=[], vf=[64, 64])
        elif isinstance(net_arch, dict):
            net_arch = dict(pi=list(net_arch.get("pi", [])), vf=list(net_arch.get("vf", [64, 64])))
        # read by _build(), which the parent constructor calls
        self._learn_std = bool(learn_std)
        self._zero_init = bool(zero_init)
        self._with_bias = bool(with_bias)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            log_std_init=log_std_init,
            **kwargs,
        )

    @property
    def learn_std(self) -> bool:
        """Whether the log-std is a trainable parameter."""
        return self._learn_std

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        assert isinstance(self.action_dist, DiagGaussianDistribution)
        action_net = nn.Linear(self.mlp_extractor.latent_dim_pi, get_action_dim(self.action_space), bias=self._with_bias)
        if self._zero_init:
            nn.init.zeros_(action_net.weight)
            if action_net.bias is not None:
                nn.init.zeros_(action_net.bias)
        else:
            self.init_weights(action_net, gain=0.01)
        self.action_net = action_net
        if not self._learn_std:
            log_std = self.log_std.detach().clone()
            del self.log_std  # the nn.Parameter made by the parent
            self.register_buffer("log_std", log_std)
        # the parent's optimiser holds the replaced parameters
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(learn_std=self._learn_std, zero_init=self._zero_init, with_bias=self._with_bias)
        return data
