RllabCartPole-v0:
  n_timesteps: 25000000
  policy: LinearPolicy
  policy_kwargs: dict(log_std_init=-1.0)
  n_envs: 100
  n_episodes: 100
  delta: 0.4
  max_offline_iterations: 10
  bound: max-d2
  line_search: parabola
  shift_return: false
  gamma: 1.0
  callback:
  - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
      max_iterations: 500
