"""Advantages and value targets of a batch of complete episodes (GAE within each episode, no bootstrap past its end)."""

import numpy as np

from sb3_po2pe.common.validation import check_real


def episodic_advantages(
    rewards: np.ndarray, values: np.ndarray, lengths: np.ndarray, gamma: float, gae_lambda: float
) -> tuple[np.ndarray, np.ndarray]:
    """
    Generalised advantage estimates (Schulman et al., 2016, eq. 16) of complete episodes laid out back to back, with
    the value after each episode's last step taken as 0: an episode ends where it ends, whether it failed or reached
    the horizon (the horizon is part of the task, so nothing is bootstrapped past it).

    For step ``t`` of an episode whose last step is ``e``::

        δ_t = r_t + γ V(s_{t+1}) - V(s_t)   (t < e),    δ_e = r_e - V(s_e)
        A_t = Σ_{k=t}^{e} (γλ)^{k-t} δ_k,            R_t = A_t + V(s_t)

    With ``γ = λ = 1``, ``A_t = Σ_{k=t}^{e} r_k - V(s_t)`` (the return-to-go minus the value) and ``R_t`` is the
    return-to-go. ``R_t`` is SB3's value target (``RolloutBuffer.returns``); the same as
    ``RolloutBuffer.compute_returns_and_advantage`` on these episodes with the last one marked done.

    :param rewards: every step's reward, episode after episode, shape ``(T,)``
    :param values: the critic's value of every step's observation, shape ``(T,)``
    :param lengths: the episodes' lengths (each >= 1), summing to ``T``
    :param gamma: discount γ in (0, 1]
    :param gae_lambda: λ in [0, 1]
    :return: the advantages ``A`` and the value targets ``R``, float64, shape ``(T,)``
    """
    rewards = np.asarray(rewards, dtype=np.float64).reshape(-1)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
    if not 0.0 < check_real("gamma", gamma) <= 1.0:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma!r}")
    if not 0.0 <= check_real("gae_lambda", gae_lambda) <= 1.0:
        raise ValueError(f"gae_lambda must lie in [0, 1], got {gae_lambda!r}")
    if len(lengths) == 0 or lengths.min() < 1:
        raise ValueError(f"lengths: every episode needs at least one step, got {lengths.tolist()}")
    n_steps = int(lengths.sum())
    if rewards.shape != (n_steps,) or values.shape != (n_steps,):
        raise ValueError(
            f"rewards and values must hold sum(lengths) = {n_steps} steps, got {rewards.shape} and {values.shape}"
        )
    ends = np.cumsum(lengths)  # one past each episode's last step
    next_values = np.zeros(n_steps)
    next_values[:-1] = values[1:]
    next_values[ends - 1] = 0.0  # no bootstrap past an episode's end
    deltas = rewards + gamma * next_values - values
    # the steps by episode and by distance to the episode's last step: A then runs backwards over the columns
    episode = np.repeat(np.arange(len(lengths)), lengths)
    to_end = np.repeat(ends - 1, lengths) - np.arange(n_steps)
    table = np.zeros((len(lengths), int(lengths.max())))
    table[episode, to_end] = deltas
    decay = gamma * gae_lambda
    for column in range(1, table.shape[1]):
        table[:, column] += decay * table[:, column - 1]
    advantages = table[episode, to_end]
    return advantages, advantages + values
