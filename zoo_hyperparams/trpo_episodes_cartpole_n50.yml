# The thesis's TRPO with small batches on Cartpole, n = 50 episodes per iteration (table B.7), as the thesis ran it:
# `python -m sb3_po2pe.zoo train --algo trpo_episodes --env RllabCartPole-v0 -conf trpo_episodes_cartpole_n50.yml`
# Settings as in trpo_episodes.yml (see its header) except: 1000 iterations of 50 complete episodes, Max KL 0.001.
# Seeds of table B.7: 0, 3, 11, 16, 19, 42, 66, 72, 84, 87.

# Table B.7 (Cartpole, n = 50): Max KL 0.001, variance initialization -1.
RllabCartPole-v0:
  n_timesteps: !!float 2.5e7  # 1000 iterations × 50 episodes × 500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_episodes: 50
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
  callback:
    - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
        max_iterations: 1000
