# sb3-contrib TRPO with modern settings, a peer a user would pick today instead of the thesis's TRPO column
# (trpo.yml): `python -m sb3_po2pe.zoo train --algo trpo --env <id> -conf trpo_modern.yml`; the `peers` study
# of `python -m benchmarks.compare` runs it (docs/compare.md).
#
# NOT from the thesis. The settings measured in the issue "Beyond the thesis" (issue 10): short batches
# (n_steps 5000, about 10 full-length episodes), gamma 0.99, GAE lambda 0.95, target_kl 0.01, an MLP critic
# [64, 64], and the thesis's actor: linear, no bias, zero initialisation, fixed log-std
# (sb3_po2pe.zoo.policies.LinearActorCriticPolicy, log-std of the task's PO²PE column in po2pe.yml).
# Everything else is sb3-contrib's default (cg_max_steps 15, n_critic_updates 10, learning_rate 1e-3 of the
# critic) except batch_size 500, which divides n_steps. No observation normalisation.
# n_timesteps 1e6: the equal-steps budget of the peers study at --budget short (the study overrides it).

# Table B.1 (Cartpole) task; log-std -1.0 as po2pe.yml.
RllabCartPole-v0:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Table B.3 (Mountain Car) task; log-std -1.0 as po2pe.yml.
RllabMountainCar-v0:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Table B.2 (Inverted Double Pendulum) task, rllab variant; log-std -1.0 as po2pe.yml.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Table B.4 (Swimmer) task, rllab variant; log-std -1.0 as po2pe.yml.
RllabSwimmer-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Table B.5 (Hopper) task, rllab variant; log-std -0.5 as po2pe.yml.
RllabHopper-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Table B.6 (Half-Cheetah) task, rllab variant; log-std -0.03 as po2pe.yml.
RllabHalfCheetah-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Gymnasium's InvertedDoublePendulum-v5, horizon 500; log-std -1.0 as po2pe.yml.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Gymnasium's Swimmer-v5, horizon 500; log-std -1.0 as po2pe.yml.
Swimmer-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Gymnasium's Hopper-v5, horizon 500; log-std -0.5 as po2pe.yml.
Hopper-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01

# Gymnasium's HalfCheetah-v5, horizon 500; log-std -0.03 as po2pe.yml.
HalfCheetah-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5000
  batch_size: 500
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01
