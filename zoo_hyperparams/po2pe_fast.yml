# PO²PE beyond the thesis: named configurations that learn faster at equal environment steps (issue 10,
# docs/beyond-the-thesis.md). NOT the thesis's settings (those are po2pe.yml, the default): opt in with
#     python -m sb3_po2pe.zoo train --algo po2pe --env RllabCartPole-v0 -conf po2pe_fast.yml
# Every entry is its task's po2pe.yml entry with the changes named in its comment, measured with 5 seeds at
# equal environment steps against the reference and against sb3-contrib TRPO (modern settings) and ARS
# (docs/beyond-the-thesis.md gives the tables and the commands).
#
# What the measurements found (docs/beyond-the-thesis.md):
# - smaller batches are the main lever: the divergence threshold caps the step per batch, not per sample,
#   so n = 5-10 episodes make 10-20 times more updates per sample than n = 100 for the same trust region;
# - on the Cartpole, reusing the last C = 5 batches through the mixture (capacity) keeps those small
#   batches from getting stuck on some seeds (with C = 1, one seed in five stalls);
# - with C = 1 and J = 1 δ has no effect at all (the penalty's gradient vanishes at the start of every
#   offline optimisation and the divergence rule ignores the bound's value).

# Table B.1 (Cartpole) with n = 5 episodes a batch, a memory of C = 5 batches and the control variate in the search
# gradient (control_variate: true, 2026-12-18). Without it (the entry until then) the six-task peers study's five
# seeds ended at 4763 [4592, 4895], below modern TRPO's 4953 [4920, 4982]; with it, on one env at 1M steps
# (docs/beyond-the-thesis.md), 4914 [4836, 4973] on those seeds (0, 3, 11, 16, 19; the study's runs of it) and
# 4801 [4695, 4887] on five others (1, 2, 4, 5, 6), +378 [127, 660] seed by seed over the ten, 4500 on 10/10 seeds
# (9/10 without).
RllabCartPole-v0:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 5
  delta: 0.75
  capacity: 5
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: false
  step_size: 1.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  control_variate: true

# Table B.3 (Mountain Car) with n = 5 episodes a batch, a memory of C = 5 batches and h = (R - min R)^2 (power 2;
# the table's shift kept: the returns are negative). Screened on one environment at 1M steps, seeds 0 and 1
# (docs/beyond-the-thesis.md): -59 (-59, -58), -70 reached after 89k steps, against -62 (-64, -59) and 199k with
# h = R - min R, and -72.7 [-92.3, -60.9] for the reference (seeds 0, 3, 11, peers). In the six-task peers study
# (seeds 0, 3, 11): -59.4 [-61.4, -58.3], -70 after 113k steps, against modern TRPO's -62.7 [-64.1, -61.5] and 253k.
RllabMountainCar-v0:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 5
  delta: 0.9
  capacity: 5
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: true
  step_size: 2.0
  power: 2.0
  alpha: 2.0
  gamma: 1.0

# Table B.4 (Swimmer) with n = 20 episodes a batch and a trust region of max_log_divergence = 300 (the
# reference's 88.72 is the float32 overflow threshold of the original code): the episodes are 500 steps long and
# never end early, so log D of a useful step is larger than on the Cartpole. Screened with 5 seeds at 1M steps
# (docs/beyond-the-thesis.md): 78 [73, 82] against 69 [43, 85] for n = 10 (one seed of five stalled at 17) and 28
# for the reference. h = (R - min R)^2 (power 2): on the native vector env, seeds 0 and 1, 1M steps, 83 (83, 83)
# against 81 (80, 82) with power 1, 80 reached after 591k steps against 778k; PDIS (18), a threshold of 600 (3)
# and n = 10, C = 2 (51) were worse on seed 0. The control variate (control_variate: true) with n = 10 gave 85.0
# [82.5, 87.3] against this entry's 75.7 on the native env (6 seeds), but on one env (seeds 0, 3, 11) 63.1 against
# 83.2 (seed 3 stalled); with n = 20 it did not help on one env either: not adopted.
# 2026-12-18: per-decision importance sampling (estimator: pdis, h = R: power 1) on r - min r with its baseline per
# time step (control_variate: true; docs/pdis.md, P.10). One env, 1M steps, the peers' seeds 0, 3, 11, 16, 19: 91.0
# [90.7, 91.2], 90 on every seed (after 564k [511k, 618k] steps on average), against 76.5 [61.7, 85.9] for the entry before
# (the trajectory-wise estimator with h = (R - min R)^2, variant fast_no_pdis_cv) in the peers study; on seeds 1, 2,
# 4, 5, 6 chosen before the runs 90.6 [90.1, 91.1] against 62.2 [31.6, 81.3] (+28.5 [9.2, 59.2] seed by seed). n = 10
# and n = 5 reach 90 sooner (460k, 400k on the peers' seeds) and end a little lower (90.8, 90.5; their seeds 3 and 0
# end at 89.6 and 88.2). Modern TRPO: 93.9, 90 after 354k. The paragraph above is the entry before's evidence.
# 2026-12-18, evening (the paragraph above is the threshold-300 entry's evidence): the divergence threshold moves
# linearly from 600 to 60 over learn() (max_log_divergence_final,
# variant fast_pdis_cv_threshold600to60): on the peers' seeds 91.4 [91.1, 91.8], +0.5 [+0.2, +0.7] seed by seed, 90
# after 544k; on seeds 1, 2, 4, 5, 6 chosen before the runs 91.2 [90.8, 91.4], +0.5 [-0.1, +1.1], 90 after 541k
# against 610k (docs/beyond-the-thesis.md, Swimmer). Eight other changes aimed at the plateau near 91 were level or
# worse, among them the advantage credit on a learned value (the Hopper's entry).
RllabSwimmer-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 20
  delta: 0.99
  capacity: 1
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: true
  step_size: 1.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  max_log_divergence: 600.0
  max_log_divergence_final: 60.0
  estimator: "pdis"
  control_variate: true

