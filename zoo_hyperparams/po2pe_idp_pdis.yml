# PDIS-PO²PE on the Inverted Double Pendulum (thesis §5.4, Figure 5.9, table B.10): PO²PE with the
# per-decision estimator (IS method "pdis", bound "pdis-max"; estimator: pdis, see docs/pdis.md):
#   python -m sb3_po2pe.zoo train --algo po2pe --env RllabInvertedDoublePendulum-v5 -conf po2pe_idp_pdis.yml --seed 0
# (a bare file name is looked up among the package's files; a path works too). The IS column of table B.10 is the
# RllabInvertedDoublePendulum-v5 entry of po2pe.yml (table B.2); give each estimator its own log folder
# (`-f logs/pdis`) to keep the runs apart for the plotting scripts. Seeds of table B.10: 0, 3, 11, 16, 19, 42, 66,
# 72, 84, 87. Settings as table B.2 (α = 2, h = Id, which the per-decision estimator requires); step_size 2.0
# (original code, design notes); the same trust region (max_log_divergence, default) as the IS entry.

# Table B.10 (Inverted Double Pendulum, PDIS estimator), rllab variant.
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
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  estimator: "pdis"
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.10 (Inverted Double Pendulum, PDIS estimator) on Gymnasium's InvertedDoublePendulum-v5, horizon 500.
# shift_return true, unlike the table: v5 pays no alive bonus on the terminating step, whose reward can then be
# negative, and the per-decision estimator needs r_t >= 0 (rewards translated by their minimum over the memory).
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
  shift_return: true  # see above
  step_size: 2.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  estimator: "pdis"
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500
