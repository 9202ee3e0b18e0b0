# SAC of Stable-Baselines-JAX (sbx-rl, in the [train] extra): `furuta-gym train --algo sbx_sac`. The same
# algorithm and settings as sac.yml (Furuta-v0: 150,000 steps, validation selection at 110k..150k on 100
# rigs of benchmark seed 1) with the whole update compiled by XLA: a gradient step costs ~1.1 ms against
# SB3's ~4 ms on this 2-core machine (bench/bench_algos.py), and the command, benchmark included, takes
# 8 min 23 s alone against SB3's ~16 min.
# Measured (README, issue 14; the default benchmark's 500 randomized rigs): seeds 0 / 1 96.8 % / 91.0 %
# (SB3's sac.yml: 98.2 % / 97.8 %). Also tried: a learning rate falling to 3e-4 after 2/3 of the run
# (learning_rate: step_1e-3_3e-4_0.67) kept validation at 73-87 % (stopped); Furuta-v1 with v0's reward
# (the previous command observed) 93.2 % on seed 1; 170,000 steps with validation at 110k..170k and the
# global RNGs restored after each validation, seeds 0 / 1 / 2: 92.6 / 93.2 / 94.0 %.
Furuta-v0: &furuta_v0
  n_timesteps: 150000
  policy: MlpPolicy
  n_envs: 1
  normalize: false
  env_kwargs:
    randomization: default
  learning_rate: 0.001
  buffer_size: 200000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.98
  tau: 0.01
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch: [128, 128]
  select: {start: 110000, every: 10000, episodes: 100, seed: 1}
Furuta-v1: *furuta_v0
