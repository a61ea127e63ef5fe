# SB3 PPO, the peer most users would try first: `python -m sb3_po2pe.zoo train --algo ppo --env <id> -conf ppo.yml`;
# the `peers` study of `python -m benchmarks.compare` runs it as `ppo` (docs/compare.md).
#
# NOT from the thesis. Each entry is the RL Zoo's tuned PPO entry (rl_zoo3 2.9.2, hyperparams/ppo.yml) for the
# nearest Gymnasium task, named in the entry's comment, with these departures, the same for every entry:
# - policy: the thesis's actor as for the other peers, linear, no bias, zero initialisation, fixed log-std of the
#   task's PO²PE column in po2pe.yml (sb3_po2pe.zoo.policies.LinearActorCriticPolicy), with an MLP critic [64, 64],
#   tanh, as trpo_modern.yml, instead of the zoo's MlpPolicy (its architecture, activation, log_std_init, ortho_init
#   and, on Mountain Car, gSDE: a fixed-std linear actor has no state-dependent noise). With a fixed std the entropy
#   is a constant, so ent_coef has no effect; it is kept as the zoo's.
# - no `normalize` (the zoo normalises observations and rewards with VecNormalize): every peer of the comparisons
#   sees the raw observations and rewards.
# - n_envs 1 (the comparisons read one Monitor file a run), with n_steps multiplied by the zoo's n_envs so that a
#   rollout holds the zoo's number of steps.
# - batch_size no larger than the rollout: where the zoo's exceeds n_steps × n_envs, SB3 uses the whole rollout as
#   one minibatch anyway; it is written as the rollout's size, which changes nothing but SB3's warning.
# - the horizon is 500 steps (the package's Rllab tasks; env_kwargs for the plain v5 ids), not Gymnasium's 1000,
#   and the Rllab tasks differ from the zoo's v2/v4 ones (docs/tasks.md): the settings are the zoo's starting
#   point, not values tuned for these tasks.
# n_timesteps 1e6: the equal-steps budget of the peers study at --budget short (the study overrides it).

# Table B.1 (Cartpole) task; zoo: InvertedPendulum-v2 (the zoo's tuned MuJoCo block), the continuous cart-pole
# balancing task nearest to the Cartpole (CartPole-v1 has discrete actions); log-std -1.0 as po2pe.yml; batch_size
# 32: the zoo's 64 exceeds the rollout.
RllabCartPole-v0:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 32
  batch_size: 32
  gamma: 0.999
  learning_rate: !!float 0.000222425
  ent_coef: !!float 1.37976e-07
  clip_range: 0.4
  n_epochs: 5
  gae_lambda: 0.9
  max_grad_norm: 0.3
  vf_coef: 0.19816

# Table B.3 (Mountain Car) task; zoo: MountainCarContinuous-v0 (tuned); the zoo's gSDE and log_std_init -3.29 are
# replaced by the fixed std; log-std -1.0 as po2pe.yml; batch_size 8: the zoo's 256 exceeds the rollout.
RllabMountainCar-v0:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 8
  batch_size: 8
  gamma: 0.9999
  learning_rate: !!float 7.77e-05
  ent_coef: 0.00429
  clip_range: 0.1
  n_epochs: 10
  gae_lambda: 0.9
  max_grad_norm: 5
  vf_coef: 0.19

# Table B.2 (Inverted Double Pendulum) task, rllab variant; zoo: InvertedDoublePendulum-v2 (the zoo's tuned MuJoCo
# block); log-std -1.0 as po2pe.yml; batch_size 128: the zoo's 512 exceeds the rollout.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 128
  batch_size: 128
  gamma: 0.98
  learning_rate: !!float 0.000155454
  ent_coef: !!float 1.05057e-06
  clip_range: 0.4
  n_epochs: 10
  gae_lambda: 0.8
  max_grad_norm: 0.5
  vf_coef: 0.695929

# Table B.4 (Swimmer) task, rllab variant; zoo: Swimmer-v4 (tuned; the zoo's MuJoCo defaults otherwise, i.e. SB3's
# PPO defaults); log-std -1.0 as po2pe.yml; n_steps 4096 = the zoo's 1024 × its n_envs 4.
RllabSwimmer-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 4096
  batch_size: 256
  gamma: 0.9999
  learning_rate: !!float 0.0006
  gae_lambda: 0.98

# Table B.5 (Hopper) task, rllab variant; zoo: Hopper-v4 (tuned); the zoo's actor and critic were [256, 256] ReLU
# with log_std_init -2; log-std -0.5 as po2pe.yml.
RllabHopper-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 512
  batch_size: 32
  gamma: 0.999
  learning_rate: !!float 9.80828e-05
  ent_coef: 0.00229519
  clip_range: 0.2
  n_epochs: 5
  gae_lambda: 0.99
  max_grad_norm: 0.7
  vf_coef: 0.835671

# Table B.6 (Half-Cheetah) task, rllab variant; zoo: HalfCheetah-v4 (tuned); the zoo's actor and critic were [256,
# 256] ReLU with log_std_init -2; log-std -0.03 as po2pe.yml.
RllabHalfCheetah-v5:
  n_timesteps: !!float 1e6
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 512
  batch_size: 64
  gamma: 0.98
  learning_rate: !!float 2.0633e-05
  ent_coef: !!float 0.000401762
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.92
  max_grad_norm: 0.8
  vf_coef: 0.58096

# Gymnasium's InvertedDoublePendulum-v5, horizon 500; zoo: InvertedDoublePendulum-v2 (the zoo's tuned MuJoCo
# block); log-std -1.0 as po2pe.yml; batch_size 128: the zoo's 512 exceeds the rollout.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 128
  batch_size: 128
  gamma: 0.98
  learning_rate: !!float 0.000155454
  ent_coef: !!float 1.05057e-06
  clip_range: 0.4
  n_epochs: 10
  gae_lambda: 0.8
  max_grad_norm: 0.5
  vf_coef: 0.695929

# Gymnasium's Swimmer-v5, horizon 500; zoo: Swimmer-v4 (tuned; the zoo's MuJoCo defaults otherwise, i.e. SB3's PPO
# defaults); log-std -1.0 as po2pe.yml; n_steps 4096 = the zoo's 1024 × its n_envs 4.
Swimmer-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 4096
  batch_size: 256
  gamma: 0.9999
  learning_rate: !!float 0.0006
  gae_lambda: 0.98

# Gymnasium's Hopper-v5, horizon 500; zoo: Hopper-v4 (tuned); the zoo's actor and critic were [256, 256] ReLU with
# log_std_init -2; log-std -0.5 as po2pe.yml.
Hopper-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 512
  batch_size: 32
  gamma: 0.999
  learning_rate: !!float 9.80828e-05
  ent_coef: 0.00229519
  clip_range: 0.2
  n_epochs: 5
  gae_lambda: 0.99
  max_grad_norm: 0.7
  vf_coef: 0.835671

# Gymnasium's HalfCheetah-v5, horizon 500; zoo: HalfCheetah-v4 (tuned); the zoo's actor and critic were [256, 256]
# ReLU with log_std_init -2; log-std -0.03 as po2pe.yml.
HalfCheetah-v5:
  n_timesteps: !!float 1e6
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 512
  batch_size: 64
  gamma: 0.98
  learning_rate: !!float 2.0633e-05
  ent_coef: !!float 0.000401762
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.92
  max_grad_norm: 0.8
  vf_coef: 0.58096
