# SAC of Stable-Baselines-JAX (sbx-rl, in the [train] extra): `furuta-gym train --algo sbx_sac`. SAC with the
# whole update compiled by XLA (a gradient step ~1.3 ms against SB3's ~4 ms on this 2-core machine,
# bench/bench_algos.py), fed by 16 rigs of the batched simulator at once (vec: batched): 300,000 transitions
# and 150,000 gradient steps (8 per batch of 16 transitions, the update-to-data ratio 0.5), validation
# selection at 220k..300k on 100 rigs of benchmark seed 1. The command, benchmark included, takes 7 min 13 s
# alone (305 s training; SB3's sac.yml: ~16 min), the same weights when rerun.
# Measured (README, issue 14, fourth round; the default benchmark's 500 randomized rigs): seeds 0..4
# 93.8 / 98.8 / 100.0 / 95.0 / 97.0 %, pooled 96.9 % of 2500 (sac.yml: 96.2 %, and 98.2 % on its seed 0,
# the shipped policy, so sac.yml stays the default).
# The previous settings (one rig, train_freq 8, 150,000 steps, as sac.yml) gave 96.8 / 91.0 % on seeds 0 / 1.
# Also tried on the batched set-up (seed 0): 32 rigs and 600,000 transitions (ratio 0.25) validated at most
# 90 / 100 (stopped); 400,000 transitions 97.0 %; validation every 10k from 200k 96.2 %; the actor's learning
# rate 3e-4 (qf_learning_rate 1e-3) 93.6 %; Furuta-v1 with v0's reward 96.6 % (a rougher command);
# policy_delay 2 on seeds 0 / 3 95.4 / 94.0 %; layer norm in the critics on one rig: seed 0 never swung up by
# 150k, seed 1 93.4 %.
Furuta-v0: &furuta_v0
  n_timesteps: 300000
  policy: MlpPolicy
  n_envs: 16
  vec: batched
  normalize: false
  env_kwargs:
    randomization: default
  learning_rate: 0.001
  buffer_size: 300000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.98
  tau: 0.01
  train_freq: 1
  gradient_steps: 8
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch: [128, 128]
  select: {start: 220000, every: 20000, episodes: 100, seed: 1}
Furuta-v1: *furuta_v0
