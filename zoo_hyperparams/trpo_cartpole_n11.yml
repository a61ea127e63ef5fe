# The thesis's TRPO with small batches on Cartpole, n = 11 episodes per iteration (table B.8):
# `python -m sb3_po2pe.zoo train --algo trpo --env RllabCartPole-v0 -conf trpo_cartpole_n11.yml`
# Settings as in trpo.yml (see its header) except: 5000 iterations of 11 × 500 steps, Max KL 0.001.

# Table B.8 (Cartpole, n = 11): Max KL 0.001.
RllabCartPole-v0:
  n_timesteps: !!float 2.75e7  # 5000 iterations × 5500 steps
  policy: "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[], vf=[64, 64]))"
  n_envs: 1
  n_steps: 5500  # 11 episodes × 500 steps
  batch_size: 500
  target_kl: 0.001
  gamma: 1.0
  gae_lambda: 1.0
  cg_max_steps: 10
