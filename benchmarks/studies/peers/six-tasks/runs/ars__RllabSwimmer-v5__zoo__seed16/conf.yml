RllabSwimmer-v5:
  n_timesteps: 1000000
  policy: LinearPolicy
  policy_kwargs: dict(with_bias=False)
  n_envs: 2
  n_delta: 1
  delta_std: 0.02
  learning_rate: 0.02
  n_eval_episodes: 1
  zero_policy: true
