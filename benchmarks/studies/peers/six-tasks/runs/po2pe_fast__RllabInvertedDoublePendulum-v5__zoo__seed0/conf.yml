RllabInvertedDoublePendulum-v5:
  n_timesteps: 1000000
  policy: LinearPolicy
  policy_kwargs: dict(log_std_init=-1.0)
  n_envs: 1
  n_episodes: 3
  delta: 0.99
  capacity: 8
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: false
  step_size: 2.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  estimator: pdis