# Table B.2 (double pendulum) with per-decision importance sampling (estimator: pdis, thesis §5.4; it needs h = R,
# power 1), n = 3 episodes a batch and a memory of C = 8 batches (2026-12-18). One env, 1M steps: 3741 [3496, 3945]
# over seeds 0-6, 11, 16, 19 against 3125 [2840, 3394] for n = 5, C = 5 (+616 [276, 977] seed by seed; +927
# [309, 1410] on seeds 1, 2, 4, 5, 6 chosen before the runs); 4000 on 9 of 10 seeds against 2; 4500 on none
# (docs/beyond-the-thesis.md). Before: n = 5, C = 5 with PDIS, and before that the trajectory-wise estimator with
# h = R^2 (variant fast_is_power2; 2140 [1445, 2834] against 3390 [3087, 3609] with PDIS on the peers' seeds). Not
# better: max_log_divergence 150 (level) or 300 (two seeds of five collapse), n = 3 with C = 5 (-399 on three seeds);
# after the change, on the peers' seeds: max_log_divergence 44.36 (-86), delta 0.9 (-832, one seed collapses), delta
# 0.999 (-1038, two seeds stall) and the step to the threshold by bisection (+6 [-724, 781], level).
RllabInvertedDoublePendulum-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-1.0)"
  n_envs: 1
  n_episodes: 3
  delta: 0.99
  capacity: 8
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: false
  step_size: 2.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  estimator: pdis

# Table B.6 (Half-Cheetah) with n = 5 episodes a batch, a memory of C = 5 batches and h = (R - min R)^2 (power 2;
# the table's shift kept: the returns start negative). Screened on the native vector env at 1M steps, seeds 0 and 1
# (docs/beyond-the-thesis.md): 303 (243, 363) against 282 (135, 428) with power 1 and 97 (77, 117) for the reference.
# In the six-task peers study (one environment, seeds 0, 3, 11, another machine): 148 [14, 250], against the
# reference's 144 and modern TRPO's 1736 [1423, 1939]; six further changes screened there, none reaching 500.
RllabHalfCheetah-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-0.03)"
  n_envs: 1
  n_episodes: 5
  delta: 0.7
  capacity: 5
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: true
  step_size: 1.0
  power: 2.0
  alpha: 2.0
  gamma: 1.0

# Table B.5 (Hopper) with n = 5 episodes a batch and a memory of C = 5 batches (the Cartpole's change; h = R as the
# table). Not competitive, and not better than the thesis's settings: on the native vector env at 1M steps
# (docs/beyond-the-thesis.md, "Where it still falls short") 130 on seed 0 against the reference's 74 [66, 82]
# (seeds 0, 1) and 87 [77, 98] with h = R^2; in the six-task peers study (one env, seeds 0, 3, 11) 88.3 [33.4, 164.2]
# against the reference's 104 [88, 122] and modern TRPO's 366 [364, 370]. No screened change helps on this task:
# PDIS on r - min r (variant fast_pdis_shift, one env, 1M steps) gave +75 [33, 124] on the peers' seeds 0, 3, 11, 16,
# 19 but -20.9 [-73.6, 22.2] on seeds 1, 2, 4, 5, 6 chosen before the runs (+26.9 [-17.2, 70.9] over the ten).
# The paragraph above is the entry before's evidence. 2026-12-18, evening: PDIS on r - min r with its per-time-step
# baseline and the advantage credit (per_step_credit: advantage, credit_discount 0.99: each action credited with a
# per-decision GAE, λ 0.95, on a learned V(s, t), TRPO's critic and discount; docs/pdis.md, P.13; variant
# fast_pdis_adv). One env, 1M steps, the peers' seeds 0, 3, 11, 16, 19: 310.6 [240.3, 355.4] (315.2, 362.5, 351.5,
# 174.6, 348.9) against 87.2 for the entry before, +223.4 [+123.4, +300.1] seed by seed; 350 on 4 of 5 seeds
# (679k-977k); on seeds 1, 2, 4, 5, 6 chosen before the runs 351.2 [344.9, 360.7] against 95 for the entry before,
# +256.7 [+223.2, +292.7], 350 on 5 of 5 (619k-958k). Modern TRPO: 368 [363, 375], 350 after 441k; PPO 385, 247k.
RllabHopper-v5:
  n_timesteps: !!float 1e6
  policy: "LinearPolicy"
  policy_kwargs: "dict(log_std_init=-0.5)"
  n_envs: 1
  n_episodes: 5
  delta: 0.99
  capacity: 5
  inner_iterations: 1
  max_offline_iterations: 10
  penalization: true
  shift_return: true
  step_size: 1.0
  power: 1.0
  alpha: 2.0
  gamma: 1.0
  estimator: "pdis"
  control_variate: true
  per_step_credit: "advantage"
  credit_discount: 0.99
