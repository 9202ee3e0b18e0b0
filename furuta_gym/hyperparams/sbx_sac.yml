# SAC of Stable-Baselines-JAX (sbx-rl): the default learner (`furuta-gym train` without --algo). The same
# algorithm as sac.yml with the whole update compiled by XLA: a gradient step costs ~1.1 ms against SB3's
# ~4 ms on this 2-core machine (bench/bench_algos.py), so a run takes half the time.
# Furuta-v0: sac.yml's settings, 170,000 steps, validation selection at 110k, 120k, ... 170k steps on
# 100 rigs of benchmark seed 1 (the best becomes model.zip; validating does not change the training).
# Measured (README, issue 14): at 150,000 steps with validation at 110k..150k, seeds 0 / 1 gave 96.8 % /
# 91.0 % of the benchmark's 500 randomized rigs; a learning rate falling to 3e-4 after 2/3 of the run
# (step_1e-3_3e-4_0.67) kept validation at 73-87 % (stopped); Furuta-v1 with v0's reward (the previous
# command observed) 93.2 % on seed 1.
Furuta-v0: &furuta_v0
  n_timesteps: 170000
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
