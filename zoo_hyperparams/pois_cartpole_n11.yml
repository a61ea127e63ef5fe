# POIS with small batches on Cartpole, n = 11 episodes per iteration (thesis §5.2, table B.8):
# `python -m sb3_po2pe.zoo train --algo pois --env RllabCartPole-v0 -conf pois_cartpole_n11.yml`
# (a bare file name is looked up among the package's files; a path works too).
# As table B.1 except: 5000 iterations of 11 episodes.
# Seeds of table B.8: 0, 3, 11, 16, 19, 42, 66, 72, 84, 87.

# Table B.8 (Cartpole, n = 11).
RllabCartPole-v0:
  n_timesteps: !!float 2.75e7  # 5000 iterations × 11 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 11
  delta: 0.4
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 5000
