RllabCartPole-v0:
  n_timesteps: 1000000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 10
  n_steps: 500
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01
