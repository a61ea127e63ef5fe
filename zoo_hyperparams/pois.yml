# POIS hyper-parameters for the RL Zoo: `python -m sb3_po2pe.zoo train --algo pois --env <id>`
# (this file is the default --conf-file of --algo pois; see docs/zoo.md and docs/pois.md).
#
# One entry per task, from the POIS column of the thesis's Appendix B (tables B.1 to B.6), the same task ids as
# po2pe.yml. Common to every table: linear policy without bias, zero initialisation, fixed log-std ("variance
# initialization"), "line search" (the original's parabolic line search), max offline iterations 10, γ = 1 and
# the "max-d2" bound (the original run script's default; the stored logs satisfy Bound = ReturnMeanIW -
# sqrt((1 - δ)/(δ ESSRenyi)) max |R|), horizon H = 500, 500 iterations. δ is the table's.
#
# - n_timesteps = iterations × episodes × horizon (500 × 100 × 500 = 2.5e7): the largest budget the thesis's
#   iterations can use. Episodes that end before the horizon use fewer steps, so the callback
#   StopTrainingOnMaxIterations ends the run at the thesis's iteration count; `-n` still caps the steps.
#   (The original code's loop ran max_iters - 1 = 499 iterations.)
# - The small-batch studies of §5.2 use the same env ids with other settings and live in their own files (the zoo
#   keys by env id only): pois_cartpole_n50.yml (B.7) and pois_cartpole_n11.yml (B.8), used with `-conf <file>`.
# - Rllab* ids are the package's re-implementations of the thesis's rllab tasks (horizon 500 built in); the plain
#   Gymnasium v5 ids are the modern descendants of the MuJoCo ones (not the same tasks), run with the same
#   settings and a 500-step horizon through env_kwargs.
# - Seeds (`--seed`) of tables B.1-B.4: 0, 3, 11, 16, 19, 42, 66, 72, 84, 87, 90, 123, 222, 343, 404, 452, 542, 875,
#   943, 999; of tables B.5-B.6: the first 10 of them.

# Not from the thesis: any other task (e.g. Pendulum-v1). The max-d2 bound accepts returns of any sign.
default:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.4
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0

# Table B.1 (Cartpole).
RllabCartPole-v0:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.4
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.3 (Mountain Car; reward -1 + height: the returns are negative, which max-d2 handles
# through max |R|; the table gives no shift for POIS).
RllabMountainCar-v0:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.9
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.2 (Inverted Double Pendulum), rllab variant.
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.1
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.4 (Swimmer), rllab variant. Variance initialization: the table says -1; the original POIS logs
# were made with -0.6 (their file names say [pois,-0.6]). The table's value is used here; pass
# `-params "policy_kwargs:dict(log_std_init=-0.6)"` for the logged one.
RllabSwimmer-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.8
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.5 (Hopper), rllab variant.
RllabHopper-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-0.5)"
  n_envs: 1
  n_episodes: 100
  delta: 0.99
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.6 (Half-Cheetah), rllab variant.
RllabHalfCheetah-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-0.03)"
  n_envs: 1
  n_episodes: 100
  delta: 0.99
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.2 (Inverted Double Pendulum) on Gymnasium's InvertedDoublePendulum-v5, horizon 500.
InvertedDoublePendulum-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.1
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.4 (Swimmer) on Gymnasium's Swimmer-v5, horizon 500. log-std -1 as in the table (the original
# logs had -0.6, see RllabSwimmer-v5).
Swimmer-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 100
  delta: 0.8
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.5 (Hopper) on Gymnasium's Hopper-v5, horizon 500.
Hopper-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-0.5)"
  n_envs: 1
  n_episodes: 100
  delta: 0.99
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500

# Table B.6 (Half-Cheetah) on Gymnasium's HalfCheetah-v5, horizon 500.
HalfCheetah-v5:
  n_timesteps: !!float 2.5e7  # 500 iterations × 100 episodes × 500 steps
  env_kwargs: {max_episode_steps: 500}
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-0.03)"
  n_envs: 1
  n_episodes: 100
  delta: 0.99
  max_offline_iterations: 10
  bound: "max-d2"
  line_search: "parabola"
  shift_return: false
  gamma: 1.0
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 500
