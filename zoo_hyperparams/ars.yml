# sb3-contrib ARS (Augmented Random Search, linear policy), a peer a user would pick today:
# `python -m sb3_po2pe.zoo train --algo ars --env <id> -conf ars.yml`; the `peers` study of
# `python -m benchmarks.compare` runs it (docs/compare.md).
#
# NOT from the thesis. The settings measured in the issue "Beyond the thesis" (issue 10): linear policy
# without bias (sb3-contrib's LinearPolicy, zero initialisation: zero_policy), n_delta 2 directions per
# update (1 on the Swimmers, as the zoo's own Swimmer entry), n_top = n_delta, delta_std 0.02, learning_rate
# 0.02, one episode per candidate, no alive-bonus offset, no observation normalisation. ARS explores in
# parameter space: its policy is deterministic, so there is no log-std to match the other algorithms'.
# n_timesteps 1e6: the equal-steps budget of the peers study at --budget short (the study overrides it).

# Table B.1 (Cartpole) task.
RllabCartPole-v0:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Table B.3 (Mountain Car) task.
RllabMountainCar-v0:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Table B.2 (Inverted Double Pendulum) task, rllab variant.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Table B.4 (Swimmer) task, rllab variant.
RllabSwimmer-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 1
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Table B.5 (Hopper) task, rllab variant.
RllabHopper-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Table B.6 (Half-Cheetah) task, rllab variant.
RllabHalfCheetah-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Gymnasium's InvertedDoublePendulum-v5, horizon 500.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Gymnasium's Swimmer-v5, horizon 500.
Swimmer-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 1
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Gymnasium's Hopper-v5, horizon 500.
Hopper-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true

# Gymnasium's HalfCheetah-v5, horizon 500.
HalfCheetah-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(with_bias=False)"
  n_envs: 1
  n_delta: 2
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true
