# The thesis's TRPO with small batches on Cartpole, n = 11 episodes per iteration (table B.8), as the thesis ran it:
# `python -m sb3_po2pe.zoo train --algo trpo_episodes --env RllabCartPole-v0 -conf trpo_episodes_cartpole_n11.yml`
# Settings as in trpo_episodes.yml (see its header) except: 5000 iterations of 11 complete episodes, Max KL 0.001.
# Seeds of table B.8: 0, 3, 11, 16, 19, 42, 66, 72, 84, 87.

# Table B.8 (Cartpole, n = 11): Max KL 0.001, variance initialization -1.
RllabCartPole-v0:
  n_timesteps: !!float 2.75e7  # 5000 iterations × 11 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 11
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 5000
