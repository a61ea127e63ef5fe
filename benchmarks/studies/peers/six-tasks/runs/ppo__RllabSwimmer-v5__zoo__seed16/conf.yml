RllabSwimmer-v5:
  n_timesteps: 1000000
  policy: sb3_po2pe.zoo.policies.LinearActorCriticPolicy
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))
  n_envs: 8
  n_steps: 512
  batch_size: 256
  gamma: 0.9999
  learning_rate: 0.0006
  gae_lambda: 0.98
