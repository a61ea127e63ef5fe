RllabCartPole-v0:
  n_timesteps: 1000000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 1
  n_steps: 32
  batch_size: 32
  gamma: 0.999
  learning_rate: 0.000222425
  ent_coef: 1.37976e-07
  clip_range: 0.4
  n_epochs: 5
  gae_lambda: 0.9
  max_grad_norm: 0.3
  vf_coef: 0.19816
