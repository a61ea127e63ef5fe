RllabHalfCheetah-v5:
  n_timesteps: 1000000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 4
  n_steps: 128
  batch_size: 64
  gamma: 0.98
  learning_rate: 2.0633e-05
  ent_coef: 0.000401762
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.92
  max_grad_norm: 0.8
  vf_coef: 0.58096
