RllabCartPole-v0:
  n_timesteps: 27500000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 11
  n_episodes: 11
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
  - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
      max_iterations: 5000
