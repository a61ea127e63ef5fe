RllabCartPole-v0:
  n_timesteps: 25000000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 100
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
  - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
      max_iterations: 500
