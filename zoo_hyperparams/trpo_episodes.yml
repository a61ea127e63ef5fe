# The thesis's TRPO baseline as the thesis ran it: batches of n complete episodes, one TRPO update each.
# `python -m sb3_po2pe.zoo train --algo trpo_episodes --env <id>` (this file is the default --conf-file of
# --algo trpo_episodes); `python -m benchmarks.compare` runs it as `trpo_episodes`, the TRPO column of the thesis's
# figures (docs/compare.md). The model is sb3_po2pe.episodic_trpo.EpisodicTRPO: sb3-contrib's TRPO whose batches
# are collected by the package's episode collector (the one PO²PE and POIS use) instead of a fixed n_steps rollout.
# The fixed-step variant (n_steps = n × 500, what SB3's TRPO can do) is trpo.yml.
#
# From the TRPO column of the thesis's Appendix B (tables B.1 to B.4; the n = 50 / n = 11 studies of tables B.7
# and B.8 are trpo_episodes_cartpole_n50.yml and trpo_episodes_cartpole_n11.yml):
# - n_episodes is the table's "Number of episodes" (n), 500 iterations ("Max iterations": the callback
#   StopTrainingOnMaxIterations; n_timesteps = iterations × n × horizon 500 only caps the steps).
# - target_kl is the table's "Max KL".
# - policy: linear, no bias, zero initialisation, fixed log-std ("Variance initialization"):
#   sb3_po2pe.zoo.policies.LinearActorCriticPolicy, with an MLP critic [64, 64] (tanh), as trpo.yml. The thesis
#   does not describe the value function; the authors' (baselines' MlpPolicy with no hidden layer) was linear.
# - gamma = gae_lambda = 1 and 10 conjugate-gradient steps: the defaults of the authors' TRPO run script (the
#   objective is the undiscounted return over the horizon). No bootstrap past an episode's end (the horizon is
#   part of the task).
# - n_envs 1 here; learning is the same in law with more environments (a batch is the first n episodes to begin, an
#   unbiased sample), only faster: e.g. `-params n_envs:100` on RllabCartPole-v0 (the native vector env). The
#   comparisons do so on the tasks with a native vector env and record the batches' episodes (with several
#   environments the Monitor file also holds the discarded ones); docs/compare.md.
# - Everything else is sb3-contrib's TRPO (cg_damping 0.1, line search 10 × 0.8, 10 critic epochs at
#   learning rate 1e-3, advantages standardised per batch) except batch_size 500 (the critic's minibatch, as in
#   trpo.yml). The authors' TRPO (OpenAI baselines' trpo_mpi in their fork) differed in these details and
#   normalised observations with running statistics: see docs/reproduction.md ("TRPO").
# - Rllab* ids: the package's re-implementations of the rllab tasks (horizon 500 built in); plain v5 ids:
#   Gymnasium's tasks with a 500-step horizon through env_kwargs (a mapping, passed to gym.make).
# - Seeds (`--seed`) of tables B.1-B.4: 0, 3, 11, 16, 19, 42, 66, 72, 84, 87, 90, 123, 222, 343, 404, 452, 542,
#   875, 943, 999.

# Table B.1 (Cartpole): n 100, Max KL 0.01, variance initialization -1.
RllabCartPole-v0:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.3 (Mountain Car): n 100, Max KL 0.01, variance initialization -1.
RllabMountainCar-v0:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.2 (Inverted Double Pendulum), rllab variant: n 100, Max KL 0.001, variance initialization -1.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.4 (Swimmer), rllab variant: n 100, Max KL 0.01, variance initialization -1.
RllabSwimmer-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# NOT from the thesis (table B.5 has no TRPO column): n 100, the PO²PE column's log-std (-0.5) and
# Max KL 0.01 (the value of tables B.1, B.3 and B.4).
RllabHopper-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# NOT from the thesis (table B.6 has no TRPO column): n 100, the PO²PE column's log-std (-0.03)
# and Max KL 0.01.
RllabHalfCheetah-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.2 (Inverted Double Pendulum) on Gymnasium's InvertedDoublePendulum-v5, horizon 500: Max KL 0.001.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.4 (Swimmer) on Gymnasium's Swimmer-v5, horizon 500: Max KL 0.01.
Swimmer-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# NOT from the thesis (no TRPO column in table B.5): Hopper-v5, horizon 500, as RllabHopper-v5.
Hopper-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# NOT from the thesis (no TRPO column in table B.6): HalfCheetah-v5, horizon 500, as RllabHalfCheetah-v5.
HalfCheetah-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-0.03, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 100
  batch_size: 500
  target_kl: 0.01
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500
