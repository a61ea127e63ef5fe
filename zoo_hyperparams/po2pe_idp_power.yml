# PO²PE with power objectives h = R^β on the Inverted Double Pendulum (thesis §5.3, table B.9).
# The study runs β = power ∈ {0.1, 0.5, 1, 2, 4}; this file holds β = 1 and each run sets its β on the
# command line, e.g. for β = 0.5:
#   python -m sb3_po2pe.zoo train --algo po2pe --env RllabInvertedDoublePendulum-v5 \
#       -conf po2pe_idp_power.yml -params power:0.5 --seed 0
# (a bare file name is looked up among the package's files; a path works too). The zoo numbers runs per
# env id (logs/po2pe/<env>_<N>), not per β: give each β its own log folder (`-f logs/power_0.5`) to keep
# the runs apart for the plotting scripts. Seeds of table B.9: 0, 19, 42, 66, 72.
# Settings as table B.2; step_size 2.0 (original code, design notes).

# Table B.9 (Inverted Double Pendulum, power study), rllab variant.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.99
  capacity: 1
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: false
  step_size: 2.0
  power: 1.0  # β: override with -params power:<β>
  alpha: 2.0
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.9 (Inverted Double Pendulum, power study) on Gymnasium's InvertedDoublePendulum-v5, horizon 500.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.99
  capacity: 1
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: false
  step_size: 2.0
  power: 1.0  # β: override with -params power:<β>
  alpha: 2.0
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500
