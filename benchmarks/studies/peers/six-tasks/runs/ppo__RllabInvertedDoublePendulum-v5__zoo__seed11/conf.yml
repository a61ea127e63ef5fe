RllabInvertedDoublePendulum-v5:
  n_timesteps: 1000000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 1
  n_steps: 128
  batch_size: 128
  gamma: 0.98
  learning_rate: 0.000155454
  ent_coef: 1.05057e-06
  clip_range: 0.4
  n_epochs: 10
  gae_lambda: 0.8
  max_grad_norm: 0.5
  vf_coef: 0.695929
