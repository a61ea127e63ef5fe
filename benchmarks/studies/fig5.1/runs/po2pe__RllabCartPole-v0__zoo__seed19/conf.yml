RllabCartPole-v0:
  n_timesteps: 25000000
  policy: LinearPolicy
  policy_kwargs: dict(log_std_init=-1.0)
  n_envs: 100
  n_episodes: 100
  delta: 0.75
  capacity: 1
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: false
  step_size: 1.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  callback:
  - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
      max_iterations: 500
