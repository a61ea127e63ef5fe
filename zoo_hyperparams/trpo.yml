# The thesis's TRPO baseline for sb3-contrib's TRPO in the RL Zoo:
# `python -m sb3_po2pe.zoo train --algo trpo --env <id>` uses this file for the ids it lists (and the
# zoo's own trpo.yml for any other id). The zoo's tuned MLP settings, re-keyed to the MuJoCo v5 tasks,
# are in trpo_zoo_mlp.yml (they would collide with the Swimmer-v5 / Hopper-v5 / HalfCheetah-v5 keys
# here): pass `-conf trpo_zoo_mlp.yml` for those.
#
# From the TRPO column of the thesis's Appendix B (tables B.1 to B.4; the n = 50 / n = 11 studies of
# tables B.7 and B.8 are trpo_cartpole_n50.yml and trpo_cartpole_n11.yml):
# - policy: linear, no bias, zero initialisation, fixed log-std ("variance initialization"):
#   sb3_po2pe.zoo.policies.LinearActorCriticPolicy, whose log-std is a buffer (SB3's ActorCriticPolicy
#   always learns it, and TRPO fails on a frozen one). Its critic is an MLP (vf=[64, 64], tanh): the
#   thesis does not describe the value function. For SB3's nearest stock policy (learnable std), use
#   `policy: MlpPolicy` with `policy_kwargs: "dict(net_arch=dict(pi=[], vf=[64, 64]), log_std_init=-1.0)"`.
# - target_kl is the table's "Max KL".
# - Batch: n episodes × horizon 500 steps → n_steps = n × 500 (n_envs: 1). SB3's TRPO collects a fixed
#   number of steps, not n complete episodes as the thesis did, so the batches match only when every
#   episode lasts the full horizon. n_timesteps = 500 iterations × n_steps (exactly 500 iterations).
# - Not in the tables: gamma = gae_lambda = 1 and 10 conjugate-gradient steps (the defaults of the
#   authors' TRPO run script: the objective is the undiscounted return); the critic's optimiser and
#   minibatches are sb3-contrib's defaults except batch_size 500, which divides every n_steps. The
#   authors' baselines policies normalised observations with running statistics; not reproduced here.
# - Rllab* ids: the package's re-implementations of the rllab tasks (horizon 500 built in); plain v5 ids:
#   Gymnasium's tasks with a 500-step horizon through env_kwargs (a mapping, passed to gym.make).

# Table B.1 (Cartpole): Max KL 0.01.
RllabCartPole-v0:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# Table B.3 (Mountain Car): Max KL 0.01.
RllabMountainCar-v0:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# Table B.2 (Inverted Double Pendulum), rllab variant: Max KL 0.001.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# Table B.4 (Swimmer), rllab variant: Max KL 0.01, log-std -1.
RllabSwimmer-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# NOT from the thesis (tables B.5 and B.6 have no TRPO column): the same protocol on Hopper, with the
# log-std of the PO²PE column (-0.5) and Max KL 0.01 (the value of tables B.1, B.3 and B.4).
RllabHopper-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# NOT from the thesis (no TRPO column in table B.6): Half-Cheetah with the PO²PE column's log-std (-0.03)
# and Max KL 0.01.
RllabHalfCheetah-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# Table B.2 (Inverted Double Pendulum) on Gymnasium's InvertedDoublePendulum-v5, horizon 500: Max KL 0.001.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# Table B.4 (Swimmer) on Gymnasium's Swimmer-v5, horizon 500: Max KL 0.01.
Swimmer-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# NOT from the thesis (no TRPO column in table B.5): Hopper-v5, horizon 500, as RllabHopper-v5.
Hopper-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10

# NOT from the thesis (no TRPO column in table B.6): HalfCheetah-v5, horizon 500, as RllabHalfCheetah-v5.
HalfCheetah-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 50000 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 50000  # 100 episodes × 500 steps
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
