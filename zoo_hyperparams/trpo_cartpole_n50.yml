# The thesis's TRPO with small batches on Cartpole, n = 50 episodes per iteration (table B.7):
# `python -m sb3_po2pe.zoo train --algo trpo --env RllabCartPole-v0 -conf trpo_cartpole_n50.yml`
# Settings as in trpo.yml (see its header) except: 1000 iterations of 50 × 500 steps, Max KL 0.001.

# Table B.7 (Cartpole, n = 50): Max KL 0.001.
RllabCartPole-v0:
  n_timesteps: !!float 2.5e7  # 1000 iterations × 25000 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 25000  # 50 episodes × 500 steps
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
