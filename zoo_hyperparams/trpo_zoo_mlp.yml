# The RL Zoo's tuned TRPO settings for MuJoCo (rl_zoo3 2.9.2, hyperparams/trpo.yml, keys Ant-v4 ...
# Swimmer-v4, which inherit its pybullet defaults), re-keyed to Gymnasium's v5 tasks. The zoo ships no
# v5 keys: a v5 id would silently fall back to its `default:` (MlpPolicy, nothing tuned).
# `python -m sb3_po2pe.zoo train --algo trpo --env Hopper-v5 -conf trpo_zoo_mlp.yml`
#
# These are the zoo's protocol, not the thesis's: MLP policy with learnable std, normalised observations
# and rewards, 2 envs, Gymnasium's default horizon (1000 steps), discounted returns. They are in a file of
# their own because trpo.yml keys the thesis's linear TRPO by the same v5 ids. They were tuned on v4, and v5
# fixes bugs and changes details of the tasks (see Gymnasium's version history of each), so on v5 they
# are a starting point, not tuned values. The zoo has no TRPO entry for InvertedDoublePendulum.

# zoo: Ant-v4 (tuned)
Ant-v5:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: "MlpPolicy"
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3

# zoo: HalfCheetah-v4 (tuned)
HalfCheetah-v5:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: "MlpPolicy"
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3
  target_kl: 0.04

# zoo: Hopper-v4 (tuned)
Hopper-v5:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: "MlpPolicy"
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3

# zoo: Walker2d-v4 (tuned)
Walker2d-v5:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: "MlpPolicy"
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3

# zoo: Humanoid-v4 (not marked tuned in the zoo)
Humanoid-v5:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 2e6
  policy: "MlpPolicy"
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3

# zoo: Swimmer-v4 (tuned)
Swimmer-v5:
  normalize: true
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: "MlpPolicy"
  batch_size: 128
  n_steps: 1024
  gamma: 0.9999
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3
